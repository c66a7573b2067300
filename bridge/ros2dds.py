"""The robot link for a TurtleBot3 behind zenoh-bridge-ros2dds: plain Zenoh keys ``ROBOT/cmd_vel`` and ``ROBOT/odom``.

zenoh-bridge-ros2dds maps the ROS topic ``/tb3_0/cmd_vel`` to the Zenoh key ``tb3_0/cmd_vel`` and carries each
DDS sample as is: CDR with its 4-byte encapsulation header, no attachment. The simulated fleet
(:mod:`simfleet.world.robots`) speaks exactly this, so a bridge cannot tell the two apart.
"""

from __future__ import annotations

import time
from typing import Any

from agent import codec, keys
from bridge.link import LinkSettings, RobotLink
from bridge.linkbase import OutgoingCommand, ZenohLink


class Ros2DdsLink(ZenohLink):
    """:class:`bridge.link.RobotLink` over the keys of zenoh-bridge-ros2dds, on the bridge's Zenoh session."""

    backend = "ros2dds"

    def _declare(self, session: Any) -> None:
        self._declare_cmd_publisher(session, keys.cmd_vel(self.robot))
        self._subscribe_odom(session, keys.odom(self.robot), self._on_odom)

    def _publish(self, cmd: OutgoingCommand) -> None:
        kind = self._settings.cmd_vel_type
        self._pub.put(codec.encode_cmd_vel(kind, cmd.linear_x, cmd.angular_z, cmd.stamp_ns, cmd.frame_id))

    def _on_odom(self, sample: Any) -> None:
        rx = time.monotonic_ns()
        self._deliver_cdr(sample.payload.to_bytes(), rx)


def open_link(settings: LinkSettings) -> RobotLink:
    """The ``ros2dds`` backend's factory (see :data:`bridge.link.BACKEND_MODULES`)."""
    return Ros2DdsLink(settings)
