"""The TurtleBot3 bridge's logic: odometry into the fleet frame, u into limited (v, w), the watchdog, latency,
and neither the agent's commands nor the robot's odometry trusted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent import codec
from agent.codec import ControlPoint, ControlVelocity
from agent.kinematics import control_point, unicycle_command
from bridge.link import LinkStats, OdometryHandler, OdometrySample, VelocityCommand
from bridge.tb3 import LATENCY_SAMPLES, LATENCY_WINDOW, PENDING_POSES, BridgeSettings, Placement, Tb3Bridge

MS = 1_000_000
NS = 1_000_000_000
T0 = 1_700_000_000 * NS
MINUTES_10 = 600 * NS
YEAR_2038_NS = 2_145_000_000 * NS


class FakeLink:
    """Records commands (the bridge's logic under test; real links are tested over Zenoh and DDS)."""

    def __init__(self) -> None:
        self.sent: list[VelocityCommand] = []
        self._stats = LinkStats()

    @property
    def robot(self) -> str:
        return "tb3_0"

    @property
    def stats(self) -> LinkStats:
        return self._stats

    def send_velocity(self, cmd: VelocityCommand) -> None:
        self.sent.append(cmd)

    def set_odometry_handler(self, handler: OdometryHandler | None) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> FakeLink:
        return self

    def __exit__(self, *a: object) -> None:
        pass


class Clock:
    def __init__(self) -> None:
        self.mono = 0
        self.wall = T0

    def advance(self, ms: float) -> None:
        self.mono += int(ms * MS)
        self.wall += int(ms * MS)


def make(
    start: tuple[float, float, float] = (1.0, 2.0, math.pi / 2), loop_s: float | None = None
) -> tuple[Tb3Bridge, FakeLink, list[bytes], Clock]:
    link, clock = FakeLink(), Clock()
    poses: list[bytes] = []
    s = BridgeSettings(
        "sq",
        "tb3_0",
        "fleet",
        Placement(*start),
        L=0.05,
        v_max=0.2,
        w_max=0.9,
        bound_m=20.0,
        point_speed_m_s=0.27,
        loop_timeout_s=loop_s,
    )
    b = Tb3Bridge(s, link, poses.append, lambda: clock.wall, lambda: clock.mono)
    return b, link, poses, clock


def odom(clock: Clock, x: float = 0.0, y: float = 0.0, yaw: float = 0.0, skew_ns: int = 0) -> OdometrySample:
    return OdometrySample(x, y, yaw, 0.0, 0.0, clock.wall + skew_ns, clock.mono)


def command(clock: Clock, ux: float, uy: float, seq: int = 1, pose_seq: int = 0, skew_ns: int = 0) -> bytes:
    stamp = clock.wall + skew_ns
    return codec.encode(ControlVelocity("tb3_0", "fleet", stamp, seq, pose_seq, codec.STATE_RUNNING, ux, uy))


def test_placement_puts_odometry_in_the_fleet_frame() -> None:
    pl = Placement(1.0, 2.0, math.pi / 2)
    np.testing.assert_allclose(pl.to_fleet(0.0, 0.0, 0.0), (1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(pl.to_fleet(1.0, 0.0, 0.0), (1.0, 3.0, math.pi / 2), atol=1e-12)
    np.testing.assert_allclose(pl.to_fleet(0.0, 1.0, math.pi), (0.0, 2.0, -math.pi / 2), atol=1e-12)


def test_odometry_becomes_the_control_point_in_the_fleet_frame() -> None:
    b, _, poses, clock = make()
    b.on_odometry(odom(clock, 0.5, 0.0, 0.3))
    m = codec.decode(poses[-1], ControlPoint)
    expected = control_point(np.array([1.0, 2.5, math.pi / 2 + 0.3]), 0.05)
    np.testing.assert_allclose([m.x, m.y, m.heading], [*expected, math.pi / 2 + 0.3], atol=1e-12)
    assert (m.robot, m.frame, m.seq) == ("tb3_0", "fleet", 1)


@pytest.mark.parametrize(("ux", "uy"), [(0.01, 0.02), (0.5, 0.0), (-0.3, 0.4), (0.0, 0.001)])
def test_u_becomes_the_limited_unicycle_command_with_the_latest_heading(ux: float, uy: float) -> None:
    b, link, _, clock = make()
    b.on_odometry(odom(clock, yaw=0.2))
    clock.advance(5)
    b.on_command(command(clock, ux, uy), clock.mono)
    v, w = unicycle_command(np.array([ux, uy]), np.array(math.pi / 2 + 0.2), 0.05, 0.2, 0.9)
    assert len(link.sent) == 1
    np.testing.assert_allclose([link.sent[0].linear_x, link.sent[0].angular_z], [v, w], atol=1e-12)
    assert abs(link.sent[0].linear_x) <= 0.2 and abs(link.sent[0].angular_z) <= 0.9


def test_watchdog_sends_zero_when_the_agent_goes_quiet() -> None:
    b, link, _, clock = make()
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.1), clock.mono)
    assert b.tick() == codec.BRIDGE_DRIVING and len(link.sent) == 1
    for _ in range(12):  # 0.6 s with odometry but no command
        clock.advance(50)
        b.on_odometry(odom(clock))
        b.tick()
    zeros = [c for c in link.sent[1:] if (c.linear_x, c.angular_z) == (0.0, 0.0)]
    assert b.state == codec.BRIDGE_AGENT_STALE and len(zeros) >= 2 and len(zeros) == len(link.sent) - 1
    assert b.counters.zero_sent == len(zeros)


def test_an_agent_step_hung_in_the_odometry_thread_leaves_the_watchdog_free_to_stop_the_robot() -> None:
    """Beside its agent in one process the bridge hands the control point over in its odometry thread, and the agent
    may step and hand its command back in it. Should that step hang, the odometry thread hangs, but the watchdog (the
    bridge's tick, a thread of its own) must not wait for it: the control point goes out outside the bridge's I/O
    lock, so the tick still takes it and says zero once the command goes stale."""
    import threading

    link, clock = FakeLink(), Clock()
    handed, release = threading.Event(), threading.Event()
    s = BridgeSettings(
        "sq", "tb3_0", "fleet", Placement(1.0, 2.0, 0.0), L=0.05, v_max=0.2, w_max=0.9, bound_m=20.0,
        point_speed_m_s=0.27,
    )  # fmt: skip

    def hung_agent(raw: bytes) -> None:
        handed.set()
        assert release.wait(60.0), "the test never released the agent"

    b = Tb3Bridge(s, link, hung_agent, lambda: clock.wall, lambda: clock.mono)
    b.on_command(command(clock, 0.1, 0.1), clock.mono)  # an earlier command, odometry not yet in: not forwarded
    odometry = threading.Thread(target=b.on_odometry, args=(odom(clock),))
    odometry.start()
    try:
        assert handed.wait(20.0)  # the odometry thread is inside the agent's handoff now, and stays there
        states: list[int] = []

        def others() -> None:  # a command (from a remote agent, say), then the bridge's tick thread
            b.on_command(command(clock, 0.1, 0.1, seq=2), clock.mono)
            states.append(b.tick())
            clock.advance(600)  # no command for longer than the 0.5 s timeout
            states.append(b.tick())

        tick = threading.Thread(target=others)
        tick.start()
        tick.join(timeout=20.0)  # with the control point sent under the I/O lock, the tick would wait for the agent
        assert not tick.is_alive(), "the watchdog waited for the hung odometry thread"
        assert states[0] == codec.BRIDGE_DRIVING and states[1] != codec.BRIDGE_DRIVING
        assert any(c.linear_x > 0.0 for c in link.sent)  # it drove while the command was fresh
        assert (link.sent[-1].linear_x, link.sent[-1].angular_z) == (0.0, 0.0)  # and then said zero
    finally:
        release.set()
        odometry.join(timeout=20.0)
    assert not odometry.is_alive()


def test_watchdog_sends_zero_when_odometry_goes_stale_and_commands_are_not_forwarded() -> None:
    b, link, _, clock = make()
    b.on_odometry(odom(clock))
    for k in range(12):
        clock.advance(50)
        b.on_command(command(clock, 0.1, 0.1, seq=k + 1), clock.mono)
        b.tick()
    assert b.state == codec.BRIDGE_ODOM_STALE
    moving = [c for c in link.sent if c.linear_x != 0.0 or c.angular_z != 0.0]
    assert len(moving) == 10  # forwarded while odometry was within 0.5 s
    assert (link.sent[-1].linear_x, link.sent[-1].angular_z) == (0.0, 0.0)


def test_bad_old_and_foreign_commands_are_counted_and_ignored() -> None:
    b, link, _, clock = make()
    b.on_odometry(odom(clock))
    b.on_command(b"\x00\x01\x00\x00junk", clock.mono)
    b.on_command(codec.encode(ControlVelocity("tb3_9", "fleet", clock.wall, 1, 0, 1, 0.1, 0.0)), clock.mono)
    b.on_command(codec.encode(ControlVelocity("tb3_0", "fleet", clock.wall, 1, 0, 1, math.inf, 0.0)), clock.mono)
    assert b.counters.commands_malformed == 3 and not link.sent
    b.on_command(command(clock, 0.1, 0.0, seq=2), clock.mono)
    b.on_command(command(clock, 0.1, 0.0, seq=1), clock.mono)  # same stamp: not newer
    assert len(link.sent) == 1 and b.commands.counters.out_of_order == 1
    assert b.status(published=0).commands_out_of_order == 1


def moving(link: FakeLink) -> list[VelocityCommand]:
    return [c for c in link.sent if (c.linear_x, c.angular_z) != (0.0, 0.0)]


@pytest.mark.parametrize("skew_ns", [MINUTES_10, -MINUTES_10])
def test_an_agent_and_a_robot_with_clocks_minutes_off_drive_the_robot(skew_ns: int) -> None:
    b, link, _, clock = make()
    for k in range(40):
        b.on_odometry(odom(clock, skew_ns=-skew_ns))
        clock.advance(2)
        b.on_command(command(clock, 0.1, 0.0, seq=k + 1, skew_ns=skew_ns), clock.mono)
        clock.advance(48)
        assert b.tick() == codec.BRIDGE_DRIVING
    assert len(moving(link)) == 40 == len(link.sent)
    st = b.status(published=0)
    assert st.agent_offset_s == pytest.approx(-skew_ns / NS) and st.robot_offset_s == pytest.approx(skew_ns / NS)
    assert st.commands_stamp_refused == st.odom_stamp_refused == 0


def test_one_2038_command_and_one_2038_odometry_are_counted_and_change_nothing() -> None:
    b, link, _, clock = make()
    for k in range(10):
        b.on_odometry(odom(clock))
        b.on_command(command(clock, 0.1, 0.0, seq=k + 1), clock.mono)
        clock.advance(50)
    b.on_odometry(OdometrySample(0.0, 0.0, 0.0, 0.0, 0.0, YEAR_2038_NS, clock.mono))
    b.on_command(codec.encode(ControlVelocity("tb3_0", "fleet", YEAR_2038_NS, 11, 0, 1, 0.2, 0.2)), clock.mono)
    for k in range(11, 30):  # the real ones go on, with the sequence number the forged one took
        b.on_odometry(odom(clock))
        b.on_command(command(clock, 0.1, 0.0, seq=k), clock.mono)
        clock.advance(50)
        assert b.tick() == codec.BRIDGE_DRIVING
    assert len(moving(link)) == len(link.sent) == 29
    st = b.status(published=0)
    assert (st.commands_stamp_refused, st.odom_stamp_refused, st.commands_received) == (1, 1, 29)


def test_a_restarted_agent_is_obeyed_at_once() -> None:
    b, link, _, clock = make()
    for k in range(10):
        b.on_odometry(odom(clock))
        b.on_command(command(clock, 0.1, 0.0, seq=1000 + k), clock.mono)
        clock.advance(50)
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.0, seq=1), clock.mono)
    assert len(moving(link)) == 11 and b.commands.counters.restarts == 1


