"""TurtleBot3s at the ROS level: what turtlebot3_node behind zenoh-bridge-ros2dds looks like on Zenoh.

Each simulated robot subscribes to ``ROBOT/cmd_vel`` (Twist or TwistStamped, as its fleet entry says) and
publishes ``ROBOT/odom`` (nav_msgs/Odometry, frames ``ROBOT/odom`` and ``ROBOT/base_footprint``) at the odometry
rate (about 20 Hz, like turtlebot3_node). Like the real robot, odometry starts at (0, 0, 0) and the last
command is kept until another arrives: nothing here ever stops a robot on its own. Commands are clipped
at the model's limits (Burger 0.22 m/s, 2.84 rad/s; Waffle Pi 0.26 m/s, 1.82 rad/s).

Each robot's Zenoh side is, by default, a client of the fleet's router, as zenoh-bridge-ros2dds on a robot whose
agent and bridge run on the base station (deploy ``runs: base``). Given an endpoint for a robot, its Zenoh side is a
router of its own listening there and linked to the fleet's router instead, as zenoh-bridge-ros2dds in router mode
on a robot whose agent and bridge run on it (``runs: robot``): that robot's bridge, guard and agent connect to it,
so its commands, the zero included, still reach it when the fleet's router is gone. The robot and its router live
and die together, in this process.

With the fleet file's ``drift`` the odometry errs (a wheel-scale error, a heading bias rate) while the robot moves
exactly; a robot whose ``pose`` is a map source (``amcl``, ``mocap``) also publishes its true fleet-frame pose plus
a little noise on that topic (``ROBOT/amcl_pose``, each odometry tick), as AMCL or motion capture would.

Motion is exact: between two commands the pose follows the arc of the command in force
(:func:`agent.kinematics.integrate_unicycle`), integrated up to each command's arrival and each odometry tick.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from agent import codec, keys
from agent.codec import CmdVelType, Odometry2D
from agent.defaults import ROBOT_MODELS
from agent.errors import CodecError, ConfigError
from agent.fleetfile import Fleet
from agent.kinematics import integrate_unicycle
from agent.sources import DriftSpec
from agent.transport import Publisher, Received, Transport
from bridge.pose import PoseSource, encode_pose, pose_source
from bridge.tb3 import Placement


@dataclass
class RobotCounters:
    cmd_received: int = 0
    cmd_malformed: int = 0
    odom_sent: int = 0


class SimRobot:
    """One TurtleBot3's kinematics in its own odometry frame; times in seconds of ``clock``.

    ``drift`` makes its odometry err as a real one does (:class:`agent.sources.DriftSpec`): :attr:`pose` is what the
    odometry reads, :attr:`truth` where the robot really is (both in the odometry frame, zero at the start);
    :meth:`map_pose` is the truth in the fleet frame (``start`` composed with it) plus noise, as AMCL or a motion
    capture system would see it.
    """

    def __init__(
        self,
        name: str,
        cmd_vel_type: CmdVelType,
        v_max: float,
        w_max: float,
        clock: Callable[[], float],
        *,
        start: tuple[float, float, float] = (0.0, 0.0, 0.0),
        drift: DriftSpec | None = None,
        seed: int = 0,
    ) -> None:
        self.name = name
        self.cmd_vel_type = cmd_vel_type
        self.v_max, self.w_max = v_max, w_max
        self._clock = clock
        self._lock = threading.Lock()
        self.pose = np.zeros(3)
        self.truth = np.zeros(3)
        self.start = start
        self.drift = drift or DriftSpec()
        self._rng = np.random.default_rng(seed)
        self.v = self.w = 0.0
        self._t = clock()
        self.counters = RobotCounters()

    def _advance(self, now: float) -> None:
        dt = now - self._t
        if dt > 0.0:
            d = self.drift
            self.truth = integrate_unicycle(self.truth, np.array(self.v), np.array(self.w), dt)
            v_odom, w_odom = d.wheel_scale * self.v, d.wheel_scale * self.w + d.heading_bias_rad_s
            self.pose = integrate_unicycle(self.pose, np.array(v_odom), np.array(w_odom), dt)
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

    def world_pose(self) -> tuple[float, float, float]:
        """Where the robot really is in the fleet frame now (x m, y m, heading rad)."""
        with self._lock:
            self._advance(self._clock())
            x, y, th = (float(q) for q in self.truth)
        return Placement(*self.start).to_fleet(x, y, th)

    def map_pose(self) -> tuple[float, float, float]:
        """:meth:`world_pose` plus ``drift.map_noise_m`` of Gaussian noise per axis (a tenth of it in rad on the
        heading)."""
        x, y, th = self.world_pose()
        n = self.drift.map_noise_m
        dx, dy, dth = self._rng.normal(0.0, 1.0, 3) * np.array([n, n, 0.1 * n]) if n > 0 else (0.0, 0.0, 0.0)
        return x + float(dx), y + float(dy), th + float(dth)


class SimFleetRobots:
    """Every robot of a fleet; :meth:`tick` publishes one odometry sample per robot.

    A robot named in ``routers`` (name -> endpoint) is on a router session of its own listening there and linked
    to the fleet's router (see the module docstring), or to its ``upstream`` router (name -> endpoint: its site's,
    in a fleet of several routers); the others are on ``transport``.
    """

    def __init__(
        self,
        fleet: Fleet,
        transport: Transport,
        routers: Mapping[str, str] | None = None,
        upstream: Mapping[str, str] | None = None,
    ) -> None:
        from agent.zconfig import build_config

        routers, upstream = dict(routers or {}), dict(upstream or {})
        unknown = sorted((set(routers) | set(upstream)) - set(fleet.robot_names))
        if unknown:
            raise ConfigError(fleet.source, [f"robot routers for robots the fleet does not have: {', '.join(unknown)}"])
        self.robots: list[SimRobot] = []
        self._pubs: list[Publisher] = []
        self._own: list[Transport] = []
        self._map: list[tuple[int, SimRobot, Publisher, PoseSource]] = []
        """The robots (index, robot) whose pose source is a map source, with the publisher of their map pose."""
        shared: dict[str, SimRobot] = {}
        try:
            for r in fleet.spec.robots:
                t = transport
                endpoint = routers.get(r.name)
                if endpoint is not None:
                    cfg = build_config(
                        "router",
                        connect=[upstream[r.name]] if r.name in upstream else fleet.spec.zenoh.router,
                        listen=[endpoint],
                        tls=fleet.spec.zenoh.tls,
                        source=f"{fleet.source} (router of {r.name})",
                    )
                    t = Transport(cfg, f"router of {r.name}").__enter__()
                    self._own.append(t)
                v_max, w_max = ROBOT_MODELS[r.model].v_max, ROBOT_MODELS[r.model].w_max
                start = (float(r.start[0]), float(r.start[1]), float(r.start[2]))
                robot = SimRobot(r.name, r.cmd_vel_guess, v_max, w_max, time.monotonic, start=start,
                                 drift=fleet.drift(r.name), seed=len(self.robots))  # fmt: skip
                self.robots.append(robot)
                self._pubs.append(t.publisher(keys.odom(r.name)))
                source = pose_source(fleet.pose(r.name), r.name)
                if source is not None:
                    self._map.append((len(self.robots) - 1, robot, t.publisher(source.topic.strip("/")), source))
                if t is transport:
                    shared[keys.cmd_vel(r.name)] = robot
                else:
                    t.subscribe(keys.cmd_vel(r.name), self._on_cmd(robot))
            if shared:
                # One subscription for every robot on the shared session: zenoh-python gives each subscriber a
                # thread of its own, and a hundred of them waking at 20 Hz each compete for one interpreter.
                transport.subscribe(keys.cmd_vel("*"), self._on_shared_cmd(shared))
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _on_cmd(robot: SimRobot) -> Callable[[Received], None]:
        def cb(rx: Received) -> None:
            robot.on_cmd_vel(rx.payload)

        return cb

    @staticmethod
    def _on_shared_cmd(robots: dict[str, SimRobot]) -> Callable[[Received], None]:
        def cb(rx: Received) -> None:
            robot = robots.get(rx.key)
            if robot is not None:  # another fleet's robot on the same router: not ours
                robot.on_cmd_vel(rx.payload)

        return cb

    def tick(self, slot: int = 0, slots: int = 1) -> None:
        """Publish the odometry (and map pose) of the robots ``k`` with ``k % slots == slot``: all by default."""
        now = time.time_ns()
        for k, (robot, pub) in enumerate(zip(self.robots, self._pubs, strict=True)):
            if k % slots == slot:
                pub.put(codec.encode_odometry(robot.odometry(now)))
        for k, robot, pub, source in self._map:
            if k % slots == slot:
                x, y, th = robot.map_pose()
                pub.put(encode_pose(source.ros_type, x, y, th, now, source.frame))

    def counters(self) -> dict[str, dict[str, int]]:
        return {r.name: vars(r.counters).copy() for r in self.robots}

    def published(self) -> dict[str, int]:
        """Messages put on the robots' own router sessions, per key (those on the shared session it counts)."""
        out: dict[str, int] = {}
        for t in self._own:
            out.update(t.published())
        return out

    def received(self) -> dict[str, int]:
        """Samples delivered on the robots' own router sessions, per key expression."""
        out: dict[str, int] = {}
        for t in self._own:
            out.update(t.received())
        return out

    def close(self) -> None:
        """Close the robots' own router sessions (the shared one belongs to the caller)."""
        for t in reversed(self._own):
            with contextlib.suppress(Exception):
                t.close()
        self._own.clear()
