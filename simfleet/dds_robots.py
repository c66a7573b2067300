"""TurtleBot3 stand-ins on DDS: one Cyclone DDS participant per robot that behaves like turtlebot3_node.

Each stand-in subscribes ``rt/<ns>/cmd_vel`` (``Twist`` as on Humble or ``TwistStamped`` as on Jazzy) and
publishes ``rt/<ns>/odom`` (``nav_msgs/Odometry``, frames ``<ns>/odom`` -> ``<ns>/base_footprint``) about every
50 ms, with the QoS turtlebot3_node declares (reliable, keep last 10). Like the real node it

- starts its odometry at (0, 0, 0) on every start, whatever the robot's place in the fleet frame;
- keeps the last command for ever (turtlebot3_node has no cmd_vel timeout);
- sends velocities to the "board" in steps of 0.01, truncated toward zero (``int32(v * 100)``), and the board
  clamps them to the model's limits (Waffle Pi 0.26 m/s and 1.82 rad/s, Burger 0.22 m/s and 2.84 rad/s);
- integrates the unicycle exactly (``agent.kinematics.integrate_unicycle``) between physics steps.

It records what it was sent (largest |v| and |w|, commands over the limits, the time of the last command and of
the last non-zero one), so tests can check a bridge from the robot's side, and it can fall silent
(:meth:`DdsTurtleBot.mute_odometry`) or skew its clock (``clock_offset_s``) to exercise the watchdogs and the
doctor. The fleet frame pose (``start_pose`` composed with the odometry) is the ground truth tests measure.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Literal

import numpy as np

from agent.fleetfile import MODEL_LIMITS
from agent.kinematics import integrate_unicycle
from bridge.dds import delete_entities, ros_qos
from bridge.ddsconfig import check_domain, require_cyclonedds
from bridge.rosnames import dds_topic

Model = Literal["burger", "waffle_pi"]

PHYSICS_HZ = 100.0
ODOM_PERIOD_S = 0.05
"""turtlebot3_node's publish timer (50 ms)."""


def board_velocity(value: float, limit: float) -> float:
    """What the board drives for a commanded ``value``: truncated to 0.01 steps, then clamped to ``limit``."""
    if not math.isfinite(value):
        return 0.0
    stepped = math.trunc(value * 100.0) / 100.0
    return max(-limit, min(limit, stepped))


@dataclass(frozen=True)
class StandInSpec:
    """One stand-in: ROS namespace ``name``, model, cmd_vel type, DDS domain, start pose in the fleet frame."""

    name: str
    domain_id: int
    cmd_vel_type: Literal["Twist", "TwistStamped"] = "TwistStamped"
    model: Model = "waffle_pi"
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    clock_offset_s: float = 0.0
    odom_period_s: float = ODOM_PERIOD_S


@dataclass
class CommandLog:
    """What a stand-in was sent (as commanded, before quantization and clamping)."""

    received: int = 0
    over_limit: int = 0
    max_abs_linear: float = 0.0
    max_abs_angular: float = 0.0
    last_monotonic: float | None = None
    last_nonzero_monotonic: float | None = None
    last: tuple[float, float] = (0.0, 0.0)
    history: list[tuple[float, float, float]] = field(default_factory=list)
    """(time.monotonic() s, v m/s, w rad/s) of every command, as commanded."""


