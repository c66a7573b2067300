"""The safety filter in the agent: robots near are heard and kept clear of, silence near stops the robot, an
infeasible filter stops it, hostile proximity messages are counted and dropped, and latency is compensated."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from agent import codec
from agent.codec import ControlPoint, RelativePosition
from agent.fleetfile import Fleet, build_fleet
from agent.kinematics import control_point_velocity, unicycle_command
from agent.node import AgentCore, LocalView

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000
ME, FAR = "tb3_1", "tb3_3"
"""The agent under test, and a robot that is not its neighbour (square: 0-1, 1-2, 2-3, 0-3, 0-2)."""


def fleet(**extra: object) -> Fleet:
    return build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
            **extra,
        },
        "test",
    )


def wall(mono: int) -> int:
    return T0 + mono


def pose(core: AgentCore, x: float, y: float, mono: int, seq: int, heading: float = 0.0) -> bool:
    raw = codec.encode(ControlPoint(ME, "fleet", wall(mono), seq, x, y, heading))
    return core.on_pose(raw, mono, wall(mono))


def rel(core: AgentCore, sender: str, x: float, y: float, mono: int, seq: int, v: tuple[float, float] = (0, 0)) -> bool:
    raw = codec.encode(RelativePosition(sender, "fleet", wall(mono), seq, x, y, *v))
    return core.on_neighbour(sender, raw, mono, wall(mono))


P1 = (1.0, 0.0)
NBRS = {"tb3_0": (0.0, 0.0), "tb3_2": (2.0, 1.0)}
"""Where the neighbours are: the law asks about 0.55 m/s along (1, 1), more than the robot can drive."""


def feed(core: AgentCore, mono: int, seq: int, far: tuple[float, float] | None = None) -> None:
    """This robot and its neighbours where they are (tb3_3 too, at ``far``, if given), all measured at ``mono``."""
    pose(core, *P1, mono, seq)
    for n, q in NBRS.items():
        rel(core, n, *q, mono, seq)
    if far is not None:
        rel(core, FAR, *far, mono, seq)


def law_alone(mono: int) -> codec.ControlVelocity:
    """The command without the filter, from the same messages."""
    core = AgentCore(LocalView.from_fleet(fleet().with_safety(False), ME))
    feed(core, 0, 1)
    return core.step(mono, wall(mono))[0]


def test_a_robot_never_heard_is_not_in_range_and_one_heard_near_is() -> None:
    core = AgentCore(LocalView.from_fleet(fleet(), ME))
    feed(core, 0, 1)
    cmd, _ = core.step(MS, wall(MS))
    assert cmd.state == codec.STATE_RUNNING and core.near == ("tb3_0", "tb3_2")
    assert (cmd.ux, cmd.uy) == (law_alone(MS).ux, law_alone(MS).uy)  # nobody near enough to bind: the law exactly
    rel(core, FAR, 2.5, 0.0, 2 * MS, 1)
    cmd, _ = core.step(3 * MS, wall(3 * MS))
    assert cmd.state == codec.STATE_RUNNING and set(core.near) == {"tb3_0", "tb3_2", FAR}
    assert core.status(T0, 0).near == core.near


def test_with_nobody_within_sensing_range_the_filter_passes_the_law_through() -> None:
    core = AgentCore(LocalView.from_fleet(fleet(safety={"sensing_range_m": 0.5}), ME))
    feed(core, 0, 1)  # the neighbours 1 m and 1.4 m away: none near
    cmd, _ = core.step(MS, wall(MS))
    assert cmd.state == codec.STATE_RUNNING and core.near == ()
    assert (cmd.ux, cmd.uy) == (law_alone(MS).ux, law_alone(MS).uy)


def test_a_robot_near_that_goes_silent_stops_this_one_until_it_is_heard_again() -> None:
    core = AgentCore(LocalView.from_fleet(fleet(), ME))
    for i in range(10):  # 20 Hz, tb3_3 1.5 m away
        feed(core, i * 50 * MS, i + 1, far=(2.5, 0.0))
        assert core.step(i * 50 * MS + MS, wall(i * 50 * MS + MS))[0].state == codec.STATE_RUNNING
    for i in range(10, 30):  # tb3_3 silent for 1 s: stale after its 0.5 s timeout
        feed(core, i * 50 * MS, i + 1)
        cmd, _ = core.step(i * 50 * MS + MS, wall(i * 50 * MS + MS))
    assert (cmd.state, cmd.ux, cmd.uy) == (codec.STATE_NEAR_STALE, 0.0, 0.0)
    assert core.stale == (FAR,) and core.status(T0, 0).stale_neighbours == (FAR,)
    feed(core, 30 * 50 * MS, 31, far=(2.5, 0.0))
    assert core.step(30 * 50 * MS + MS, wall(30 * 50 * MS + MS))[0].state == codec.STATE_RUNNING


def test_a_robot_last_seen_out_of_range_may_go_silent() -> None:
    core = AgentCore(LocalView.from_fleet(fleet(), ME))
    feed(core, 0, 1, far=(3.5, 0.0))  # 2.5 m away: beyond the 2 m sensing range
    for i in range(1, 30):
        feed(core, i * 50 * MS, i + 1)
        cmd, _ = core.step(i * 50 * MS + MS, wall(i * 50 * MS + MS))
        assert cmd.state == codec.STATE_RUNNING and FAR not in core.near


def test_the_filter_bends_the_velocity_away_from_a_robot_in_its_way() -> None:
    f = fleet()
    u_law = np.array([law_alone(MS).ux, law_alone(MS).uy])
    ahead = np.array(P1) + 0.40 * u_law / np.linalg.norm(u_law)  # just outside the 0.389 m clearance, straight ahead
    core = AgentCore(LocalView.from_fleet(f, ME))
    feed(core, 0, 1, far=(float(ahead[0]), float(ahead[1])))
    cmd, out = core.step(MS, wall(MS))
    assert cmd.state == codec.STATE_RUNNING
    u = np.array([cmd.ux, cmd.uy])
    l_ij = np.array(P1) - ahead
    d, D = float(np.linalg.norm(l_ij)), f.clearance(ME, FAR)
    sp = f.spec.safety.params(f.formation.n_agents, True)
    assert float(l_ij @ u) / d >= -sp.share * sp.gamma * (d * d - D * D) / (2 * d) - 1e-9  # its share of the barrier
    assert float(l_ij @ u_law) / d < -sp.share * sp.gamma * (d * d - D * D) / (2 * d)  # which the law's broke
    v_max, w_max = f.limits(ME)
    assert abs(u[0]) <= v_max + 1e-12 and abs(u[1]) <= f.spec.control.L * w_max + 1e-12  # the box at heading 0
    assert core.counters.filter_active == 1 and core.status(T0, 0).filter_active == 1
    assert out is not None and (out.vx, out.vy) == pytest.approx((cmd.ux, cmd.uy))  # inside the limits: as sent


def test_a_robot_inside_the_clearance_makes_the_filter_infeasible_and_the_robot_stops() -> None:
    core = AgentCore(LocalView.from_fleet(fleet(), ME))
    feed(core, 0, 1, far=(1.2, 0.2))  # 0.28 m away, the clearance is 0.389 m
    cmd, _ = core.step(MS, wall(MS))
    assert (cmd.state, cmd.ux, cmd.uy) == (codec.STATE_INFEASIBLE, 0.0, 0.0)
    st = core.status(T0, 0)
    assert (st.state, st.filter_infeasible, st.zero_cycles) == (codec.STATE_INFEASIBLE, 1, 1)
    assert codec.decode(codec.encode(st), codec.AgentStatus) == st


def test_without_the_filter_robots_that_are_not_neighbours_are_not_heard() -> None:
    core = AgentCore(LocalView.from_fleet(fleet(safety={"enabled": False}), ME))
    feed(core, 0, 1)
    assert not rel(core, FAR, 1.2, 0.2, 0, 1)
    cmd, _ = core.step(MS, wall(MS))
    assert cmd.state == codec.STATE_RUNNING and core.near == () and core.counters.malformed == 1


def test_hostile_proximity_messages_are_counted_and_dropped_and_change_nothing() -> None:
    core = AgentCore(LocalView.from_fleet(fleet(), ME))
    twin = AgentCore(LocalView.from_fleet(fleet(), ME))  # the same without the hostile messages
    for c in (core, twin):
        feed(c, 0, 1, far=(2.5, 0.0))
    hostile = [
        (FAR, codec.encode(RelativePosition(FAR, "fleet", wall(0), 2, 1.1, 0.1, 50.0, 0.0))),  # 50 m/s
        (FAR, codec.encode(RelativePosition(FAR, "fleet", wall(0), 3, 1000.0, 0.0))),  # beyond the arena
        (FAR, codec.encode(RelativePosition(FAR, "fleet", wall(0), 4, 1.1, 0.1))),  # 1.4 m in no time
        (FAR, codec.encode(RelativePosition(FAR, "fleet", wall(0), 5, 2.5, 0.0, math.nan, 0.0))),
        ("tb3_7", codec.encode(RelativePosition("tb3_7", "fleet", wall(0), 1, 1.1, 0.1))),  # no such robot
        ("tb3_0", codec.encode(RelativePosition(FAR, "fleet", wall(0), 6, 1.1, 0.1))),  # FAR's on tb3_0's key
    ]
    for sender, raw in hostile:
        assert not core.on_neighbour(sender, raw, MS, wall(MS))
    c = core.counters
    assert (c.out_of_bounds, c.implausible_motion, c.malformed, c.unknown_senders) == (2, 1, 2, 1)
    assert set(core.peers()) == {ME, "tb3_0", "tb3_2", FAR}
    cmd, _ = core.step(2 * MS, wall(2 * MS))
    ref, _ = twin.step(2 * MS, wall(2 * MS))
    assert cmd.state == codec.STATE_RUNNING and (cmd.ux, cmd.uy) == (ref.ux, ref.uy)


def test_each_point_is_predicted_to_the_present_by_its_velocity_and_its_age() -> None:
    v = (0.1, -0.05)
    moving = AgentCore(LocalView.from_fleet(fleet(), ME))
    pose(moving, *P1, 0, 1)
    rel(moving, "tb3_0", *NBRS["tb3_0"], 0, 1, v)
    rel(moving, "tb3_2", *NBRS["tb3_2"], 0, 1)
    cmd, _ = moving.step(200 * MS, wall(200 * MS))  # 0.2 s after the messages
    there = AgentCore(LocalView.from_fleet(fleet(), ME))  # tb3_0 already where it is 0.2 s on
    pose(there, *P1, 200 * MS, 1)
    rel(there, "tb3_0", 0.2 * v[0], 0.2 * v[1], 200 * MS, 1)
    rel(there, "tb3_2", *NBRS["tb3_2"], 200 * MS, 1)
    ref, _ = there.step(200 * MS, wall(200 * MS))
    assert cmd.state == ref.state == codec.STATE_RUNNING
    np.testing.assert_allclose([cmd.ux, cmd.uy], [ref.ux, ref.uy], rtol=1e-12, atol=1e-15)


def test_a_message_delayed_beyond_the_fastest_is_predicted_further_by_its_delay() -> None:
    v = (0.1, 0.0)
    core = AgentCore(LocalView.from_fleet(fleet(), ME))
    twin = AgentCore(LocalView.from_fleet(fleet(), ME))
    for i in range(5):  # the offset measured: 2 ms on the way
        m = i * 50 * MS
        for c in (core, twin):
            pose(c, *P1, m, i + 1)
            rel(c, "tb3_2", *NBRS["tb3_2"], m, i + 1)
        raw = codec.encode(RelativePosition("tb3_0", "fleet", wall(m - 2 * MS), i + 1, 0.0, 0.0, *v))
        core.on_neighbour("tb3_0", raw, m, wall(m))
        twin.on_neighbour("tb3_0", raw, m, wall(m))
    m = 250 * MS
    for c in (core, twin):
        pose(c, *P1, m, 6)
        rel(c, "tb3_2", *NBRS["tb3_2"], m, 6)
    late = codec.encode(RelativePosition("tb3_0", "fleet", wall(m - 102 * MS), 6, 0.0, 0.0, *v))  # 100 ms late
    assert core.on_neighbour("tb3_0", late, m, wall(m))
    on_time = codec.encode(RelativePosition("tb3_0", "fleet", wall(m - 2 * MS), 6, 0.1 * v[0], 0.0, *v))
    assert twin.on_neighbour("tb3_0", on_time, m, wall(m))  # measured 100 ms later, 100 ms on
    cmd, _ = core.step(m + 10 * MS, wall(m + 10 * MS))
    ref, _ = twin.step(m + 10 * MS, wall(m + 10 * MS))
    np.testing.assert_allclose([cmd.ux, cmd.uy], [ref.ux, ref.uy], rtol=1e-9, atol=1e-12)


def test_the_outgoing_message_carries_the_velocity_the_robot_drives() -> None:
    f = fleet(safety={"enabled": False})
    core = AgentCore(LocalView.from_fleet(f, ME))
    pose(core, *P1, 0, 1, heading=0.3)
    for n, q in NBRS.items():
        rel(core, n, *q, 0, 1)
    cmd, out = core.step(MS, wall(MS))
    v_max, w_max = f.limits(ME)
    v, w = unicycle_command(np.array([cmd.ux, cmd.uy]), np.array(0.3), f.spec.control.L, v_max, w_max)
    expected = control_point_velocity(v, w, np.array(0.3), f.spec.control.L)
    assert out is not None and (out.vx, out.vy) == pytest.approx(tuple(expected), abs=1e-15)
    assert math.hypot(out.vx, out.vy) < math.hypot(cmd.ux, cmd.uy)  # the law asks more than the bridge gives


def straight_ahead(
    f: Fleet,
) -> tuple[Callable[[float, float], np.ndarray], codec.ControlVelocity, np.ndarray, np.ndarray]:
    """The geometry of the latency tests: ``driven(ux, uy)`` (the control point's velocity at heading 0, as the
    bridge clips), the law's command alone, the direction it drives, and the point 0.437 m along it (where, at
    gamma 15, only a clearance grown by 2 cm binds)."""
    L, (v_max, w_max) = f.spec.control.L, f.limits(ME)

    def driven(ux: float, uy: float) -> np.ndarray:
        return control_point_velocity(*unicycle_command(np.array([ux, uy]), np.array(0.0), L, v_max, w_max), 0.0, L)

    law = law_alone(MS)
    ahead_dir = driven(law.ux, law.uy) / np.linalg.norm(driven(law.ux, law.uy))
    return driven, law, ahead_dir, np.array(P1) + 0.437 * ahead_dir


@pytest.mark.parametrize("latency_s", [0.0, 0.1])
def test_a_robot_coming_closer_is_kept_clear_of_by_what_it_covers_in_the_allowed_latency(latency_s: float) -> None:
    """A constant delay is not measurable (it looks like clock offset): ``safety.latency_s`` grows the clearance
    of a robot moving at ``v`` by ``v * latency_s``. Straight ahead of the driven velocity, at a distance where
    only the grown clearance binds: with 0.1 s the filter holds it, with none the law goes through unchanged."""
    f = fleet(safety={"latency_s": latency_s, "gamma": 15.0})  # the distance below is chosen for this gamma
    driven, law, ahead_dir, there = straight_ahead(f)
    core = AgentCore(LocalView.from_fleet(f, ME))
    feed(core, 0, 1)
    rel(core, FAR, *(float(x) for x in there), 0, 1, v=(float(-0.2 * ahead_dir[0]), float(-0.2 * ahead_dir[1])))
    cmd, _ = core.step(MS, wall(MS))
    assert cmd.state == codec.STATE_RUNNING
    q, l_ij = driven(cmd.ux, cmd.uy), np.array(P1) - there
    d, sp = float(np.linalg.norm(l_ij)), f.spec.safety.params(f.formation.n_agents, True)

    def holds(clearance: float) -> bool:
        return float(l_ij @ q) / d >= -sp.share * sp.gamma * (d * d - clearance * clearance) / (2 * d) - 1e-9

    plain = f.clearance(ME, FAR) + 0.01  # with the timing slack
    assert holds(plain)
    assert holds(plain + 0.1 * 0.2) == (latency_s > 0) == (core.counters.filter_active == 1)
    assert ((cmd.ux, cmd.uy) == (law.ux, law.uy)) == (latency_s == 0)


@pytest.mark.parametrize("bound", [None, 0.0])
def test_a_near_robots_delay_beyond_the_clock_bound_grows_its_clearance_like_the_allowance(bound: float | None) -> None:
    """Its message stamped 100 ms before it arrived, on a fleet whose clocks agree within ``bound``: the prediction
    by receipt leaves those 100 ms out, so the filter keeps what the robot covers in them, as ``safety.latency_s``
    would; without a bound the delay may be clock offset, and nothing grows (the same geometry as above)."""
    data = fleet(safety={"latency_s": 0.0, "gamma": 15.0}).as_data()
    data["timeouts"]["clock_offset_s"] = bound
    f = build_fleet(data, "test")
    _, law, ahead_dir, there = straight_ahead(f)
    core = AgentCore(LocalView.from_fleet(f, ME))
    feed(core, 0, 1)
    v = (float(-0.2 * ahead_dir[0]), float(-0.2 * ahead_dir[1]))
    raw = codec.encode(RelativePosition(FAR, "fleet", wall(0) - 100 * MS, 1, *(float(x) for x in there), *v))
    assert core.on_neighbour(FAR, raw, 0, wall(0))
    cmd, _ = core.step(MS, wall(MS))
    assert cmd.state == codec.STATE_RUNNING
    assert (core.counters.filter_active == 1) == (bound is not None)
    assert ((cmd.ux, cmd.uy) == (law.ux, law.uy)) == (bound is None)
