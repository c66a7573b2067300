"""Simulated TurtleBot3s: odometry from zero, exact arcs, last command kept, limits, bad commands counted."""

from __future__ import annotations

import numpy as np

from agent import codec
from agent.kinematics import integrate_unicycle
from simfleet.world.robots import SimRobot


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_odometry_starts_at_zero_and_follows_the_last_command_forever() -> None:
    clock = Clock()
    r = SimRobot("tb3_0", "TwistStamped", 0.26, 1.82, clock)
    o = r.odometry(1)
    assert (o.x, o.y, o.yaw, o.frame_id, o.child_frame_id) == (0.0, 0.0, 0.0, "tb3_0/odom", "tb3_0/base_footprint")
    assert r.on_cmd_vel(codec.encode_cmd_vel("TwistStamped", 0.1, 0.5, 1, "x"))
    clock.t += 1.0
    mid = r.odometry(2)
    clock.t += 9.0  # no new command for 9 s: the robot keeps going
    o = r.odometry(3)
    expected = integrate_unicycle(np.zeros(3), np.array(0.1), np.array(0.5), 10.0)
    np.testing.assert_allclose([o.x, o.y, o.yaw], expected, atol=1e-12)
    assert (mid.linear_x, mid.angular_z) == (0.1, 0.5)


def test_commands_are_clipped_at_the_model_limits_and_bad_ones_counted() -> None:
    clock = Clock()
    r = SimRobot("tb3_1", "Twist", 0.22, 2.84, clock)
    assert r.on_cmd_vel(codec.encode_cmd_vel("Twist", 5.0, -9.0))
    assert (r.v, r.w) == (0.22, -2.84)
    assert not r.on_cmd_vel(codec.encode_cmd_vel("TwistStamped", 0.1, 0.1))  # the wrong type for this robot
    assert not r.on_cmd_vel(b"junk")
    assert (r.v, r.w) == (0.22, -2.84)
    assert r.counters.cmd_malformed == 2 and r.counters.cmd_received == 1


def test_piecewise_commands_integrate_exactly() -> None:
    clock = Clock()
    r = SimRobot("tb3_0", "Twist", 0.26, 1.82, clock)
    pose = np.zeros(3)
    for v, w, dt in [(0.2, 0.0, 1.0), (0.1, 1.0, 0.7), (-0.05, -0.3, 2.0)]:
        r.on_cmd_vel(codec.encode_cmd_vel("Twist", v, w))
        clock.t += dt
        pose = integrate_unicycle(pose, np.array(v), np.array(w), dt)
    o = r.odometry(0)
    np.testing.assert_allclose([o.x, o.y, o.yaw], pose, atol=1e-12)
