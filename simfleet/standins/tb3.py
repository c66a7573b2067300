"""What a TurtleBot3 running turtlebot3_node does with commands and odometry, whatever carries them.

The transport-independent core of the stand-ins (:mod:`simfleet.standins.dds` on DDS, :mod:`simfleet.standins.rmw_zenoh`
on rmw_zenoh, :mod:`simfleet.standins.ros2dds` behind zenoh-bridge-ros2dds). Like the real node a stand-in

- starts its odometry at (0, 0, 0) on every start, whatever the robot's place in the fleet frame;
- keeps the last command for ever (turtlebot3_node has no cmd_vel timeout);
- sends velocities to the "board" in steps of 0.01, truncated toward zero (``int32(v * 100)``), and the board
  clamps them to the model's limits (Waffle Pi 0.26 m/s and 1.82 rad/s, Burger 0.22 m/s and 2.84 rad/s);
- publishes odometry about every 50 ms, integrating the unicycle exactly (``agent.kinematics.integrate_unicycle``).

It records what it was sent (largest |v| and |w|, commands over the limits, the time of the last command and of
the last non-zero one), so tests can check a bridge from the robot's side, and it can fall silent
(:meth:`Tb3StandIn.mute_odometry`) or skew its clock (``clock_offset_s``) to exercise the watchdogs and the
doctor. Its odometry may drift (``StandInSpec.drift``: a wheel-scale error, a heading bias rate) while it moves
exactly; with ``map_pose`` it also publishes its true fleet-frame pose plus noise, as AMCL or motion capture would.
The fleet frame pose (``start_pose`` composed with the true motion) is the ground truth tests measure.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Generic, Literal, TypeVar

import numpy as np

from agent.defaults import ROBOT_MODELS
from agent.kinematics import integrate_unicycle
from agent.sources import DriftSpec
from bridge.pose import PoseSource, encode_pose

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
    """One stand-in: ROS namespace ``name``, ROS domain, cmd_vel type, model, start pose in the fleet frame."""

    name: str
    domain_id: int
    cmd_vel_type: Literal["Twist", "TwistStamped"] = "TwistStamped"
    model: Model = "waffle_pi"
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    clock_offset_s: float = 0.0
    odom_period_s: float = ODOM_PERIOD_S
    attachment: Literal["positional", "labelled"] = "positional"
    """The rmw_zenoh attachment layout the robot writes (rmw_zenoh stand-ins only; it reads both)."""
    drift: DriftSpec = field(default_factory=DriftSpec)
    """How the odometry errs (wheel scale, heading bias rate) and the map pose's noise."""
    map_pose: PoseSource | None = None
    """Publish the true fleet-frame pose plus noise on this topic (as AMCL or motion capture would) with each odometry
    sample."""


@dataclass
class CommandLog:
    """What a stand-in was sent (as commanded, before quantization and clamping)."""

    received: int = 0
    over_limit: int = 0
    malformed: int = 0
    max_abs_linear: float = 0.0
    max_abs_angular: float = 0.0
    last_monotonic: float | None = None
    last_nonzero_monotonic: float | None = None
    last: tuple[float, float] = (0.0, 0.0)
    history: list[tuple[float, float, float]] = field(default_factory=list)
    """(time.monotonic() s, v m/s, w rad/s) of every command, as commanded."""


