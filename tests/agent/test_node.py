"""The agent's logic: the law from messages alone, staleness, malformed, out-of-order and implausible input,
clocks minutes off, its local view."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from agent import codec, keys
from agent.codec import ControlPoint, RelativePosition
from agent.fleetfile import Fleet, build_fleet
from agent.law import fleet_field, plan
from agent.node import AgentCore, AgentNode, LocalView
from tests.loopback import must_happen

MS = 1_000_000
NS = 1_000_000_000
T0 = 1_700_000_000 * NS
MINUTES_10 = 600 * NS
YEAR_2038_NS = 2_145_000_000 * NS


def fleet(n_robots: int = 4) -> Fleet:
    return build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(n_robots)],
        },
        "test",
    )


def pose_msg(robot: str, stamp: int, seq: int, x: float, y: float) -> bytes:
    return codec.encode(ControlPoint(robot, "fleet", stamp, seq, x, y, 0.0))


def rel_msg(sender: str, stamp: int, seq: int, x: float, y: float) -> bytes:
    return codec.encode(RelativePosition(sender, "fleet", stamp, seq, x, y))


def wall(mono: int) -> int:
    """The receiver's wall clock at ``mono``."""
    return T0 + mono


def feed(core: AgentCore, p: np.ndarray, names: list[str], me: int, stamp: int, mono: int, seq: int = 1) -> None:
    core.on_pose(pose_msg(names[me], stamp, seq, *p[me]), mono, wall(mono))
    for n in core.view.neighbours:
        j = names.index(n)
        core.on_neighbour(n, rel_msg(n, stamp, seq, *p[j]), mono, wall(mono))


def test_local_view_holds_only_the_robots_own_edges_and_triplets() -> None:
    v = LocalView.from_fleet(fleet(), "tb3_1")
    assert v.neighbours == ("tb3_0", "tb3_2")
    assert v.k == (0.8517, 0.8517)
    assert (v.tri_j, v.tri_k, v.tri_area) == (("tb3_2",), ("tb3_0",), (0.5,))
    assert not any(isinstance(x, np.ndarray) for x in vars(v).values())


def test_the_agent_computes_exactly_its_row_of_the_fleet_field() -> None:
    f = fleet()
    names = f.robot_names
    rng = np.random.default_rng(3)
    p = f.formation.targets + rng.normal(0.0, 0.15, size=(4, 2))
    expected = fleet_field(p, plan(f.formation.law_graph()))
    for i, name in enumerate(names):
        core = AgentCore(LocalView.from_fleet(f, name))
        feed(core, p, names, i, T0, 0)
        cmd, rel = core.step(10 * MS, T0 + 10 * MS)
        assert cmd.state == codec.STATE_RUNNING
        np.testing.assert_allclose([cmd.ux, cmd.uy], expected[i], rtol=1e-12, atol=1e-12)
        assert rel is not None and (rel.sender, rel.x, rel.y) == (name, p[i, 0], p[i, 1])


def test_a_stale_neighbour_means_zero_until_fresh_data_returns() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = f.formation.targets * 1.2
    feed(core, p, f.robot_names, 1, T0, 0)
    assert core.step(100 * MS, T0 + 100 * MS)[0].state == codec.STATE_RUNNING
    core.on_pose(pose_msg("tb3_1", T0 + 550 * MS, 2, *p[1]), 550 * MS, wall(550 * MS))
    core.on_neighbour("tb3_2", rel_msg("tb3_2", T0 + 550 * MS, 2, *p[2]), 550 * MS, wall(550 * MS))
    cmd, _ = core.step(600 * MS, T0 + 600 * MS)
    assert (cmd.state, cmd.ux, cmd.uy) == (codec.STATE_STALE, 0.0, 0.0)
    assert core.stale == ("tb3_0",)
    core.on_neighbour("tb3_0", rel_msg("tb3_0", T0 + 590 * MS, 2, *p[0]), 600 * MS, wall(600 * MS))
    cmd, _ = core.step(610 * MS, T0 + 610 * MS)
    assert cmd.state == codec.STATE_RUNNING and math.hypot(cmd.ux, cmd.uy) > 0.0