def test_out_of_range_commands_and_implausible_odometry_are_refused() -> None:
    b, link, poses, clock = make()
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 1e308, 0.0, seq=1), clock.mono)  # finite, but no robot's command
    stopped = codec.encode(ControlVelocity("tb3_0", "fleet", clock.wall, 2, 0, codec.STATE_STALE, 0.1, 0.0))
    b.on_command(stopped, clock.mono)  # not running, yet not zero
    assert not link.sent and b.status(published=0).commands_implausible == 2
    n = len(poses)
    clock.advance(50)
    b.on_odometry(odom(clock, x=1000.0))  # beyond the arena
    b.on_odometry(odom(clock, x=1.0))  # 1 m in 50 ms
    assert len(poses) == n and b.status(published=0).odom_implausible == 2
    b.on_odometry(odom(clock, x=0.01))
    assert len(poses) == n + 1


def test_a_flood_of_commands_is_cut_to_the_rate_limit() -> None:
    b, _, _, clock = make()
    b.on_odometry(odom(clock))
    for k in range(1000):  # 1000 commands in 0.1 s
        b.on_command(command(clock, 0.1, 0.0, seq=k + 1), clock.mono)
        clock.advance(0.1)
    rate, policy = b.commands.counters, b.commands.policy
    assert rate.accepted <= policy.burst + 0.1 * policy.max_rate_hz + 1
    assert rate.accepted + rate.rate_limited == 1000


