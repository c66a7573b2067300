"""The robot link for a TurtleBot3 behind zenoh-bridge-ros2dds: plain Zenoh keys ``ROBOT/cmd_vel`` and ``ROBOT/odom``.

zenoh-bridge-ros2dds maps the ROS topic ``/tb3_0/cmd_vel`` to the Zenoh key ``tb3_0/cmd_vel`` and carries each
DDS sample as is: CDR with its 4-byte encapsulation header, no attachment. The simulated fleet
(:mod:`simfleet.world.robots`) speaks exactly this, so a bridge cannot tell the two apart.

The key carries no type, and TwistStamped bytes read as Twist make a robot spin in place, so the link learns the
type of the robot's own cmd_vel subscription: for each ROS 2 subscription it routes, zenoh-bridge-ros2dds holds a
liveliness token :func:`route_token` (``@ros2_lv/<its zid>/MS/<key, / as §>/<ROS type, / as §>/<qos>``; its
``liveliness_mgt.rs``). While one for ``<robot>/cmd_vel`` has another type than the configured one, the link
refuses to drive (:class:`~bridge.linkbase.LinkBase`); with no such token (the simulated fleet, an older bridge)
it sends the configured type, as before.
"""

from __future__ import annotations

import time
from typing import Any

from agent import codec, keys
from bridge.link import LinkSettings, RobotLink
from bridge.linkbase import OutgoingCommand, ZenohLink
from bridge.rosnames import dds_type_name

SLASH = "§"
"""What zenoh-bridge-ros2dds writes for ``/`` inside one chunk of a liveliness token."""
TURTLEBOT3_ROUTE_QOS = ":1:0:0,10"
"""``<keyed>:<reliability>:<durability>:<history>,<depth>`` of turtlebot3_node's cmd_vel reader (keyless, reliable,
volatile, keep last 10) in a route token."""


def route_token(zid: str, key: str, ros_type: str, qos: str = TURTLEBOT3_ROUTE_QOS, kind: str = "MS") -> str:
    """The liveliness token zenoh-bridge-ros2dds ``zid`` holds for a route of ``key`` (``tb3_0/cmd_vel``) carrying
    ``ros_type`` (``geometry_msgs/msg/Twist``): ``MS`` for a ROS 2 subscription it feeds, ``MP`` for a publisher."""
    return f"@ros2_lv/{zid}/{kind}/{key.replace('/', SLASH)}/{ros_type.replace('/', SLASH)}/{qos}"


class Ros2DdsLink(ZenohLink):
    """:class:`bridge.link.RobotLink` over the keys of zenoh-bridge-ros2dds, on the bridge's Zenoh session."""

    backend = "ros2dds"

    def _declare(self, session: Any) -> None:
        cmd = keys.cmd_vel(self.robot)
        self._declare_cmd_publisher(session, cmd)
        self._subscribe_odom(session, keys.odom(self.robot), self._on_odom)
        routes = f"@ros2_lv/*/MS/{cmd.replace('/', SLASH)}/*/*"
        self._keep(session.liveliness().declare_subscriber(routes, self._on_route, history=True))

    def _on_route(self, sample: Any) -> None:
        """A route token of the robot's cmd_vel came or went: judge the type of the subscription it feeds."""
        import zenoh

        key = str(sample.key_expr)
        parts = key.split("/")
        if len(parts) != 6 or parts[4].count(SLASH) != 2:
            return
        type_name = dds_type_name(parts[4].replace(SLASH, "/"))
        with self._lock:
            if self._cmd_vel_reader(key, type_name if sample.kind == zenoh.SampleKind.PUT else None):
                self._judge_cmd_vel()

    def _topic_key(self, topic: str, ros_type: str) -> str:
        return topic.strip("/")

    def _publish(self, cmd: OutgoingCommand) -> None:
        kind = self._settings.cmd_vel_type
        self._pub.put(codec.encode_cmd_vel(kind, cmd.linear_x, cmd.angular_z, cmd.stamp_ns, cmd.frame_id))

    def _on_odom(self, sample: Any) -> None:
        rx = time.monotonic_ns()
        self._deliver_cdr(sample.payload.to_bytes(), rx)


def open_link(settings: LinkSettings) -> RobotLink:
    """The ``ros2dds`` backend's factory (see :data:`bridge.link.BACKEND_MODULES`)."""
    return Ros2DdsLink(settings)