def test_a_message_delayed_on_its_way_is_older_by_its_delay() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = f.formation.targets
    feed(core, p, f.robot_names, 1, T0, 0)
    assert core.step(MS, wall(MS))[0].state == codec.STATE_RUNNING
    late = 100 * MS
    assert core.on_pose(pose_msg("tb3_1", T0 + late - 800 * MS, 2, *p[1]), late, wall(late))  # measured 0.8 s ago
    cmd, _ = core.step(late + MS, wall(late + MS))
    assert cmd.state == codec.STATE_NO_POSE and (cmd.ux, cmd.uy) == (0.0, 0.0)


@pytest.mark.parametrize("skew_ns", [MINUTES_10, -MINUTES_10, -(T0 - 30 * NS)])  # ahead, behind, at the epoch
def test_senders_whose_clocks_are_far_off_are_as_fresh_as_synchronised_ones(skew_ns: int) -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = f.formation.targets
    for i in range(40):  # 2 s at 20 Hz, every sender skew_ns off this agent's clock, 2 ms on the way
        mono = i * 50 * MS
        feed(core, p, f.robot_names, 1, T0 + mono - 2 * MS + skew_ns, mono, seq=i + 1)
        cmd, _ = core.step(mono + 10 * MS, wall(mono + 10 * MS))
        assert cmd.state == codec.STATE_RUNNING
    c = core.counters
    assert c.received == 3 * 40 and c.stamp_refused == c.out_of_order == 0
    offsets = dict(zip(core.status(T0, 0).offset_peers, core.status(T0, 0).offset_s, strict=True))
    assert set(offsets) == {"tb3_1", "tb3_0", "tb3_2"}
    assert all(o == pytest.approx((2 * MS - skew_ns) / NS) for o in offsets.values())


@pytest.mark.parametrize("bound", [None, 0.01])
def test_neighbours_a_second_behind_are_stale_only_where_the_fleet_bounds_its_clocks(bound: float | None) -> None:
    """Every neighbour's messages on their way for 1 s from the first (a backlog that lasts), this robot's own
    2 ms: with no bound the second looks like the neighbours' clock offset, with one it is age, and the robot stops."""
    data = fleet().as_data()
    data["timeouts"]["clock_offset_s"] = bound
    f = build_fleet(data, "test")
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p, names = f.formation.targets, f.robot_names
    for i in range(40):
        mono = i * 50 * MS
        core.on_pose(pose_msg("tb3_1", T0 + mono - 2 * MS, i + 1, *p[1]), mono, wall(mono))
        for n in core.view.neighbours:
            core.on_neighbour(n, rel_msg(n, T0 + mono - NS, i + 1, *p[names.index(n)]), mono, wall(mono))
        cmd, _ = core.step(mono + 10 * MS, wall(mono + 10 * MS))
        assert cmd.state == (codec.STATE_RUNNING if bound is None else codec.STATE_STALE)
    assert core.counters.received == 3 * 40 and core.counters.stamp_refused == 0


def test_a_2038_stamp_on_any_input_is_counted_and_changes_nothing() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = f.formation.targets
    for i in range(10):
        feed(core, p, f.robot_names, 1, T0 + i * 50 * MS, i * 50 * MS, seq=i + 1)
    mono = 500 * MS
    assert not core.on_pose(pose_msg("tb3_1", YEAR_2038_NS, 11, *p[1]), mono, wall(mono))
    assert not core.on_neighbour("tb3_0", rel_msg("tb3_0", YEAR_2038_NS, 11, *p[0]), mono, wall(mono))
    _, rel = core.step(mono, wall(mono))
    assert rel is not None and rel.stamp_ns == wall(mono) and (rel.x, rel.y) == tuple(p[1])  # the 2038 pose is not
    for i in range(11, 30):  # the real messages that follow, with the same sequence numbers as the forged ones
        m = i * 50 * MS
        feed(core, p, f.robot_names, 1, T0 + m, m, seq=i)
        cmd, rel = core.step(m + MS, wall(m + MS))
        assert cmd.state == codec.STATE_RUNNING and rel is not None and rel.stamp_ns == wall(m + MS)
    c = core.counters
    assert (c.stamp_refused, c.out_of_order, c.clock_jumps, c.received) == (2, 0, 0, 3 * 29)