def test_latency_is_odometry_in_to_command_out_on_the_bridges_clock() -> None:
    b, _, poses, clock = make()
    b.on_odometry(odom(clock))
    seq = codec.decode(poses[-1], ControlPoint).seq
    clock.advance(30)
    b.on_command(command(clock, 0.1, 0.0, pose_seq=seq), clock.mono)
    p50, p99 = b.latency_quantiles()
    np.testing.assert_allclose([p50, p99], [0.030, 0.030])
    assert b.status(published=3).latency_p50 == pytest.approx(0.030)


@pytest.mark.parametrize("skew_ns", [0, MINUTES_10, -MINUTES_10])
def test_a_command_older_than_the_loop_bound_stops_the_robot_whatever_the_agents_clock(skew_ns: int) -> None:
    """The command names the odometry it answers; how long ago that odometry arrived is the bridge's own clock's
    word. The agent's stamps may be minutes off: they decide nothing here."""
    b, link, poses, clock = make(loop_s=0.1)
    b.on_odometry(odom(clock))
    first = codec.decode(poses[-1], ControlPoint).seq
    clock.advance(60)
    b.on_command(command(clock, 0.1, 0.0, seq=1, pose_seq=first, skew_ns=skew_ns), clock.mono)
    assert link.sent[-1].linear_x > 0.0 and b.state == codec.BRIDGE_DRIVING
    clock.advance(30)
    b.on_odometry(odom(clock))  # fresh odometry: only the command's own age is at fault below
    second = codec.decode(poses[-1], ControlPoint).seq
    clock.advance(20)  # the first odometry is 110 ms old now, the second 20 ms
    b.on_command(command(clock, 0.1, 0.0, seq=2, pose_seq=first, skew_ns=skew_ns), clock.mono)
    assert (link.sent[-1].linear_x, link.sent[-1].angular_z) == (0.0, 0.0) and link.sent[-1] is not link.sent[-2]
    assert b.state == codec.BRIDGE_AGENT_STALE and b.counters.commands_late == 1
    assert b.tick() == codec.BRIDGE_AGENT_STALE and b.status(published=0).late == 1
    b.on_command(command(clock, 0.1, 0.0, seq=3, pose_seq=second, skew_ns=skew_ns), clock.mono)
    assert link.sent[-1].linear_x > 0.0 and b.state == codec.BRIDGE_DRIVING and b.counters.commands_late == 1
    assert [round(x, 3) for x in b.latencies()] == [0.06, 0.02]


