"""The control-point transform (eq. 2-4), saturation and exact arcs."""

from __future__ import annotations

import numpy as np
import pytest

from agent.kinematics import (
    axle_from_control_point,
    control_point,
    control_point_velocity,
    driven_velocity_xy,
    integrate_unicycle,
    saturated_command,
    unicycle_command,
)


def test_commands_move_the_control_point_at_the_requested_velocity() -> None:
    rng = np.random.default_rng(0)
    th = rng.uniform(-np.pi, np.pi, 50)
    u = rng.normal(size=(50, 2))
    v, w = unicycle_command(u, th, 0.05)
    np.testing.assert_allclose(control_point_velocity(v, w, th, 0.05), u, atol=1e-12)


def test_saturation_bounds_v_and_w() -> None:
    u = np.array([[5.0, 5.0], [-3.0, 0.1]])
    v, w = unicycle_command(u, np.array([0.3, 2.0]), 0.05, v_max=0.2, w_max=0.9)
    assert (np.abs(v) <= 0.2).all() and (np.abs(w) <= 0.9).all()
    np.testing.assert_allclose(np.abs(v), 0.2)


@pytest.mark.parametrize(("v_max", "w_max"), [(0.22, 2.84), (np.inf, np.inf), (0.26, np.inf)])
def test_one_robots_command_on_floats_is_the_array_form_bit_for_bit(v_max: float, w_max: float) -> None:
    rng = np.random.default_rng(1)
    th = rng.uniform(-np.pi, np.pi, 500)
    u = rng.normal(0.0, 0.5, (500, 2))
    v, w = unicycle_command(u, th, 0.05, None if v_max == np.inf else v_max, None if w_max == np.inf else w_max)
    q = control_point_velocity(v, w, th, 0.05)
    c, s = np.cos(th).tolist(), np.sin(th).tolist()
    cmd = [saturated_command(x, y, c[i], s[i], 0.05, v_max, w_max) for i, (x, y) in enumerate(u.tolist())]
    moved = [driven_velocity_xy(x, y, c[i], s[i], 0.05, v_max, w_max) for i, (x, y) in enumerate(u.tolist())]
    assert np.array(cmd).tobytes() == np.stack((v, w), axis=-1).tobytes()
    assert np.array(moved).tobytes() == q.tobytes()
    assert all(type(a) is float for a in cmd[0] + moved[0])


def test_zero_offset_is_refused() -> None:
    with pytest.raises(ValueError, match="L must be non-zero"):
        unicycle_command(np.zeros((1, 2)), np.zeros(1), 0.0)


def test_control_point_round_trip() -> None:
    pose = np.array([[1.0, 2.0, 0.4], [-1.0, 0.5, -2.0]])
    p = control_point(pose, 0.05)
    np.testing.assert_allclose(axle_from_control_point(p, pose[:, 2], 0.05), pose)


def test_exact_arc_matches_fine_euler_and_straight_line() -> None:
    pose = np.array([0.2, -0.1, 0.3])
    v, w, dt = np.array(0.2), np.array(0.9), 0.5
    fine = pose.copy()
    for _ in range(20000):
        fine = fine + (dt / 20000) * np.array([v * np.cos(fine[2]), v * np.sin(fine[2]), w])
    np.testing.assert_allclose(integrate_unicycle(pose, v, w, dt), fine, atol=1e-5)
    straight = integrate_unicycle(pose, v, np.array(0.0), dt)
    np.testing.assert_allclose(straight[:2], pose[:2] + 0.1 * np.array([np.cos(0.3), np.sin(0.3)]))