def test_a_fake_neighbour_1_km_away_and_1e308_are_refused_at_once() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = f.formation.targets
    assert not core.on_neighbour("tb3_0", rel_msg("tb3_0", T0, 1, 1e308, 0.0), 0, wall(0))  # the very first one
    assert not core.on_pose(pose_msg("tb3_1", T0, 1, 0.0, -1e308), 0, wall(0))
    twin = AgentCore(LocalView.from_fleet(f, "tb3_1"))  # the same messages without the fakes
    for i in range(40):  # the real ones at 20 Hz, each followed by a fake 1 km away stamped 10 ms ahead
        mono = i * 50 * MS
        feed(core, p * 1.1, f.robot_names, 1, T0 + mono, mono, seq=i + 1)
        feed(twin, p * 1.1, f.robot_names, 1, T0 + mono, mono, seq=i + 1)
        fake = rel_msg("tb3_0", T0 + mono + 10 * MS, i + 2, 1000.0, 0.0)
        assert not core.on_neighbour("tb3_0", fake, mono, wall(mono))
        cmd, _ = core.step(mono + MS, wall(mono + MS))
        expected, _ = twin.step(mono + MS, wall(mono + MS))
        assert cmd.state == codec.STATE_RUNNING and (cmd.ux, cmd.uy) == (expected.ux, expected.uy)
    c = core.counters
    assert (c.out_of_bounds, c.received, c.out_of_order) == (42, 3 * 40, 0)
    assert core.status(T0, 0).out_of_bounds == 42


def test_a_neighbour_jumping_faster_than_its_robot_can_is_refused() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = f.formation.targets.copy()
    for i in range(10):
        feed(core, p, f.robot_names, 1, T0 + i * 50 * MS, i * 50 * MS, seq=i + 1)
    mono = 500 * MS
    jump = rel_msg("tb3_0", T0 + mono, 11, p[0, 0] + 1.0, p[0, 1])  # 1 m in 50 ms
    assert not core.on_neighbour("tb3_0", jump, mono, wall(mono))
    assert core.counters.implausible_motion == 1


def test_no_pose_and_starting_states() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    cmd, rel = core.step(0, T0)
    assert cmd.state == codec.STATE_STARTING and rel is None
    core.on_neighbour("tb3_0", rel_msg("tb3_0", T0, 1, 0.0, 0.0), 0, T0)
    cmd, rel = core.step(0, T0)
    assert cmd.state == codec.STATE_NO_POSE and rel is None


def test_malformed_and_out_of_order_messages_are_counted_and_dropped() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    bad = [
        b"",
        b"\x00\x01\x00\x00garbage",
        rel_msg("tb3_2", T0, 1, 0.0, 0.0),  # tb3_2's message on tb3_0's key
        rel_msg("tb3_0", T0, 1, math.nan, 0.0),
        codec.encode(RelativePosition("tb3_0", "other_frame", T0, 1, 0.0, 0.0)),
        pose_msg("tb3_0", T0, 1, 0.0, 0.0),  # a pose on a relative-position key
    ]
    for raw in bad:
        assert not core.on_neighbour("tb3_0", raw, 0, T0)
    assert not core.on_neighbour("tb3_0", rel_msg("tb3_3", T0, 1, 0.0, 0.0), 0, T0)  # tb3_3's message on tb3_0's key
    assert not core.on_pose(pose_msg("tb3_0", T0, 1, 0.0, 0.0), 0, T0)  # someone else's pose
    assert core.counters.malformed == len(bad) + 2
    for name in ("tb3_9", "_ops", "x" * 200):  # no robot of the fleet: dropped, counted, no track made for it
        assert not core.on_neighbour(name, rel_msg("tb3_9", T0, 1, 0.0, 0.0), 0, T0)
    assert core.counters.unknown_senders == 3 and set(core.peers()) == {f"tb3_{i}" for i in range(4)}
    assert core.on_neighbour("tb3_0", rel_msg("tb3_0", T0 + 10, 5, 0.0, 0.0), 0, T0)
    assert not core.on_neighbour("tb3_0", rel_msg("tb3_0", T0 + 10, 5, 0.0, 0.0), 0, T0)  # duplicate
    assert not core.on_neighbour("tb3_0", rel_msg("tb3_0", T0 + 5, 4, 0.0, 0.0), 0, T0)  # reordered straggler
    assert core.counters.out_of_order == 2
    assert core.on_neighbour("tb3_0", rel_msg("tb3_0", T0 + 20, 1, 0.0, 0.0), 0, T0)  # restarted sender: seq 1 again
    assert core.counters.received == 2 and core.counters.restarts == 1


