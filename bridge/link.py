"""The one interface the bridge talks to a robot through: send a velocity command, receive odometry.

A :class:`RobotLink` hides *how* a TurtleBot3's ROS 2 topics are reached. Four paths exist, chosen per
robot by the fleet file's ``backend`` field:

- ``ros2dds``: the robot runs zenoh-bridge-ros2dds; ``<robot>/cmd_vel`` and ``<robot>/odom`` are plain
  Zenoh keys carrying CDR (``bridge/ros2dds.py``);
- ``rmw_zenoh``: the robot runs ROS 2 with rmw_zenoh; keys carry the domain, type name and type hash, and
  every sample has the 33-byte attachment (``bridge/rmw_zenoh.py``);
- ``dds``: a stock robot, reached straight over DDS (``bridge/dds.py``);
- ``rclpy``: the bridge as a ROS 2 node of the robot's graph, through the host's rclpy and RMW
  (``bridge/rclpy_link.py``).

What crosses this interface is already decoded and in SI units: linear velocity in m/s, angular
velocity in rad/s, positions in m, headings in rad, times in ns. The robot's own odometry frame is used
as is (it starts at zero on every boot); turning it into the fleet frame is the bridge's job
(``bridge/tb3.py``), not the link's. A link encodes Twist or TwistStamped as ``LinkSettings.cmd_vel_type``
says, counts what it sent and received, and counts and drops any sample it cannot decode or that holds
a non-finite number; it never raises for a bad sample.

Every backend keeps one command contract, written once in :class:`bridge.linkbase.LinkBase`: a non-finite
command goes out as zero velocity, an over-limit one clamped to ``LinkSettings.v_max`` / ``w_max``, both
counted; a command's stamp is the caller's or the link's wall clock at the send; a command sent after
``close`` is dropped and counted.

A link is a context manager; leaving it undeclares everything it declared. It does not own the Zenoh
session it is given (the bridge process does).
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

from bridge.errors import LinkError

if TYPE_CHECKING:
    import zenoh

    from agent.fleetfile import Fleet
    from bridge.pose import PoseSource

CmdVelType = Literal["Twist", "TwistStamped"]
Backend = Literal["ros2dds", "rmw_zenoh", "dds", "rclpy"]


@dataclass(frozen=True)
class VelocityCommand:
    """A TurtleBot3 command: ``linear_x`` (m/s) along the robot's heading, ``angular_z`` (rad/s) anticlockwise.

    ``stamp_ns`` (ns since the Unix epoch) is the command's stamp; ``None`` lets the link stamp it with its
    wall clock when it sends (:func:`bridge.linkbase.command_stamp`). It fills the header of a TwistStamped,
    and the sample's source timestamp (rmw_zenoh, dds) whatever the type; ``frame_id`` fills the header too
    (turtlebot3_node ignores it).
    """

    linear_x: float
    angular_z: float
    stamp_ns: int | None = None
    frame_id: str = ""


@dataclass(frozen=True)
class OdometrySample:
    """One nav_msgs/Odometry from the robot, in the robot's own odometry frame.

    ``x``, ``y`` (m) and ``yaw`` (rad, from the orientation quaternion) of ``base_footprint`` in ``odom``;
    ``linear_x`` (m/s) and ``angular_z`` (rad/s) from the twist; ``stamp_ns`` is the header stamp;
    ``received_ns`` is ``time.monotonic_ns()`` when the link got the sample (staleness and latency are
    measured against it, never against the robot's clock).
    """

    x: float
    y: float
    yaw: float
    linear_x: float
    angular_z: float
    stamp_ns: int
    received_ns: int
    frame_id: str = "odom"
    child_frame_id: str = "base_footprint"


OdometryHandler = Callable[[OdometrySample], None]
"""Called once per valid odometry sample, from whatever thread the link receives on; keep it short."""


@dataclass
class LinkStats:
    """What a link has done.

    ``cmd_sent`` commands left it, ``cmd_nonfinite`` of them as zero velocity in place of a non-finite one and
    ``cmd_clamped`` clamped to the limits; ``cmd_after_close`` were dropped because the link was closed.
    ``odom_received`` odometry samples reached the handler; ``odom_malformed`` were dropped as undecodable or
    non-finite, ``odom_unhandled`` for want of a handler. ``cmd_refused`` were not sent because the robot's
    own cmd_vel reader is not known to read the type the link would send; ``cmd_vel_refusal`` says why, in one
    line, while that lasts (``None``: the link may drive).
    """

    cmd_sent: int = 0
    cmd_nonfinite: int = 0
    cmd_clamped: int = 0
    cmd_after_close: int = 0
    odom_received: int = 0
    odom_malformed: int = 0
    odom_unhandled: int = 0
    cmd_refused: int = 0
    odom_wrong_frame: int = 0
    """Odometry samples dropped for frame ids other than the robot's ``odom``/``base_footprint``."""
    pose_received: int = 0
    """Map-frame poses (``LinkSettings.pose``) handed over; ``pose_malformed`` did not decode, ``pose_wrong_frame``
    were in another frame than the source's: both dropped."""
    pose_malformed: int = 0
    pose_wrong_frame: int = 0
    cmd_vel_refusal: str | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add(
        self,
        *,
        cmd_sent: int = 0,
        cmd_nonfinite: int = 0,
        cmd_clamped: int = 0,
        cmd_after_close: int = 0,
        odom_received: int = 0,
        odom_malformed: int = 0,
        odom_unhandled: int = 0,
        cmd_refused: int = 0,
        odom_wrong_frame: int = 0,
        pose_received: int = 0,
        pose_malformed: int = 0,
        pose_wrong_frame: int = 0,
    ) -> None:
        """Thread-safe increment (links count from receive threads)."""
        with self._lock:
            self.cmd_sent += cmd_sent
            self.cmd_nonfinite += cmd_nonfinite
            self.cmd_clamped += cmd_clamped
            self.cmd_after_close += cmd_after_close
            self.odom_received += odom_received
            self.odom_malformed += odom_malformed
            self.odom_unhandled += odom_unhandled
            self.cmd_refused += cmd_refused
            self.odom_wrong_frame += odom_wrong_frame
            self.pose_received += pose_received
            self.pose_malformed += pose_malformed
            self.pose_wrong_frame += pose_wrong_frame

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return {
                "cmd_sent": self.cmd_sent,
                "cmd_nonfinite": self.cmd_nonfinite,
                "cmd_clamped": self.cmd_clamped,
                "cmd_after_close": self.cmd_after_close,
                "odom_received": self.odom_received,
                "odom_malformed": self.odom_malformed,
                "odom_unhandled": self.odom_unhandled,
                "cmd_refused": self.cmd_refused,
                "odom_wrong_frame": self.odom_wrong_frame,
                "pose_received": self.pose_received,
                "pose_malformed": self.pose_malformed,
                "pose_wrong_frame": self.pose_wrong_frame,
            }


@dataclass(frozen=True)
class LinkSettings:
    """Everything a link needs to reach one robot.

    ``robot`` is the ROS namespace without slashes (``tb3_0``); topics are ``<robot>/cmd_vel`` and
    ``<robot>/odom``. ``session`` is the bridge's open Zenoh session (used by ``ros2dds`` and
    ``rmw_zenoh``; ``None`` for ``dds``). ``ros_domain_id`` is the ROS 2 domain (``rmw_zenoh``'s key
    prefix, ``dds``'s DDS domain). ``options`` holds backend-specific settings from the fleet file.
    ``v_max`` (m/s) and ``w_max`` (rad/s) bound every command the link sends (the robot's limits, as the
    bridge applies them: :meth:`agent.fleetfile.Fleet.limits`). ``wall_ns`` is the wall clock (ns since the
    Unix epoch) that stamps a command sent without a stamp. ``cmd_vel_auto``: send in whatever type the robot's
    own cmd_vel reader has (learnt from its graph; ``dds`` and ``rclpy`` only so far) rather than ``cmd_vel_type``.
    ``pose``: a map-frame pose topic the link subscribes too (:mod:`bridge.pose`; ``None``: odometry alone).
    """

    robot: str
    cmd_vel_type: CmdVelType = "TwistStamped"
    session: zenoh.Session | None = None
    ros_domain_id: int = 0
    options: dict[str, Any] = field(default_factory=dict)
    v_max: float = field(kw_only=True)
    w_max: float = field(kw_only=True)
    wall_ns: Callable[[], int] = field(default=time.time_ns, kw_only=True, repr=False, compare=False)
    cmd_vel_auto: bool = field(default=False, kw_only=True)
    pose: PoseSource | None = field(default=None, kw_only=True)


@runtime_checkable
class RobotLink(Protocol):
    """A connection to one robot's ``cmd_vel`` and ``odom``.

    - :meth:`send_velocity` publishes one command now (encoded per ``LinkSettings.cmd_vel_type``), never
      a non-finite or over-limit one, and counts it in :attr:`stats`; it must not block for long (the
      bridge calls it at its command rate). After :meth:`close` it sends nothing and counts the command in
      ``stats.cmd_after_close``; it does not raise.
    - :meth:`set_odometry_handler` installs the callback given every valid odometry sample; samples
      arriving before a handler is installed are counted in ``stats.odom_unhandled`` and dropped.
      Malformed or non-finite samples are counted in ``stats.odom_malformed`` and never reach the handler.
    - :meth:`close` (also ``__exit__``) undeclares everything; a second call does nothing.
    """

    @property
    def robot(self) -> str: ...

    @property
    def stats(self) -> LinkStats: ...

    def send_velocity(self, cmd: VelocityCommand) -> None: ...

    def set_odometry_handler(self, handler: OdometryHandler | None) -> None: ...

    def close(self) -> None: ...

    def __enter__(self) -> RobotLink: ...

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None: ...


LinkFactory = Callable[[LinkSettings], RobotLink]
"""``open_<backend>_link(settings) -> RobotLink``: each backend module exposes one (``open_link``)."""

BACKEND_MODULES: dict[str, str] = {
    "ros2dds": "bridge.ros2dds",
    "rmw_zenoh": "bridge.rmw_zenoh",
    "dds": "bridge.dds",
    "rclpy": "bridge.rclpy_link",
}
"""Backend name -> module exposing ``open_link(settings: LinkSettings) -> RobotLink`` (imported lazily)."""


def fleet_link_settings(
    fleet: Fleet,
    robot: str,
    session: zenoh.Session | None,
    node_name: str | None = None,
    wall_ns: Callable[[], int] | None = None,
) -> LinkSettings:
    """The settings of ``robot``'s link as its fleet file gives them: cmd_vel type, domain, options, limits.

    ``node_name`` names the link's node where the backend has nodes (``rmw_zenoh``, ``rclpy``), so a second process
    on the same robot (the guard) shows up in the robot's ROS graph under a name of its own; ``wall_ns`` is the
    clock that stamps commands (default: the system's).
    """
    from bridge.pose import pose_source

    entry = fleet.robot(robot)
    v_max, w_max = fleet.limits(robot)
    options = dict(entry.options)
    if entry.backend == "rmw_zenoh":
        for k, v in entry.rmw_zenoh.model_dump().items():
            options.setdefault(k, v)
    if node_name is not None and entry.backend in ("rmw_zenoh", "rclpy"):
        options.setdefault("node_name", node_name)
    return LinkSettings(
        robot=robot,
        cmd_vel_type=entry.cmd_vel_guess,
        cmd_vel_auto=entry.cmd_vel == "auto",
        session=session,
        ros_domain_id=entry.ros_domain_id,
        options=options,
        v_max=v_max,
        w_max=w_max,
        pose=pose_source(fleet.pose(robot), robot_namespace(robot, options)),
        **({} if wall_ns is None else {"wall_ns": wall_ns}),
    )


def robot_namespace(robot: str, options: dict[str, Any]) -> str:
    """The robot's ROS namespace, or its name when ``options.namespace`` is unusable (its link says why on open)."""
    from bridge.rosnames import ros_namespace

    try:
        return ros_namespace(robot, options)
    except ValueError:
        return robot


def shares_session(backend: str) -> bool:
    """Whether a robot's bridge or guard may share its process's Zenoh session with other robots': only behind
    zenoh-bridge-ros2dds (plain keys); an rmw_zenoh or DDS link's graph entities name their session."""
    return backend == "ros2dds"


def zenoh_published(backend: str, robot: str, cmd_sent: int) -> dict[str, int]:
    """What a link put on Zenoh keys of the fleet's own router, per key: ``ros2dds``'s ``cmd_vel`` (the other
    backends put cmd_vel on DDS or on rmw_zenoh's keys, which no recording of the fleet counts)."""
    from agent import keys

    return {keys.cmd_vel(robot): cmd_sent} if backend == "ros2dds" and cmd_sent else {}


def open_link(backend: str, settings: LinkSettings) -> RobotLink:
    """Open the link of ``backend`` for ``settings.robot``; :class:`LinkError` if the backend is unknown or missing."""
    module_name = BACKEND_MODULES.get(backend)
    if module_name is None:
        raise LinkError(f"{settings.robot}: unknown backend {backend!r} (known: {', '.join(BACKEND_MODULES)})")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise LinkError(f"{settings.robot}: backend {backend!r} is not available ({exc})") from None
    factory: LinkFactory | None = getattr(module, "open_link", None)
    if factory is None:
        raise LinkError(f"{settings.robot}: {module_name} has no open_link()")
    return factory(settings)
