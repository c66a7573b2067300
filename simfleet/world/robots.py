"""TurtleBot3s at the ROS level: what turtlebot3_node behind zenoh-bridge-ros2dds looks like on Zenoh.

Each simulated robot subscribes to ``ROBOT/cmd_vel`` (Twist or TwistStamped, as its fleet entry says) and
publishes ``ROBOT/odom`` (nav_msgs/Odometry, frames ``ROBOT/odom`` and ``ROBOT/base_footprint``) at the odometry
rate (about 20 Hz, like turtlebot3_node). Like the real robot, odometry starts at (0, 0, 0) and the last
command is kept until another arrives: nothing here ever stops a robot on its own. Commands are clipped
at the model's limits (Burger 0.22 m/s, 2.84 rad/s; Waffle Pi 0.26 m/s, 1.82 rad/s).

Motion is exact: between two commands the pose follows the arc of the command in force
(:func:`agent.kinematics.integrate_unicycle`), integrated up to each command's arrival and each odometry tick.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent import codec, keys
from agent.codec import CmdVelType, Odometry2D
from agent.defaults import ROBOT_MODELS
from agent.errors import CodecError
from agent.fleetfile import Fleet
from agent.kinematics import integrate_unicycle
from agent.transport import Publisher, Received, Transport


@dataclass
class RobotCounters:
    cmd_received: int = 0
    cmd_malformed: int = 0
    odom_sent: int = 0


class SimRobot:
    """One TurtleBot3's kinematics in its own odometry frame; times in seconds of ``clock``."""

    def __init__(
        self, name: str, cmd_vel_type: CmdVelType, v_max: float, w_max: float, clock: Callable[[], float]
    ) -> None:
        self.name = name
        self.cmd_vel_type = cmd_vel_type
        self.v_max, self.w_max = v_max, w_max
        self._clock = clock
        self._lock = threading.Lock()
        self.pose = np.zeros(3)
        self.v = self.w = 0.0
        self._t = clock()
        self.counters = RobotCounters()

    def _advance(self, now: float) -> None:
        dt = now - self._t
        if dt > 0.0:
            self.pose = integrate_unicycle(self.pose, np.array(self.v), np.array(self.w), dt)
            self._t = now

    def on_cmd_vel(self, raw: bytes) -> bool:
        """Apply a cmd_vel from now on (clipped at the limits); ``False`` (counted) if it does not decode."""
        try:
            c = codec.decode_cmd_vel(raw, self.cmd_vel_type)
        except CodecError:
            with self._lock:
                self.counters.cmd_malformed += 1
            return False
        with self._lock:
            self._advance(self._clock())
            self.v = float(np.clip(c.linear_x, -self.v_max, self.v_max))
            self.w = float(np.clip(c.angular_z, -self.w_max, self.w_max))
            self.counters.cmd_received += 1
        return True

    def odometry(self, stamp_ns: int) -> Odometry2D:
        """The odometry now: pose in ``ROBOT/odom``, twist = the command in force."""
        with self._lock:
            self._advance(self._clock())
            x, y, th = (float(q) for q in self.pose)
            self.counters.odom_sent += 1
            return Odometry2D(x, y, th, self.v, self.w, stamp_ns, f"{self.name}/odom", f"{self.name}/base_footprint")


class SimFleetRobots:
    """Every robot of a fleet on one Zenoh session; :meth:`tick` publishes one odometry sample per robot."""

    def __init__(self, fleet: Fleet, transport: Transport) -> None:
        self.robots: list[SimRobot] = []
        self._pubs: list[Publisher] = []
        for r in fleet.spec.robots:
            v_max, w_max = ROBOT_MODELS[r.model].v_max, ROBOT_MODELS[r.model].w_max
            robot = SimRobot(r.name, r.cmd_vel, v_max, w_max, time.monotonic)
            self.robots.append(robot)
            self._pubs.append(transport.publisher(keys.odom(r.name)))
            transport.subscribe(keys.cmd_vel(r.name), self._on_cmd(robot))

    @staticmethod
    def _on_cmd(robot: SimRobot) -> Callable[[Received], None]:
        def cb(rx: Received) -> None:
            robot.on_cmd_vel(rx.payload)

        return cb

    def tick(self) -> None:
        now = time.time_ns()
        for robot, pub in zip(self.robots, self._pubs, strict=True):
            pub.put(codec.encode_odometry(robot.odometry(now)))

    def counters(self) -> dict[str, dict[str, int]]:
        return {r.name: vars(r.counters).copy() for r in self.robots}