def test_relative_position_goes_out_once_per_new_control_point() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    feed(core, f.formation.targets, f.robot_names, 1, T0, 0)
    assert core.step(MS, T0 + MS)[1] is not None
    assert core.step(2 * MS, T0 + 2 * MS)[1] is None
    assert core.on_pose(pose_msg("tb3_1", T0 + 3 * MS, 2, *f.formation.targets[1]), 3 * MS, wall(3 * MS))
    rel = core.step(4 * MS, T0 + 4 * MS)[1]
    assert rel is not None and rel.seq == 2 and rel.stamp_ns == T0 + 4 * MS  # stamped with the step that sends it


class RecordingTransport:
    """Records what a node declares (pure wiring test; the multi-process tests use real Zenoh)."""

    def __init__(self) -> None:
        self.subscribed: list[str] = []
        self.tokens: list[str] = []
        self.publishers: list[str] = []

    def publisher(self, key: str) -> Any:
        self.publishers.append(key)
        return None

    def subscribe(self, key: str, cb: Any, direct: bool = False, newest: bool = False, handoff: bool = False) -> None:
        self.subscribed.append(key)

    def token(self, key: str) -> None:
        self.tokens.append(key)

    def query(self, key: str, timeout_s: float) -> list[Any]:
        return []


@pytest.mark.parametrize("emulated", [True, False])
def test_without_the_filter_an_agent_listens_only_to_its_bridge_and_its_neighbours(emulated: bool) -> None:
    f = fleet().with_safety(False)
    view = LocalView.from_fleet(f, "tb3_3")
    view = LocalView(**{**vars(view), "emulated": emulated})
    t = RecordingTransport()
    AgentNode(view, t)  # type: ignore[arg-type]
    nbr = [keys.neighbour_source("sq", "tb3_3", n, emulated) for n in ("tb3_2", "tb3_0")]
    assert sorted(t.subscribed) == sorted([keys.pose("sq", "tb3_3"), keys.leader("sq"), keys.shape("sq"), *nbr])
    assert all("tb3_1" not in k for k in t.subscribed)
    assert sorted(t.publishers) == sorted(["sq/tb3_3/u", "sq/tb3_3/rel/out", "sq/tb3_3/status"])
    assert t.tokens == ["sq/tb3_3/alive/agent"]


@pytest.mark.parametrize("emulated", [True, False])
def test_with_the_filter_an_agent_hears_every_robot_of_its_fleet_by_one_pattern(emulated: bool) -> None:
    view = LocalView.from_fleet(fleet(), "tb3_3")
    view = LocalView(**{**vars(view), "emulated": emulated})
    t = RecordingTransport()
    AgentNode(view, t)  # type: ignore[arg-type]
    heard = "sq/tb3_3/rel/in/*" if emulated else "sq/*/rel/out"
    assert sorted(t.subscribed) == sorted([keys.pose("sq", "tb3_3"), keys.leader("sq"), keys.shape("sq"), heard])
    assert keys.sender_of_relative("sq/tb3_3/rel/in/tb3_1") == keys.sender_of_relative("sq/tb3_1/rel/out") == "tb3_1"
    assert sorted(t.publishers) == sorted(["sq/tb3_3/u", "sq/tb3_3/rel/out", "sq/tb3_3/status"])
    assert t.tokens == ["sq/tb3_3/alive/agent"]


