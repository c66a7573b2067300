"""The virtual leader: where it is, and the velocity a control loop holds over a step."""

from __future__ import annotations

import numpy as np
import pytest

from agent.reference import Reference


def test_the_leader_walks_the_path_at_its_speed_and_stops_at_the_end() -> None:
    ref = Reference(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]), 0.5, start_s=1.0)
    assert ref.length_m == pytest.approx(3.0) and ref.end_s == pytest.approx(7.0)
    t = np.array([0.0, 1.0, 3.0, 5.0, 6.0, 7.0, 100.0])
    want = np.array([[0, 0], [0, 0], [1, 0], [2, 0], [2, 0.5], [2, 1], [2, 1]], dtype=float)
    np.testing.assert_allclose(ref.position(t), want, atol=1e-12)


def test_held_step_velocities_add_up_to_the_leaders_displacement_corners_included() -> None:
    ref = Reference(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.3, 0.4]]), 0.07, start_s=0.013)
    dt = 0.01
    steps = int(ref.end_s / dt) + 5
    moved = sum(ref.step_velocity(k * dt, dt) * dt for k in range(steps))
    np.testing.assert_allclose(moved, ref.waypoints[-1] - ref.waypoints[0], atol=1e-12)
    assert all(np.hypot(*ref.step_velocity(k * dt, dt)) <= 0.07 + 1e-12 for k in range(steps))


def test_a_constant_velocity_is_a_straight_path() -> None:
    ref = Reference.constant(np.array([0.03, -0.04]), 10.0)
    assert ref.speed_mps == pytest.approx(0.05)
    np.testing.assert_allclose(ref.step_velocity(2.0, 0.1), [0.03, -0.04])
    np.testing.assert_allclose(ref.step_velocity(10.0, 0.1), [0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize(
    ("waypoints", "speed", "start"),
    [([[0.0, 0.0]], 1.0, 0.0), ([[0.0, 0.0], [np.nan, 1.0]], 1.0, 0.0), ([[0, 0], [1, 0]], 0.0, 0.0),
     ([[0, 0], [1, 0]], 1.0, -1.0), ([[0, 0], [1, 0]], np.inf, 0.0)],
)  # fmt: skip
def test_a_leader_that_cannot_be_walked_is_refused(waypoints: list[list[float]], speed: float, start: float) -> None:
    with pytest.raises(ValueError):
        Reference(np.array(waypoints, dtype=float), speed, start)
