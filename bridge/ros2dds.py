"""The robot link for a TurtleBot3 behind zenoh-bridge-ros2dds: plain Zenoh keys ``ROBOT/cmd_vel`` and ``ROBOT/odom``.

zenoh-bridge-ros2dds maps the ROS topic ``/tb3_0/cmd_vel`` to the Zenoh key ``tb3_0/cmd_vel`` and carries each
DDS sample as is: CDR with its 4-byte encapsulation header, no attachment. The simulated fleet
(:mod:`simfleet.world.robots`) speaks exactly this, so a bridge cannot tell the two apart.
"""

from __future__ import annotations

import contextlib
import threading
import time
from types import TracebackType
from typing import Any

from agent import codec, keys
from bridge.errors import LinkError
from bridge.link import LinkSettings, LinkStats, OdometryHandler, RobotLink, VelocityCommand, deliver_odometry


class Ros2DdsLink:
    """:class:`bridge.link.RobotLink` over the keys of zenoh-bridge-ros2dds, on the bridge's Zenoh session."""

    def __init__(self, settings: LinkSettings) -> None:
        import zenoh

        if settings.session is None:
            raise LinkError(f"{settings.robot}: the ros2dds link needs a Zenoh session")
        self._settings = settings
        self._stats = LinkStats()
        self._handler: OdometryHandler | None = None
        self._lock = threading.Lock()
        self._closed = False
        s = settings.session
        self._pub: Any = s.declare_publisher(
            keys.cmd_vel(settings.robot),
            encoding=zenoh.Encoding.APPLICATION_CDR,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
            express=True,
        )
        self._sub: Any = s.declare_subscriber(keys.odom(settings.robot), self._on_odom)

    @property
    def robot(self) -> str:
        return self._settings.robot

    @property
    def stats(self) -> LinkStats:
        return self._stats

    def cmd_vel_matched(self) -> bool:
        """True once Zenoh routes ``cmd_vel`` to at least one subscriber (the robot's bridge is listening)."""
        return bool(self._pub.matching_status.matching)

    def send_velocity(self, cmd: VelocityCommand) -> None:
        raw = codec.encode_cmd_vel(self._settings.cmd_vel_type, cmd.linear_x, cmd.angular_z, cmd.stamp_ns, cmd.frame_id)
        with self._lock:
            if self._closed:
                return
            self._pub.put(raw)
        self._stats.add(cmd_sent=1)

    def set_odometry_handler(self, handler: OdometryHandler | None) -> None:
        self._handler = handler

    def _on_odom(self, sample: Any) -> None:
        rx = time.monotonic_ns()
        deliver_odometry(sample.payload.to_bytes(), rx, self._handler, self._stats)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        for entity in (self._sub, self._pub):
            with contextlib.suppress(Exception):  # the session may be closing already
                entity.undeclare()

    def __enter__(self) -> RobotLink:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def open_link(settings: LinkSettings) -> RobotLink:
    """The ``ros2dds`` backend's factory (see :data:`bridge.link.BACKEND_MODULES`)."""
    return Ros2DdsLink(settings)