class DdsTurtleBot:
    """One stand-in robot: its participant, ``cmd_vel`` reader, ``odom`` writer and unicycle state."""

    def __init__(self, spec: StandInSpec) -> None:
        require_cyclonedds()
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from bridge import dds_types

        self.spec = spec
        self._t = dds_types
        self.v_max, self.w_max = MODEL_LIMITS[spec.model]
        check_domain(spec.domain_id, f"{spec.name}: domain_id")
        qos = ros_qos()
        self._participant = DomainParticipant(spec.domain_id)
        cmd_type = dds_types.CMD_VEL_TYPES[spec.cmd_vel_type]
        self._cmd_t = Topic(self._participant, dds_topic(spec.name, "cmd_vel"), cmd_type, qos=qos)
        self._odom_t = Topic(self._participant, dds_topic(spec.name, "odom"), dds_types.Odometry, qos=qos)
        self._reader: Any = DataReader(self._participant, self._cmd_t, qos=qos)
        self._writer: Any = DataWriter(self._participant, self._odom_t, qos=qos)
        self._cmd_type = cmd_type
        self._lock = threading.Lock()
        self.pose = np.zeros(3)
        """Odometry pose (x m, y m, yaw rad) in the robot's own odom frame: zero at start."""
        self.applied = (0.0, 0.0)
        """(v, w) the board drives now: the last command, stepped and clamped."""
        self.commands = CommandLog()
        self.odom_published = 0
        self._muted = False
        self._next_odom = time.monotonic()
        self._closed = False

    def mute_odometry(self, muted: bool = True) -> None:
        """Stop (or resume) publishing odometry while still obeying commands: a robot whose odometry went away."""
        with self._lock:
            self._muted = muted

    def matched_writers(self) -> int:
        """How many ``cmd_vel`` writers (bridges) this robot's reader is matched with now."""
        return int(self._reader.get_subscription_matched_status().current_count)

    def world_pose(self) -> np.ndarray:
        """The robot's pose in the fleet frame: ``start_pose`` composed with its odometry."""
        x0, y0, th0 = self.spec.start_pose
        with self._lock:
            x, y, th = self.pose
        c, s = math.cos(th0), math.sin(th0)
        yaw = th0 + th
        return np.array([x0 + c * x - s * y, y0 + s * x + c * y, math.atan2(math.sin(yaw), math.cos(yaw))])

    def step(self, now: float, dt: float) -> None:
        """Take new commands, integrate ``dt`` seconds, publish odometry when due (called by :class:`DdsFleet`)."""
        if self._closed:
            return
        for msg in self._reader.take(N=32):
            if isinstance(msg, self._cmd_type):
                twist = msg if isinstance(msg, self._t.Twist) else msg.twist
                self._command(now, float(twist.linear.x), float(twist.angular.z))
        with self._lock:
            v, w = self.applied
            if dt > 0.0:
                self.pose = integrate_unicycle(self.pose, np.asarray(v), np.asarray(w), dt)
            due = now >= self._next_odom and not self._muted
            pose = self.pose.copy()
        if due:
            self._next_odom = max(self._next_odom + self.spec.odom_period_s, now)
            self._publish(pose, v, w)

    def _command(self, now: float, v: float, w: float) -> None:
        log = self.commands
        with self._lock:
            log.received += 1
            if abs(v) > self.v_max + 1e-9 or abs(w) > self.w_max + 1e-9 or not (math.isfinite(v) and math.isfinite(w)):
                log.over_limit += 1
            log.max_abs_linear = max(log.max_abs_linear, abs(v))
            log.max_abs_angular = max(log.max_abs_angular, abs(w))
            log.last_monotonic = now
            log.last = (v, w)
            if v != 0.0 or w != 0.0:
                log.last_nonzero_monotonic = now
            log.history.append((now, v, w))
            self.applied = (board_velocity(v, self.v_max), board_velocity(w, self.w_max))

    def _publish(self, pose: np.ndarray, v: float, w: float) -> None:
        t = self._t
        ns = self.spec.name
        stamp = time.time_ns() + int(self.spec.clock_offset_s * 1e9)
        msg = t.Odometry(
            header=t.Header(stamp=t.Time.from_ns(stamp), frame_id=f"{ns}/odom"),
            child_frame_id=f"{ns}/base_footprint",
            pose=t.PoseWithCovariance(
                pose=t.Pose(
                    position=t.Point(x=float(pose[0]), y=float(pose[1])), orientation=t.Quaternion.from_yaw(pose[2])
                )
            ),
            twist=t.TwistWithCovariance(twist=t.twist_command(v, w)),
        )
        self._writer.write(msg)
        self.odom_published += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        delete_entities(self._reader, self._writer, self._cmd_t, self._odom_t, self._participant)


class DdsFleet:
    """Several stand-ins stepped together by one physics thread (``PHYSICS_HZ``); a context manager.

    Every robot has its own participant (as every real robot has its own ROS 2 process).
    """

    def __init__(self, specs: Iterable[StandInSpec], physics_hz: float = PHYSICS_HZ) -> None:
        self.robots: dict[str, DdsTurtleBot] = {}
        try:
            for spec in specs:
                if spec.name in self.robots:
                    raise ValueError(f"two stand-ins named {spec.name!r}")
                self.robots[spec.name] = DdsTurtleBot(spec)
        except BaseException:
            for robot in self.robots.values():
                robot.close()
            raise
        self._period = 1.0 / physics_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dds-standins", daemon=True)
        self.errors: list[str] = []

    def start(self) -> DdsFleet:
        self._thread.start()
        return self

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            dt, last = now - last, now
            for robot in self.robots.values():
                try:
                    robot.step(now, dt)
                except Exception as exc:  # keep the others running; tests read ``errors``
                    self.errors.append(f"{robot.spec.name}: {exc!r}")
            self._stop.wait(max(0.0, self._period - (time.monotonic() - now)))

    def world_poses(self, names: Sequence[str] | None = None) -> np.ndarray:
        """Fleet-frame poses (N, 3) of ``names`` (default: every robot, in the order given)."""
        order = list(names) if names is not None else list(self.robots)
        return np.array([self.robots[n].world_pose() for n in order])

    def __getitem__(self, name: str) -> DdsTurtleBot:
        return self.robots[name]

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for robot in self.robots.values():
            robot.close()

    def __enter__(self) -> DdsFleet:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def run_until(fleet: DdsFleet, stop: threading.Event, report: Any = None, period_s: float = 1.0) -> None:
    """Run ``fleet`` (already started) until ``stop`` is set, calling ``report(fleet)`` every ``period_s``."""
    while not stop.wait(period_s):
        if report is not None:
            report(fleet)
