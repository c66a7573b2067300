"""TurtleBot3 stand-ins behind zenoh-bridge-ros2dds: one Zenoh session per robot, as the robot's own bridge.

zenoh-bridge-ros2dds with ``namespace: /<robot>`` on a robot launched without a namespace carries the DDS
samples of ``/cmd_vel`` and ``/odom`` as they are on the Zenoh keys ``<robot>/cmd_vel`` and ``<robot>/odom``
(CDR with its encapsulation header, no attachment). Each stand-in is a Zenoh client of ``router`` (the robot's
own zenoh-bridge-ros2dds when the robot's agent and bridge run on it) that does exactly that; what it does with
the commands is :class:`simfleet.standins.tb3.Tb3StandIn`'s, its session
:class:`simfleet.standins.zenoh_base.ZenohStandIn`'s.
Commands that do not decode as the robot's cmd_vel type are counted malformed. Like zenoh-bridge-ros2dds, each
holds the liveliness token of its cmd_vel route with the robot's type (:func:`bridge.ros2dds.route_token`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from agent import codec, keys
from bridge.ros2dds import route_token
from simfleet.standins.tb3 import PHYSICS_HZ, StandInFleet, StandInSpec, router_of
from simfleet.standins.zenoh_base import ZenohStandIn


class Ros2DdsTurtleBot(ZenohStandIn):
    """One stand-in on its own Zenoh session (a client of ``router``), on the keys of zenoh-bridge-ros2dds."""

    def __init__(self, spec: StandInSpec, router: str) -> None:
        import zenoh

        super().__init__(spec, router)
        s = self._session
        self._pub: Any = self.declare(
            s.declare_publisher(keys.odom(spec.name), encoding=zenoh.Encoding.APPLICATION_CDR)
        )
        self.declare(s.declare_subscriber(keys.cmd_vel(spec.name), self.on_command))
        self._map_pub: Any = None
        if spec.map_pose is not None:
            self._map_pub = self.declare(
                s.declare_publisher(spec.map_pose.topic.strip("/"), encoding=zenoh.Encoding.APPLICATION_CDR)
            )
        route = route_token(str(s.zid()), keys.cmd_vel(spec.name), codec.CMD_VEL_TYPENAMES[spec.cmd_vel_type])
        self.declare(s.liveliness().declare_token(route))

    def decode_command(self, sample: Any) -> tuple[float, float]:
        c = codec.decode_cmd_vel(sample.payload.to_bytes(), self.spec.cmd_vel_type)
        return c.linear_x, c.angular_z

    def publish_odometry(self, pose: np.ndarray, v: float, w: float, stamp_ns: int) -> None:
        raw = codec.encode_odometry(
            codec.Odometry2D(float(pose[0]), float(pose[1]), float(pose[2]), v, w, stamp_ns, "odom", "base_footprint")
        )
        self._pub.put(raw)

    def publish_map_pose(self, raw: bytes) -> None:
        self._map_pub.put(raw)


class Ros2DdsFleet(StandInFleet[Ros2DdsTurtleBot]):
    """Several stand-ins, each on its own Zenoh session connected to ``router`` (one endpoint for all, or a
    function of the robot's name: each robot's own zenoh-bridge-ros2dds)."""

    def __init__(
        self, specs: Iterable[StandInSpec], router: str | Callable[[str], str], physics_hz: float = PHYSICS_HZ
    ) -> None:
        super().__init__(specs, lambda spec: Ros2DdsTurtleBot(spec, router_of(router, spec.name)), physics_hz)

    def __enter__(self) -> Ros2DdsFleet:
        self.start()
        return self