class Tb3StandIn:
    """A TurtleBot3's board and odometry; subclasses carry commands in (:meth:`take_commands`) and odometry out
    (:meth:`publish_odometry`)."""

    def __init__(self, spec: StandInSpec) -> None:
        self.spec = spec
        self.v_max, self.w_max = ROBOT_MODELS[spec.model].v_max, ROBOT_MODELS[spec.model].w_max
        self._lock = threading.Lock()
        self.pose = np.zeros(3)
        """Odometry pose (x m, y m, yaw rad) in the robot's own odom frame: zero at start (drifting per ``drift``)."""
        self.truth = np.zeros(3)
        """Where the robot really is, in the same frame."""
        self._rng = np.random.default_rng(abs(hash(spec.name)) % 2**32)
        self.map_published = 0
        self.applied = (0.0, 0.0)
        """(v, w) the board drives now: the last command, stepped and clamped."""
        self.commands = CommandLog()
        self.odom_published = 0
        self._muted = False
        self._next_odom = time.monotonic()
        self.closed = False

    def take_commands(self) -> list[tuple[float, float]]:
        """Commands (v m/s, w rad/s) that arrived since the last call."""
        raise NotImplementedError

    def publish_odometry(self, pose: np.ndarray, v: float, w: float, stamp_ns: int) -> None:
        raise NotImplementedError

    def mute_odometry(self, muted: bool = True) -> None:
        """Stop (or resume) publishing odometry while still obeying commands: a robot whose odometry went away."""
        with self._lock:
            self._muted = muted

    def publish_map_pose(self, raw: bytes) -> None:
        """Put one CDR map pose (``spec.map_pose``'s type) on ``spec.map_pose``'s topic."""
        raise NotImplementedError

    def world_pose(self) -> np.ndarray:
        """The robot's true pose in the fleet frame: ``start_pose`` composed with its motion."""
        x0, y0, th0 = self.spec.start_pose
        with self._lock:
            x, y, th = self.truth
        c, s = math.cos(th0), math.sin(th0)
        yaw = th0 + th
        return np.array([x0 + c * x - s * y, y0 + s * x + c * y, math.atan2(math.sin(yaw), math.cos(yaw))])

    def step(self, now: float, dt: float) -> None:
        """Apply new commands, integrate ``dt`` seconds, publish odometry when due (called by :class:`StandInFleet`)."""
        if self.closed:
            return
        for v, w in self.take_commands():
            self.command(now, v, w)
        with self._lock:
            v, w = self.applied
            if dt > 0.0:
                d = self.spec.drift
                self.truth = integrate_unicycle(self.truth, np.asarray(v), np.asarray(w), dt)
                v_odom, w_odom = d.wheel_scale * v, d.wheel_scale * w + d.heading_bias_rad_s
                self.pose = integrate_unicycle(self.pose, np.asarray(v_odom), np.asarray(w_odom), dt)
            due = now >= self._next_odom and not self._muted
            pose = self.pose.copy()
        if due:
            self._next_odom = max(self._next_odom + self.spec.odom_period_s, now)
            stamp = time.time_ns() + int(self.spec.clock_offset_s * 1e9)
            self.publish_odometry(pose, v, w, stamp)
            self.odom_published += 1
            source = self.spec.map_pose
            if source is not None:
                x, y, th = self.world_pose()
                n = self.spec.drift.map_noise_m
                dx, dy, dth = self._rng.normal(0.0, 1.0, 3) * np.array([n, n, 0.1 * n])
                self.publish_map_pose(encode_pose(source.ros_type, x + dx, y + dy, th + dth, stamp, source.frame))
                self.map_published += 1

    def command(self, now: float, v: float, w: float) -> None:
        """Record a command and hand it to the board."""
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

    def close(self) -> None:
        self.closed = True


R = TypeVar("R", bound=Tb3StandIn)


def router_of(router: str | Callable[[str], str], name: str) -> str:
    """The Zenoh endpoint stand-in ``name`` connects to: ``router`` itself, or ``router(name)``."""
    return router if isinstance(router, str) else router(name)


class StandInFleet(Generic[R]):
    """Several stand-ins stepped together by one physics thread (``PHYSICS_HZ``); a context manager."""

    def __init__(
        self, specs: Iterable[StandInSpec], make: Callable[[StandInSpec], R], physics_hz: float = PHYSICS_HZ
    ) -> None:
        self.robots: dict[str, R] = {}
        try:
            for spec in specs:
                if spec.name in self.robots:
                    raise ValueError(f"two stand-ins named {spec.name!r}")
                self.robots[spec.name] = make(spec)
        except BaseException:
            for robot in self.robots.values():
                robot.close()
            raise
        self._period = 1.0 / physics_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tb3-standins", daemon=True)
        self.errors: list[str] = []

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

    def report(self) -> dict[str, dict[str, Any]]:
        """Each robot's fleet-frame pose and what it was sent (the ground truth of a rehearsal), as JSON values."""
        out: dict[str, dict[str, Any]] = {}
        for name, robot in self.robots.items():
            log = robot.commands
            out[name] = {
                "world_pose": [float(x) for x in robot.world_pose()],
                "odom_published": robot.odom_published,
                "commands": log.received,
                "over_limit": log.over_limit,
                "max_abs_linear": log.max_abs_linear,
                "max_abs_angular": log.max_abs_angular,
                "last_command": list(log.last),
            }
        return out

    def __getitem__(self, name: str) -> R:
        return self.robots[name]

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for robot in self.robots.values():
            robot.close()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