def test_counters_add_up_exactly_under_concurrent_messages_and_steps() -> None:
    """Messages from several threads while several others step and read: nothing is lost or seen half-done."""
    import sys
    import threading

    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = f.formation.targets
    per_thread = 200
    cmds: list[list[int]] = [[], []]
    torn: list[str] = []
    go, fed, done = threading.Barrier(7), threading.Event(), threading.Event()

    period = 50 * MS  # 20 Hz per sender, a duplicate or straggler after each message

    def send_poses() -> None:
        go.wait()
        for i in range(per_thread):  # new, then a duplicate of it, then garbage
            t = i * period
            core.on_pose(pose_msg("tb3_1", T0 + t, i + 1, *p[1]), t, wall(t))
            core.on_pose(pose_msg("tb3_1", T0 + t, i + 1, *p[1]), t, wall(t))
            core.on_pose(b"garbage", t, wall(t))

    def send_neighbour(n: str) -> None:
        go.wait()
        for i in range(per_thread):
            t = i * period
            core.on_neighbour(n, rel_msg(n, T0 + t, i + 1, *p[f.robot_names.index(n)]), t, wall(t))
            core.on_neighbour(n, rel_msg(n, T0 + t - period, i, 0.0, 0.0), t, wall(t))  # a straggler

    def step(out: list[int]) -> None:
        go.wait()
        end = per_thread * period
        while not fed.is_set():  # all along the messages: starting, then stale, then running
            out.append(core.step(end, wall(end))[0].seq)
        # and once with everything in: a loaded machine may not schedule a step between the last fresh pose and
        # the senders' end, and then no step above saw the fleet running
        out.append(core.step(end, wall(end))[0].seq)

    def read() -> None:
        go.wait()
        while not done.is_set():
            c, _, _ = core.snapshot()
            if sum(c.state_cycles.values()) != c.cycles or c.zero_cycles > c.cycles:
                torn.append(f"{c}")

    threads = [
        threading.Thread(target=send_poses),
        threading.Thread(target=send_neighbour, args=("tb3_0",)),
        threading.Thread(target=send_neighbour, args=("tb3_2",)),
        threading.Thread(target=step, args=(cmds[0],)),
        threading.Thread(target=step, args=(cmds[1],)),
        threading.Thread(target=read),
    ]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible, so an unguarded update would interleave
    try:
        for t in threads:
            t.start()
        go.wait()
        for t in threads[:3]:
            t.join(timeout=120.0)
        fed.set()
        for t in threads[3:5]:
            t.join(timeout=120.0)
        done.set()
        threads[5].join(timeout=120.0)
    finally:
        sys.setswitchinterval(interval)
    assert not any(t.is_alive() for t in threads)
    c, _, _ = core.snapshot()
    steps = len(cmds[0]) + len(cmds[1])
    assert c.cycles == sum(c.state_cycles.values()) == steps
    assert sorted(cmds[0] + cmds[1]) == list(range(1, steps + 1))  # every command its own sequence number
    assert (c.received, c.out_of_order, c.malformed) == (3 * per_thread, 3 * per_thread, per_thread)
    assert c.state_cycles.get("running", 0) > 0
    assert not torn, torn[:3]


def clock_at(*instants: int) -> Any:
    """A ``time.monotonic_ns`` stand-in returning ``instants`` in turn."""
    it = iter(instants)
    return lambda: next(it)


def test_each_control_point_that_arrives_makes_one_command_at_once_with_the_neighbours_as_they_stand() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p, names = f.formation.targets, f.robot_names
    feed(core, p + 0.1, names, 1, T0, 0)  # the neighbours' latest, once
    for seq in range(2, 7):
        t = seq * 50 * MS
        arr = core.on_arrival(pose_msg("tb3_1", T0 + t, seq, *p[1] + 0.1), t, wall(t), clock_at(t + MS, t + 2 * MS))
        assert arr is not None
        assert (arr.decoded_ns, arr.computed_ns) == (t + MS, t + 2 * MS)
        assert arr.command.pose_seq == seq and arr.command.state == codec.STATE_RUNNING
        assert arr.command.stamp_ns == wall(t + MS)  # stamped at the step, on the receipt's wall clock
        assert arr.rel is not None and arr.rel.seq == seq - 1  # its relative position goes out with it, the first
    c = core.counters
    assert (c.cycles, c.zero_cycles) == (5, 0)


def test_a_control_point_refused_makes_no_command() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p, names = f.formation.targets, f.robot_names
    feed(core, p, names, 1, T0, 0, seq=5)
    stale_seq = pose_msg("tb3_1", T0, 4, *p[1])
    assert core.on_arrival(stale_seq, MS, wall(MS), clock_at()) is None  # out of order: dropped, nothing computed
    assert core.on_arrival(b"garbage", MS, wall(MS), clock_at()) is None
    c = core.counters
    assert (c.cycles, c.out_of_order, c.malformed) == (0, 1, 1)


def test_on_arrival_a_stale_neighbour_means_a_zero_command() -> None:
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p, names = f.formation.targets, f.robot_names
    feed(core, p + 0.1, names, 1, T0, 0)
    t = 600 * MS  # the neighbours' last messages are 0.6 s old, beyond their 0.5 s timeout
    arr = core.on_arrival(pose_msg("tb3_1", T0 + t, 2, *p[1] + 0.1), t, wall(t), clock_at(t, t))
    assert arr is not None and arr.command.state == codec.STATE_STALE
    assert (arr.command.ux, arr.command.uy) == (0.0, 0.0)
    assert set(core.stale) == {"tb3_0", "tb3_2"}