def test_a_moving_command_naming_no_remembered_odometry_is_late_and_a_zero_always_passes() -> None:
    b, link, poses, clock = make(loop_s=0.1)
    b.on_odometry(odom(clock))
    old = codec.decode(poses[-1], ControlPoint).seq
    for _ in range(PENDING_POSES):  # 64 more odometry samples 1 ms apart: the first is forgotten, not 0.1 s old
        clock.advance(1)
        b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.0, seq=1, pose_seq=old), clock.mono)
    b.on_command(command(clock, 0.1, 0.0, seq=2, pose_seq=0), clock.mono)
    assert b.counters.commands_late == 2 and all(c.linear_x == 0.0 for c in link.sent)
    b.on_command(command(clock, 0.0, 0.0, seq=3, pose_seq=0), clock.mono)
    assert b.counters.commands_late == 2 and len(link.sent) == 3


def test_a_held_command_is_cut_once_its_odometry_is_older_than_the_loop_bound() -> None:
    """No newer command came (an agent stalled): the robot must not drive on for where it was, at the next tick or
    odometry after the bound, whichever comes first; the next timely command drives again."""
    b, link, poses, clock = make(loop_s=0.1)
    b.on_odometry(odom(clock))
    seq = codec.decode(poses[-1], ControlPoint).seq
    clock.advance(10)
    b.on_command(command(clock, 0.1, 0.0, seq=1, pose_seq=seq), clock.mono)
    clock.advance(90)  # 100 ms since that odometry: still within the bound
    assert b.tick() == codec.BRIDGE_DRIVING and link.sent[-1].linear_x > 0.0
    clock.advance(5)
    assert b.tick() == codec.BRIDGE_AGENT_STALE and link.sent[-1].linear_x == 0.0 and b.counters.commands_late == 1
    b.tick()
    assert b.counters.commands_late == 1  # cut once; the watchdog's own zeros follow only if the command goes stale
    b.on_odometry(odom(clock))
    seq = codec.decode(poses[-1], ControlPoint).seq
    b.on_command(command(clock, 0.1, 0.0, seq=2, pose_seq=seq), clock.mono)
    assert link.sent[-1].linear_x > 0.0 and b.state == codec.BRIDGE_DRIVING
    for _ in range(2):  # odometry every 60 ms, no command: the second finds the command 120 ms old
        clock.advance(60)
        sent = len(link.sent)
        b.on_odometry(odom(clock))
    assert len(link.sent) == sent + 1 and link.sent[-1].linear_x == 0.0 and b.counters.commands_late == 2


