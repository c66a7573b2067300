"""What an outside observer of a running fleet sees, from the messages alone.

The monitor knows the fleet file (it is the experimenter, not an agent): from each robot's odometry and
its configured start pose it places the robot in the fleet frame (by its map-frame pose instead, for a robot whose
``pose`` is a map source), samples every robot's control point at
a fixed rate into a trajectory, and keeps the latest status of every agent, bridge and the network emulator,
and which processes hold a liveliness token.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from agent.codec import Odometry2D, yaw_from_quaternion
from agent.defaults import plausible_position
from agent.fleetfile import Fleet
from agent.formation import Formation
from agent.kinematics import control_point
from agent.metrics import shape_error, tolerance_of
from agent.types import FloatArray
from bridge.tb3 import Placement


class Monitor:
    """Feed it with :meth:`on_message` (decoded samples) and :meth:`on_alive`; call :meth:`sample` periodically."""

    def __init__(self, fleet: Fleet, pose_source: str = "odom") -> None:
        """``pose_source``: ``odom`` (the robots' odometry on Zenoh) or ``bridge`` (the bridges' control points,
        for robots whose odometry never reaches Zenoh: the ``dds`` and ``rmw_zenoh`` backends)."""
        self.fleet = fleet
        self.pose_source = pose_source
        self.names = fleet.robot_names
        self._index = {n: i for i, n in enumerate(self.names)}
        self._place = [Placement(*r.start) for r in fleet.spec.robots]
        self.map_keys: dict[str, int] = {}
        """Key of the map-frame pose topic of each robot that has one (``pose: amcl`` or ``mocap``) -> its index: the
        monitor places those robots by it (the fleet frame), not by their odometry, which may drift."""
        for i, name in enumerate(self.names):
            topic = fleet.pose(name).resolved_topic(name)
            if topic is not None:
                self.map_keys[topic.strip("/")] = i
        self._mapped = set(self.map_keys.values())
        self.L = fleet.spec.control.L
        self.targets = fleet.formation.targets
        """The target shape the shape error is measured against (the formation the fleet was last given)."""
        self.tolerance = tolerance_of(self.targets, fleet.spec.run.shape_tolerance)
        self._since = 0
        """The first sample measured against :attr:`targets` (a reshape starts the hold again)."""
        self._lock = threading.Lock()
        self._pose: list[tuple[float, float, float] | None] = [None] * len(self.names)
        self.agent_status: dict[str, Any] = {}
        self.bridge_status: dict[str, Any] = {}
        self.network_status: Any = None
        self.twist: dict[str, tuple[float, float]] = {}
        """(v m/s, w rad/s) of each robot's latest odometry: the command in force on the robot."""
        self.alive: set[str] = set()
        self.t: list[float] = []
        self.poses: list[FloatArray] = []
        self.errors: list[float] = []
        self._t0: float | None = None
        self.messages = 0
        self.implausible = 0
        """Poses dropped: non-finite, or beyond the plausible coordinates (``agent.defaults.MAX_COORD_M``)."""

    def set_formation(self, formation: Formation) -> None:
        """Measure from now on against ``formation`` (the fleet was reshaped); its hold starts again."""
        with self._lock:
            self.targets = formation.targets
            self.tolerance = tolerance_of(self.targets, self.fleet.spec.run.shape_tolerance)
            self._since = len(self.errors)

    def on_message(self, key: str, typename: str, msg: Any) -> None:
        with self._lock:
            self.messages += 1
            if typename.endswith("/ControlPoint") and self.pose_source == "bridge":
                j = self._index.get(msg.robot)
                if j is not None:
                    self._take(j, (msg.x - self.L * math.cos(msg.heading), msg.y - self.L * math.sin(msg.heading),
                                   msg.heading))  # fmt: skip
            elif typename == "nav_msgs/msg/Odometry" and self.pose_source == "odom":
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                if not all(math.isfinite(v) for v in (p.x, p.y, q.x, q.y, q.z, q.w)):
                    self.implausible += 1
                    return
                yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
                self._odometry(key, p.x, p.y, yaw, msg.twist.twist.linear.x, msg.twist.twist.angular.z)
            elif key in self.map_keys and self.pose_source == "odom":
                pose = msg.pose.pose if typename.endswith("WithCovarianceStamped") else msg.pose
                p, q = pose.position, pose.orientation
                if not all(math.isfinite(v) for v in (p.x, p.y, q.x, q.y, q.z, q.w)):
                    self.implausible += 1
                    return
                self._take(self.map_keys[key], (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)))
            elif typename.endswith("/AgentStatus"):
                self.agent_status[msg.robot] = msg
            elif typename.endswith("/BridgeStatus"):
                self.bridge_status[msg.robot] = msg
            elif typename.endswith("/NetworkStatus"):
                self.network_status = msg

    def on_odometry(self, key: str, odom: Odometry2D) -> None:
        """A robot's odometry decoded by :func:`agent.codec.decode_odometry` (finite, a rotation) on key ``key``."""
        with self._lock:
            self.messages += 1
            if self.pose_source == "odom":
                self._odometry(key, odom.x, odom.y, odom.yaw, odom.linear_x, odom.angular_z)

    def _odometry(self, key: str, x: float, y: float, yaw: float, linear_x: float, angular_z: float) -> None:
        """Odometry on ``ROBOT/odom``: the robot's pose (unless a map pose places it) and twist. Under the lock."""
        i = self._index.get(key.split("/", 1)[0])
        if i is None:
            return
        if i not in self._mapped:
            self._take(i, self._place[i].to_fleet(x, y, yaw))
        self.twist[self.names[i]] = (linear_x, angular_z)

    def _take(self, i: int, pose: tuple[float, float, float]) -> None:
        if plausible_position(*pose):
            self._pose[i] = pose
        else:
            self.implausible += 1

    def on_alive(self, key: str, alive: bool) -> None:
        with self._lock:
            (self.alive.add if alive else self.alive.discard)(key)

    def alive_count(self, suffix: str) -> int:
        with self._lock:
            return sum(k.endswith(suffix) for k in self.alive)

    def current_pose(self) -> FloatArray | None:
        """Every robot's pose (N, 3) in the fleet frame, or ``None`` until each has sent odometry."""
        with self._lock:
            if any(p is None for p in self._pose):
                return None
            return np.array(self._pose, dtype=np.float64)

    def sample(self) -> float | None:
        """Append the current state to the trajectory; returns its shape error (m), ``None`` before all report."""
        pose = self.current_pose()
        if pose is None:
            return None
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        with self._lock:
            err = float(shape_error(control_point(pose, self.L), self.targets))
            self.t.append(now - self._t0)
            self.poses.append(pose)
            self.errors.append(err)
        return err

    def time_of(self, mono_s: float) -> float:
        """The monitor's time (s, as in :attr:`t`) of ``time.monotonic()`` ``mono_s``."""
        with self._lock:
            return mono_s - (self._t0 if self._t0 is not None else mono_s)

    def held_for(self) -> float:
        """How long (s) the shape error has stayed below tolerance up to the last sample (0 if it is above)."""
        with self._lock:
            if len(self.errors) <= self._since or not self.errors[-1] < self.tolerance:
                return 0.0
            k = len(self.errors) - 1
            while k > self._since and self.errors[k - 1] < self.tolerance:
                k -= 1
            return self.t[-1] - self.t[k]

    def trajectory(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(t (T,), poses (T, N, 3), control points (T, N, 2)) sampled so far."""
        with self._lock:
            t = np.array(self.t, dtype=np.float64)
            pose = np.array(self.poses, dtype=np.float64).reshape(len(self.t), len(self.names), 3)
        return t, pose, control_point(pose, self.L)

    def last_error(self) -> float | None:
        with self._lock:
            return self.errors[-1] if self.errors else None