class LoopbackTransport:
    """Publishers that collect what is put, and subscriptions the test delivers to (pure logic of the node's loop;
    tests/agent/test_node_arrival.py runs the process on real Zenoh)."""

    class Pub:
        def __init__(self, out: list[bytes]) -> None:
            self.out = out

        def put(self, payload: bytes) -> None:
            self.out.append(payload)

    def __init__(self) -> None:
        self.put: dict[str, list[bytes]] = {}
        self.callbacks: dict[str, Any] = {}

    def publisher(self, key: str) -> Any:
        return self.Pub(self.put.setdefault(key, []))

    def subscribe(self, key: str, cb: Any, direct: bool = False, newest: bool = False, handoff: bool = False) -> None:
        self.callbacks[key] = cb

    def token(self, key: str) -> None:
        pass

    def query(self, key: str, timeout_s: float) -> list[Any]:
        return []

    def published(self) -> dict[str, int]:
        return {k: len(v) for k, v in self.put.items()}

    def received(self) -> dict[str, int]:
        return {}

    callback_errors = 0


def test_the_node_answers_every_control_point_and_its_fallback_tick_says_the_status() -> None:
    import threading
    import time

    from agent.transport import Received

    f = fleet().with_safety(False)
    view = LocalView.from_fleet(f, "tb3_1")
    t = LoopbackTransport()
    node = AgentNode(view, t)  # type: ignore[arg-type]
    stop = threading.Event()
    runner = threading.Thread(target=node.run, args=(stop,))
    runner.start()
    u, status = t.put[keys.command("sq", "tb3_1")], t.put[keys.agent_status("sq", "tb3_1")]
    p = f.formation.targets
    try:
        for seq in range(1, 6):
            now = time.monotonic_ns()
            for n in view.neighbours:
                key = keys.neighbour_source("sq", "tb3_1", n, view.emulated)
                raw = rel_msg(n, time.time_ns(), seq, *p[f.robot_names.index(n)])
                t.callbacks[key](Received(key, raw, now))
            key = keys.pose("sq", "tb3_1")
            t.callbacks[key](Received(key, pose_msg("tb3_1", time.time_ns(), seq, *p[1]), time.monotonic_ns()))
            must_happen(lambda s=seq: any(codec.decode(x, codec.ControlVelocity).pose_seq == s for x in u), 20.0)
        must_happen(lambda: len(status) >= 2, 20.0)  # the tick goes on without control points
    finally:
        stop.set()
        runner.join(timeout=20.0)
    assert not runner.is_alive()
    assert node.on_arrival == 5
    cmds = [codec.decode(x, codec.ControlVelocity) for x in u]
    assert [c.seq for c in cmds] == list(range(1, len(cmds) + 1))  # one thread puts them, in order
    assert len(cmds) == node.on_arrival + node.on_tick + 1 and cmds[-1].state == codec.STATE_STOPPED
    assert [x.pose_seq for x in node.command_times()][:5] == [1, 2, 3, 4, 5]
    assert len(t.put[keys.rel_out("sq", "tb3_1")]) == 5  # one relative position per control point