def test_without_a_loop_bound_an_old_commands_odometry_is_not_checked() -> None:
    b, link, poses, clock = make(loop_s=None)
    b.on_odometry(odom(clock))
    first = codec.decode(poses[-1], ControlPoint).seq
    clock.advance(300)
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.0, pose_seq=first), clock.mono)
    assert link.sent[-1].linear_x > 0.0 and b.counters.commands_late == 0


def test_a_long_running_bridge_keeps_the_last_latencies_only_and_counts_them_all() -> None:
    b, _, poses, clock = make()
    n = LATENCY_SAMPLES + 700
    for i in range(n):  # command i comes 1 + (i % 400) ms after its odometry
        b.on_odometry(odom(clock))
        seq = codec.decode(poses[-1], ControlPoint).seq
        clock.advance(1 + i % 400)
        b.on_command(command(clock, 0.1, 0.0, seq=i + 1, pose_seq=seq), clock.mono)
    c = b.counters
    assert c.latencies_measured == n and len(c.latencies) == LATENCY_SAMPLES
    kept = (1 + np.arange(n - LATENCY_SAMPLES, n) % 400) / 1e3
    np.testing.assert_allclose(b.latencies(), kept)
    np.testing.assert_allclose(b.latency_quantiles(recent=False), np.quantile(kept, [0.5, 0.99]))
    np.testing.assert_allclose(b.latency_quantiles(), np.quantile(kept[-LATENCY_WINDOW:], [0.5, 0.99]))


def test_a_link_refusing_the_robots_cmd_vel_type_shows_in_the_state_until_it_drives_again() -> None:
    b, link, _, clock = make()
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.0), clock.mono)
    assert b.tick() == codec.BRIDGE_DRIVING
    link.stats.cmd_vel_refusal = "the robot subscribes cmd_vel as Twist but the fleet file says TwistStamped"
    clock.advance(50)
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.0, seq=2), clock.mono)
    assert b.state == codec.BRIDGE_CMD_VEL_REFUSED == b.tick() == b.status(published=0).state
    assert codec.BRIDGE_STATES[b.state] == "cmd_vel_refused"
    link.stats.cmd_vel_refusal = None
    clock.advance(50)
    b.on_odometry(odom(clock))
    b.on_command(command(clock, 0.1, 0.0, seq=3), clock.mono)
    assert b.tick() == codec.BRIDGE_DRIVING
