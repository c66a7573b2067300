"""The operator's stop in the bridge's logic: latched until a resume, handed in and out so it outlives the process,
and a bridge that cannot hear the stop channel holding its robot at zero."""

from __future__ import annotations

import math
from pathlib import Path

from agent import codec
from agent.codec import OPS_RESUME, OPS_STOP, OperatorCommand
from bridge.estop import latch_file, read_latch, write_latch
from bridge.tb3 import BridgeSettings, Placement, Tb3Bridge
from tests.bridge.test_tb3 import Clock, FakeLink, command, odom


def make(**kw: object) -> tuple[Tb3Bridge, FakeLink, Clock]:
    link, clock = FakeLink(), Clock()
    s = BridgeSettings("sq", "tb3_0", "fleet", Placement(0.0, 0.0, 0.0), L=0.05, v_max=0.2, w_max=0.9, bound_m=20.0)
    b = Tb3Bridge(s, link, lambda raw: None, lambda: clock.wall, lambda: clock.mono, **kw)  # type: ignore[arg-type]
    return b, link, clock


def op(clock: Clock, action: int, seq: int) -> bytes:
    return codec.encode(OperatorCommand(clock.wall, action, seq))


def drive(b: Tb3Bridge, clock: Clock, seq: int) -> None:
    """One 50 ms step: odometry, then the agent's command (0.1, 0) m/s, then the watchdog."""
    clock.advance(50)
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.0, seq=seq), clock.mono)
    b.tick()


def moving(link: FakeLink) -> list[bool]:
    return [(c.linear_x, c.angular_z) != (0.0, 0.0) for c in link.sent]


def test_stop_sends_zero_at_once_and_holds_until_resume() -> None:
    b, link, clock = make()
    drive(b, clock, 1)
    assert moving(link) == [True] and b.state == codec.BRIDGE_DRIVING
    assert b.on_operator(op(clock, OPS_STOP, 7)) is True
    assert moving(link) == [True, False] and b.state == codec.BRIDGE_STOPPED
    for seq in range(2, 40):  # 2 s of fresh commands and odometry while stopped
        drive(b, clock, seq)
    assert not any(moving(link)[1:]) and len(link.sent) == 2 + 38
    assert b.counters.commands_held == 38 and b.state == codec.BRIDGE_STOPPED
    st = b.status(0)
    assert (st.state, st.latched, st.operator_seq) == (codec.BRIDGE_STOPPED, True, 7)
    assert b.on_operator(op(clock, OPS_STOP, 8)) is False  # a repeated stop changes nothing but the seq
    assert b.on_operator(op(clock, OPS_RESUME, 9)) is True
    drive(b, clock, 40)
    assert moving(link)[-1] and b.state == codec.BRIDGE_DRIVING and b.latched == (False, 9)


def test_a_bridge_built_latched_is_stopped_from_the_start() -> None:
    b, link, clock = make(latched=True, operator_seq=3)
    for seq in range(1, 10):
        drive(b, clock, seq)
    assert link.sent and not any(moving(link)) and b.state == codec.BRIDGE_STOPPED
    assert b.latched == (True, 3)


def test_malformed_operator_commands_are_counted_and_change_nothing() -> None:
    b, link, clock = make()
    drive(b, clock, 1)
    assert b.on_operator(b"\x00\x01\x00\x00garbage") is False
    raw = bytearray(op(clock, OPS_STOP, 1))
    assert b.on_operator(bytes(raw[:-3])) is False
    assert b.counters.operator_malformed == 2 and not b.held
    drive(b, clock, 2)
    assert moving(link)[-1]


def test_without_the_stop_channel_the_robot_is_held_and_says_why() -> None:
    b, link, clock = make(stop_channel=True)
    drive(b, clock, 1)
    assert not any(moving(link)) and b.state == codec.BRIDGE_NO_STOP_CHANNEL
    b.on_stop_channel(True)
    drive(b, clock, 2)
    assert moving(link)[-1] and b.state == codec.BRIDGE_DRIVING
    n = len(link.sent)
    b.on_stop_channel(False)
    assert len(link.sent) == n + 1 and not moving(link)[-1] and b.state == codec.BRIDGE_NO_STOP_CHANNEL
    drive(b, clock, 3)
    assert not moving(link)[-1]
    assert not b.status(0).latched  # held, but not by the operator: the channel's return releases it
    b.on_stop_channel(True)
    drive(b, clock, 4)
    assert moving(link)[-1]


def test_the_latch_outlives_the_stop_channel_coming_back() -> None:
    b, link, clock = make(stop_channel=True)
    b.on_stop_channel(True)
    b.on_operator(op(clock, OPS_STOP, 1))
    b.on_stop_channel(False)
    b.on_stop_channel(True)
    for seq in range(1, 5):
        drive(b, clock, seq)
    assert not any(moving(link)) and b.state == codec.BRIDGE_STOPPED


def test_a_stop_channel_not_required_is_ignored() -> None:
    b, link, clock = make()
    b.on_stop_channel(False)
    drive(b, clock, 1)
    assert moving(link) == [True]


def test_a_closed_bridge_sends_nothing_on_a_stop() -> None:
    b, link, clock = make()
    drive(b, clock, 1)
    b.stop()
    n = len(link.sent)
    b.on_operator(op(clock, OPS_STOP, 1))
    b.on_stop_channel(False)
    assert len(link.sent) == n and b.latched == (True, 1)
    assert math.isnan(b.latency_quantiles()[0])


def test_the_latch_file_round_trips_and_an_unreadable_one_stops(tmp_path: Path) -> None:
    path = latch_file(tmp_path, "sq", "tb3_0")
    assert read_latch(path) == (False, 0) and read_latch(None) == (False, 0)
    write_latch(path, True, 42)
    assert read_latch(path) == (True, 42)
    write_latch(path, False, 43)
    assert read_latch(path) == (False, 43)
    path.write_text("{not json")
    assert read_latch(path) == (True, 0)