def test_a_control_point_after_an_idle_spell_is_stepped_in_its_own_thread_and_a_backlog_goes_to_the_slot() -> None:
    """Once the node runs, the thread that delivers a control point steps on it at once (from odometry to command,
    no thread waits for another); one that delivers points back to back is draining a backlog, and those wait in
    the newest-only slot for the computing thread. Before the node runs (it may still be asking for the current
    shape) a point only waits in the slot; after the last zero none is answered."""
    import threading
    import time

    from agent.transport import Received

    f = fleet().with_safety(False)
    view = LocalView.from_fleet(f, "tb3_1")
    t = LoopbackTransport()
    node = AgentNode(view, t)  # type: ignore[arg-type]
    u = t.put[keys.command("sq", "tb3_1")]
    p = f.formation.targets
    key = keys.pose("sq", "tb3_1")

    def answered() -> list[int]:  # the control points commands were computed on arrival of
        return [x.pose_seq for x in node.command_times()]

    def neighbours(seq: int) -> None:
        now = time.monotonic_ns()
        for n in view.neighbours:
            nkey = keys.neighbour_source("sq", "tb3_1", n, view.emulated)
            t.callbacks[nkey](Received(nkey, rel_msg(n, time.time_ns(), seq, *p[f.robot_names.index(n)]), now))

    def pose(seq: int) -> None:
        t.callbacks[key](Received(key, pose_msg("tb3_1", time.time_ns(), seq, *p[1]), time.monotonic_ns()))

    neighbours(1)
    pose(1)
    assert answered() == [] and node.inline == 0  # not running yet: it waits
    stop = threading.Event()
    runner = threading.Thread(target=node.run, args=(stop,))
    runner.start()
    try:
        must_happen(lambda: answered() == [1], 20.0, what="the waiting point computed once the node runs")
        must_happen(lambda: time.monotonic_ns() - node._pose_done_ns >= node._inline_gap_ns, 20.0, what="idle")
        neighbours(2)
        pose(2)
        assert answered() == [1, 2] and node.inline == 1  # put before the delivery returned, in this thread
        for seq in (3, 4, 5):  # back to back, microseconds apart
            pose(seq)
        assert node.inline == 1  # none of them stepped in the delivering thread
        must_happen(lambda: answered()[-1:] == [5], 20.0, what="the newest point answered by the computing thread")
    finally:
        stop.set()
        runner.join(timeout=20.0)
    assert not runner.is_alive()
    assert answered() == sorted(answered()) and node.on_arrival + node._slot.superseded == 5
    cmds = [codec.decode(x, codec.ControlVelocity) for x in u]
    assert [c.seq for c in cmds] == list(range(1, len(cmds) + 1)) and cmds[-1].state == codec.STATE_STOPPED
    pose(6)  # after the last zero: taken in, never answered
    assert len(u) == len(cmds)


@pytest.mark.parametrize("late", [("tb3_0", "tb3_2"), ("tb3_0",)])
def test_every_neighbour_seconds_late_stops_the_robot_and_one_alone_is_a_clock_step(late: tuple[str, ...]) -> None:
    """An agent that has fallen behind gets every neighbour's messages seconds late, and they are that old: it
    refuses them as late and says stale (zero), never taking the lasting delay for clocks stepping back. One
    neighbour alone seconds late, the others on time, is that neighbour's clock stepping back: taken."""
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p, names = f.formation.targets, f.robot_names
    assert set(core.view.neighbours) == {"tb3_0", "tb3_2"}
    for i in range(80):  # 4 s at 20 Hz: 2 s on time, then the late ones stamped 3 s before they arrive
        mono = i * 50 * MS
        core.on_pose(pose_msg("tb3_1", T0 + mono - 2 * MS, i + 1, *p[1]), mono, wall(mono))
        for n in core.view.neighbours:
            delay = 3 * NS if n in late and i >= 40 else 2 * MS
            core.on_neighbour(n, rel_msg(n, T0 + mono - delay, i + 1, *p[names.index(n)]), mono, wall(mono))
        cmd, _ = core.step(mono + 10 * MS, wall(mono + 10 * MS))
    c = core.counters
    if len(late) == 2:
        assert cmd.state == codec.STATE_STALE and (cmd.ux, cmd.uy) == (0.0, 0.0)
        assert c.clock_jumps == 0 and c.late == 2 * 40 and c.backlog_holds > 0
    else:
        assert cmd.state == codec.STATE_RUNNING
        assert c.clock_jumps == 1 and c.backlog_holds == 0


@pytest.mark.parametrize("step_ns", [5 * NS, -5 * NS, MINUTES_10])
def test_a_step_of_the_agents_own_wall_clock_changes_no_neighbours_freshness(step_ns: int) -> None:
    """NTP steps this robot's clock while it runs: every sender's delay would move at once by the step (and
    lasting late stamps from every sender are held as a backlog); receipts carried on by the monotonic clock see
    nothing, so every message stays accepted and the robot keeps running."""
    f = fleet()
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p, names = f.formation.targets, f.robot_names
    for i in range(80):
        mono = i * 50 * MS
        rx_wall = wall(mono) + (step_ns if i >= 40 else 0)
        stamp = T0 + mono - 2 * MS  # the senders' clocks do not step
        assert core.on_pose(pose_msg("tb3_1", stamp, i + 1, *p[1]), mono, rx_wall)
        for n in core.view.neighbours:
            assert core.on_neighbour(n, rel_msg(n, stamp, i + 1, *p[names.index(n)]), mono, rx_wall)
        cmd, _ = core.step(mono + 10 * MS, rx_wall + 10 * MS)
        assert cmd.state == codec.STATE_RUNNING
    c = core.counters
    assert c.late == c.stamp_refused == c.clock_jumps == c.backlog_holds == 0
