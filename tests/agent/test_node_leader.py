"""The virtual leader in the agent's logic: its velocity added while fresh, nothing once stale, a hostile one
counted and ignored."""

from __future__ import annotations

import numpy as np

from agent import codec
from agent.codec import LeaderVelocity
from agent.fleetfile import Fleet, build_fleet
from agent.node import AgentCore, LocalView
from tests.agent.test_node import MS, NS, T0, YEAR_2038_NS, feed, wall


def fleet(safety: bool) -> Fleet:
    return build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
            "safety": {"enabled": safety},
        },
        "test",
    )


def leader(stamp: int, seq: int, vx: float, vy: float, frame: str = "fleet") -> bytes:
    return codec.encode(LeaderVelocity(frame, stamp, seq, vx, vy))


P = np.array([[0.0, 0.0], [1.1, 0.1], [1.0, 1.2], [-0.1, 0.9]])


def command(core: AgentCore, mono: int, seq: int) -> tuple[float, float]:
    feed(core, P, [f"tb3_{i}" for i in range(4)], 0, wall(mono), mono, seq)
    cmd, _ = core.step(mono + MS, wall(mono + MS))
    assert cmd.state == codec.STATE_RUNNING
    return cmd.ux, cmd.uy


def cores(safety: bool = False) -> tuple[AgentCore, AgentCore]:
    """Two agents of one robot fed alike: one to hear the leader, one not."""
    view = LocalView.from_fleet(fleet(safety), "tb3_0")
    return AgentCore(view), AgentCore(view)


def test_the_leaders_velocity_is_added_while_fresh() -> None:
    led, alone = cores()
    assert led.on_leader(leader(T0 + 10 * MS, 1, 0.05, -0.02), 10 * MS, wall(10 * MS))
    np.testing.assert_allclose(command(led, 20 * MS, 1), np.add(command(alone, 20 * MS, 1), [0.05, -0.02]), atol=1e-15)


def test_a_stale_leader_adds_nothing() -> None:
    led, alone = cores()
    led.on_leader(leader(T0 + 10 * MS, 1, 0.05, -0.02), 10 * MS, wall(10 * MS))
    later = int((led.view.neighbour_timeout_s + 0.1) * NS) + 10 * MS
    assert command(led, later, 1) == command(alone, later, 1)


def test_a_hostile_leader_is_counted_and_ignored() -> None:
    led, alone = cores()
    too_fast = led.view.point_speed_m_s
    assert too_fast is not None
    assert not led.on_leader(leader(T0, 1, too_fast + 0.1, 0.0), MS, wall(MS))
    assert not led.on_leader(b"\x00\x01\x00\x00garbage", MS, wall(MS))
    assert not led.on_leader(leader(T0, 2, 0.01, 0.0, frame="other"), MS, wall(MS))
    assert led.on_leader(leader(T0 + 2 * MS, 3, 0.01, 0.0), 2 * MS, wall(2 * MS))
    assert not led.on_leader(leader(YEAR_2038_NS, 4, 0.02, 0.0), 3 * MS, wall(3 * MS))
    c = led.counters
    assert (c.out_of_bounds, c.malformed, c.stamp_refused) == (1, 2, 1)
    np.testing.assert_allclose(command(led, 4 * MS, 1), np.add(command(alone, 4 * MS, 1), [0.01, 0.0]), atol=1e-15)


def test_with_the_safety_filter_the_leader_moves_a_robot_that_is_clear_of_the_others() -> None:
    led, alone = cores(safety=True)
    led.on_leader(leader(T0 + 10 * MS, 1, 0.03, 0.0), 10 * MS, wall(10 * MS))
    np.testing.assert_allclose(command(led, 20 * MS, 1), np.add(command(alone, 20 * MS, 1), [0.03, 0.0]), atol=1e-12)


def test_a_far_future_first_leader_does_not_freeze_the_real_one() -> None:
    """No clock offset is known before the first leader message, so one stamped 2038 is taken; the real leader
    that follows is late until the offset re-anchors on it, within a second of 20 Hz messages, not for good."""
    led, _ = cores()
    led.on_leader(leader(YEAR_2038_NS, 1, 0.02, 0.0), MS, wall(MS))
    taken = [
        led.on_leader(leader(T0 + k * 50 * MS, k, 0.01, 0.0), k * 50 * MS, wall(k * 50 * MS)) for k in range(2, 40)
    ]
    assert True in taken and taken.index(True) < 20, taken
    assert all(taken[taken.index(True) :]), taken
    assert led.counters.clock_jumps == 1
