"""The one interface the bridge talks to a robot through: send a velocity command, receive odometry.

A :class:`RobotLink` hides *how* a TurtleBot3's ROS 2 topics are reached. Three paths exist, chosen per
robot by the fleet file's ``backend`` field:

- ``ros2dds``: the robot runs zenoh-bridge-ros2dds; ``<robot>/cmd_vel`` and ``<robot>/odom`` are plain
  Zenoh keys carrying CDR (``bridge/ros2dds.py``);
- ``rmw_zenoh``: the robot runs ROS 2 with rmw_zenoh; keys carry the domain, type name and type hash, and
  every sample has the 33-byte attachment (``bridge/rmw_zenoh.py``);
- ``dds``: a stock robot, reached straight over DDS (``bridge/dds.py``).

What crosses this interface is already decoded and in SI units: linear velocity in m/s, angular
velocity in rad/s, positions in m, headings in rad, times in ns. The robot's own odometry frame is used
as is (it starts at zero on every boot); turning it into the fleet frame is the bridge's job
(``bridge/tb3.py``), not the link's. A link encodes Twist or TwistStamped as ``LinkSettings.cmd_vel_type``
says, counts what it sent and received, and counts and drops any sample it cannot decode or that holds
a non-finite number; it never raises for a bad sample.

A link is a context manager; leaving it undeclares everything it declared. It does not own the Zenoh
session it is given (the bridge process does).
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

from bridge.errors import LinkError

if TYPE_CHECKING:
    import zenoh

CmdVelType = Literal["Twist", "TwistStamped"]
Backend = Literal["ros2dds", "rmw_zenoh", "dds"]


@dataclass(frozen=True)
class VelocityCommand:
    """A TurtleBot3 command: ``linear_x`` (m/s) along the robot's heading, ``angular_z`` (rad/s) anticlockwise.

    ``stamp_ns`` (ns since the Unix epoch) fills the header of a TwistStamped; ``frame_id`` too
    (turtlebot3_node ignores it). A Twist carries neither.
    """

    linear_x: float
    angular_z: float
    stamp_ns: int = 0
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
    """What a link has done: commands sent, odometry samples delivered, dropped as malformed, dropped unhandled."""

    cmd_sent: int = 0
    odom_received: int = 0
    odom_malformed: int = 0
    odom_unhandled: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add(
        self, *, cmd_sent: int = 0, odom_received: int = 0, odom_malformed: int = 0, odom_unhandled: int = 0
    ) -> None:
        """Thread-safe increment (links count from receive threads)."""
        with self._lock:
            self.cmd_sent += cmd_sent
            self.odom_received += odom_received
            self.odom_malformed += odom_malformed
            self.odom_unhandled += odom_unhandled

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return {
                "cmd_sent": self.cmd_sent,
                "odom_received": self.odom_received,
                "odom_malformed": self.odom_malformed,
                "odom_unhandled": self.odom_unhandled,
            }


def deliver_odometry(raw: bytes, rx_ns: int, handler: OdometryHandler | None, stats: LinkStats) -> None:
    """Decode one nav_msgs/Odometry CDR sample received at ``rx_ns`` (monotonic) and hand it to ``handler``.

    A sample that does not decode is counted as malformed, one with no handler yet as unhandled; neither raises.
    """
    from agent import codec
    from agent.errors import CodecError

    try:
        o = codec.decode_odometry(raw)
    except CodecError:
        stats.add(odom_malformed=1)
        return
    if handler is None:
        stats.add(odom_unhandled=1)
        return
    stats.add(odom_received=1)
    handler(OdometrySample(o.x, o.y, o.yaw, o.linear_x, o.angular_z, o.stamp_ns, rx_ns, o.frame_id, o.child_frame_id))


@dataclass(frozen=True)
class LinkSettings:
    """Everything a link needs to reach one robot.

    ``robot`` is the ROS namespace without slashes (``tb3_0``); topics are ``<robot>/cmd_vel`` and
    ``<robot>/odom``. ``session`` is the bridge's open Zenoh session (used by ``ros2dds`` and
    ``rmw_zenoh``; ``None`` for ``dds``). ``ros_domain_id`` is the ROS 2 domain (``rmw_zenoh``'s key
    prefix, ``dds``'s DDS domain). ``options`` holds backend-specific settings from the fleet file.
    """

    robot: str
    cmd_vel_type: CmdVelType = "TwistStamped"
    session: zenoh.Session | None = None
    ros_domain_id: int = 0
    options: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class RobotLink(Protocol):
    """A connection to one robot's ``cmd_vel`` and ``odom``.

    - :meth:`send_velocity` publishes one command now (encoded per ``LinkSettings.cmd_vel_type``) and
      counts it in :attr:`stats`; it must not block for long (the bridge calls it at its command rate).
    - :meth:`set_odometry_handler` installs the callback given every valid odometry sample; samples
      arriving before a handler is installed are counted in ``stats.odom_unhandled`` and dropped.
      Malformed or non-finite samples are counted in ``stats.odom_malformed`` and never reach the handler.
    - :meth:`close` (also ``__exit__``) undeclares everything; calling it twice is harmless.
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
}
"""Backend name -> module exposing ``open_link(settings: LinkSettings) -> RobotLink`` (imported lazily)."""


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
