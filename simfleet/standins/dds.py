"""TurtleBot3 stand-ins on DDS: one Cyclone DDS participant per robot that behaves like turtlebot3_node.

Each stand-in subscribes ``rt/<ns>/cmd_vel`` (``Twist`` as on Humble or ``TwistStamped`` as on Jazzy) and
publishes ``rt/<ns>/odom`` (``nav_msgs/Odometry``, frames ``<ns>/odom`` -> ``<ns>/base_footprint``) about every
50 ms, with the QoS turtlebot3_node declares (reliable, keep last 10); what it does with them is
:class:`simfleet.standins.tb3.Tb3StandIn`'s (odometry from zero, last command kept, the board's steps and limits).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from bridge.dds import delete_entities, ros_qos
from bridge.ddsconfig import check_domain, require_cyclonedds, use_fastdds3_compat
from bridge.rosnames import dds_topic
from simfleet.standins.tb3 import PHYSICS_HZ, StandInFleet, StandInSpec, Tb3StandIn


class DdsTurtleBot(Tb3StandIn):
    """One stand-in robot on DDS: its participant, ``cmd_vel`` reader and ``odom`` writer."""

    def __init__(self, spec: StandInSpec) -> None:
        require_cyclonedds()
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from bridge import dds_types

        super().__init__(spec)
        self._t = dds_types
        check_domain(spec.domain_id, f"{spec.name}: domain_id")
        use_fastdds3_compat()
        qos = ros_qos()
        self._participant = DomainParticipant(spec.domain_id)
        self._cmd_type = dds_types.CMD_VEL_TYPES[spec.cmd_vel_type]
        self._cmd_t = Topic(self._participant, dds_topic(spec.name, "cmd_vel"), self._cmd_type, qos=qos)
        self._odom_t = Topic(self._participant, dds_topic(spec.name, "odom"), dds_types.Odometry, qos=qos)
        self._reader: Any = DataReader(self._participant, self._cmd_t, qos=qos)
        self._writer: Any = DataWriter(self._participant, self._odom_t, qos=qos)
        self._map: tuple[Any, Any, Any] | None = None
        if spec.map_pose is not None:
            kind = dds_types.POSE_TYPES[spec.map_pose.ros_type]
            topic = Topic(self._participant, "rt" + spec.map_pose.topic, kind, qos=qos)
            self._map = (kind, topic, DataWriter(self._participant, topic, qos=qos))

    def matched_writers(self) -> int:
        """How many ``cmd_vel`` writers (bridges) this robot's reader is matched with now."""
        return int(self._reader.get_subscription_matched_status().current_count)

    def take_commands(self) -> list[tuple[float, float]]:
        out = []
        for msg in self._reader.take(N=32):
            if isinstance(msg, self._cmd_type):
                twist = msg if isinstance(msg, self._t.Twist) else msg.twist
                out.append((float(twist.linear.x), float(twist.angular.z)))
        return out

    def publish_odometry(self, pose: np.ndarray, v: float, w: float, stamp_ns: int) -> None:
        t = self._t
        ns = self.spec.name
        position = t.Point(x=float(pose[0]), y=float(pose[1]))
        msg = t.Odometry(
            header=t.Header(stamp=t.Time.from_ns(stamp_ns), frame_id=f"{ns}/odom"),
            child_frame_id=f"{ns}/base_footprint",
            pose=t.PoseWithCovariance(pose=t.Pose(position=position, orientation=t.Quaternion.from_yaw(pose[2]))),
            twist=t.TwistWithCovariance(twist=t.twist_command(v, w)),
        )
        self._writer.write(msg)

    def publish_map_pose(self, raw: bytes) -> None:
        if self._map is not None:
            kind, _, writer = self._map
            writer.write(kind.deserialize(raw))

    def close(self) -> None:
        if self.closed:
            return
        super().close()
        map_entities = () if self._map is None else (self._map[2], self._map[1])
        delete_entities(self._reader, self._writer, *map_entities, self._cmd_t, self._odom_t, self._participant)


class DdsFleet(StandInFleet[DdsTurtleBot]):
    """Several DDS stand-ins, each with its own participant (as every real robot has its own ROS 2 process)."""

    def __init__(self, specs: Iterable[StandInSpec], physics_hz: float = PHYSICS_HZ) -> None:
        super().__init__(specs, DdsTurtleBot, physics_hz)

    def __enter__(self) -> DdsFleet:
        self.start()
        return self
