"""TurtleBot3 stand-ins speaking rmw_zenoh: one Zenoh session per robot, as a Jazzy robot's ROS context.

Each stand-in is what ros2/rmw_zenoh's ``docs/design.md`` says a turtlebot3_node in namespace ``/<ns>`` puts on
Zenoh: the liveliness tokens of node ``/<ns>/turtlebot3_node``, of its subscription on ``/<ns>/cmd_vel``
(``Twist`` on Humble-style robots, ``TwistStamped`` otherwise) and its publisher on ``/<ns>/odom``; odometry on
``<domain>/<ns>/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_...`` with the attachment in the layout of the robot's
release (``StandInSpec.attachment``: positional, or labelled as Jazzy 0.2.0-0.2.3), about every 50 ms. Commands are
taken from ``<domain>/<ns>/cmd_vel/<type>/<hash>`` only with a well-formed attachment of either layout (as
rmw_zenoh's subscriptions do); others are counted malformed. What it does with them is
:class:`simfleet.standins.tb3.Tb3StandIn`'s. It is built from :mod:`bridge.rmw_zenoh`'s key and token functions,
so it checks the bridge's side for consistency, not against rmw_zenoh_cpp itself (the golden tests do that).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from agent import codec
from agent.errors import CodecError
from bridge.rmw_zenoh import TURTLEBOT3_QOS, Attachment, data_key, entity_gid, entity_token, node_token
from bridge.rosnames import fully_qualified
from simfleet.standins.tb3 import PHYSICS_HZ, StandInFleet, StandInSpec, router_of
from simfleet.standins.zenoh_base import ZenohStandIn

NODE = "turtlebot3_node"


class RmwZenohTurtleBot(ZenohStandIn):
    """One stand-in on its own Zenoh session (a client of ``router``)."""

    def __init__(self, spec: StandInSpec, router: str) -> None:
        import zenoh

        super().__init__(spec, router)
        kind = codec.CMD_VEL_TYPENAMES[spec.cmd_vel_type]
        ns = "/" + spec.name.strip("/") if spec.name.strip("/") else "/"
        cmd, odom = fully_qualified(spec.name, "cmd_vel"), fully_qualified(spec.name, "odom")
        d = spec.domain_id
        self.cmd_key = data_key(d, cmd, kind, codec.rihs01(kind))
        self.odom_key = data_key(d, odom, codec.ODOMETRY, codec.rihs01(codec.ODOMETRY))
        zid = str(self._session.zid())
        self.tokens = [
            node_token(d, zid, 0, ns, NODE),
            entity_token(d, zid, 0, 10, "MS", ns, NODE, cmd, kind, codec.rihs01(kind), TURTLEBOT3_QOS),
            entity_token(d, zid, 0, 11, "MP", ns, NODE, odom, codec.ODOMETRY, codec.rihs01(codec.ODOMETRY),
                         TURTLEBOT3_QOS),
        ]  # fmt: skip
        self._gid = entity_gid(self.tokens[2])
        self._seq = 1
        for t in self.tokens:
            self.declare(self._session.liveliness().declare_token(t))
        self._pub: Any = self.declare(
            self._session.declare_publisher(self.odom_key, encoding=zenoh.Encoding.APPLICATION_CDR)
        )
        self.declare(self._session.declare_subscriber(self.cmd_key, self.on_command))
        self._map_pub: Any = None
        self._map_seq = 1
        self._map_gid = entity_gid(f"{self.tokens[0]}/map_pose")
        if spec.map_pose is not None:
            m = spec.map_pose
            self._map_pub = self.declare(
                self._session.declare_publisher(data_key(d, m.topic, m.ros_type, codec.rihs01(m.ros_type)))
            )

    def decode_command(self, sample: Any) -> tuple[float, float]:
        if sample.attachment is None:
            raise CodecError("no attachment")
        Attachment.unpack(sample.attachment.to_bytes())
        c = codec.decode_cmd_vel(sample.payload.to_bytes(), self.spec.cmd_vel_type)
        return c.linear_x, c.angular_z

    def publish_odometry(self, pose: np.ndarray, v: float, w: float, stamp_ns: int) -> None:
        ns = self.spec.name
        raw = codec.encode_odometry(
            codec.Odometry2D(float(pose[0]), float(pose[1]), float(pose[2]), v, w, stamp_ns, f"{ns}/odom",
                             f"{ns}/base_footprint")
        )  # fmt: skip
        attachment = Attachment(self._seq, time.time_ns(), self._gid).pack(self.spec.attachment)
        self._seq += 1
        self._pub.put(raw, attachment=attachment)

    def publish_map_pose(self, raw: bytes) -> None:
        attachment = Attachment(self._map_seq, time.time_ns(), self._map_gid).pack(self.spec.attachment)
        self._map_seq += 1
        self._map_pub.put(raw, attachment=attachment)


class RmwZenohFleet(StandInFleet[RmwZenohTurtleBot]):
    """Several rmw_zenoh stand-ins, each on its own Zenoh session connected to ``router`` (one endpoint for all,
    or a function of the robot's name: each robot's own rmw_zenohd)."""

    def __init__(
        self, specs: Iterable[StandInSpec], router: str | Callable[[str], str], physics_hz: float = PHYSICS_HZ
    ) -> None:
        super().__init__(specs, lambda spec: RmwZenohTurtleBot(spec, router_of(router, spec.name)), physics_hz)

    def __enter__(self) -> RmwZenohFleet:
        self.start()
        return self
