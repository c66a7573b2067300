"""The ROS 2 message types a TurtleBot3 speaks, as Cyclone DDS ``IdlStruct`` types with their DDS names.

ROS 2 publishes ``geometry_msgs/msg/Twist`` as the DDS type ``geometry_msgs::msg::dds_::Twist_`` (and so on);
a DDS reader or writer only matches a ROS 2 node's when the type name is exactly this. The members follow the
``.msg`` definitions field by field, so Cyclone's XCDR1 serialization of these structs is the same CDR that
rosbags (``agent.codec``) produces: ``tests/bridge/test_dds.py`` pins both against golden bytes.
No ``from __future__ import annotations`` here: Cyclone resolves the member annotations at run time.

Importing this module needs the optional ``cyclonedds`` package (``pip install triform[dds]``); nothing
outside the DDS backend and the DDS stand-in imports it.
"""

from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, uint32

from agent.codec import quaternion_from_yaw, yaw_from_quaternion

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0

    @classmethod
    def from_ns(cls, ns: int) -> "Time":
        sec, nsec = divmod(int(ns), 1_000_000_000)
        return cls(sec=sec, nanosec=nsec)

    def to_ns(self) -> int:
        return int(self.sec) * 1_000_000_000 + int(self.nanosec)


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0

    @classmethod
    def from_yaw(cls, yaw: float) -> "Quaternion":
        """Rotation by ``yaw`` (rad) about z."""
        x, y, z, w = quaternion_from_yaw(yaw)
        return cls(x=x, y=y, z=z, w=w)

    def yaw(self) -> float:
        """Heading (rad) of the rotation about z (the other two angles are ignored: a TurtleBot3 stays flat)."""
        return yaw_from_quaternion(self.x, self.y, self.z, self.w)


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


def _zeros36() -> list[float]:
    return [0.0] * 36


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=_zeros36)  # type: ignore[type-arg,valid-type,assignment]


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=_zeros36)  # type: ignore[type-arg,valid-type,assignment]


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class PoseWithCovarianceStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"):
    header: Header = field(default_factory=Header)
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)


POSE_TYPES: dict[str, type[PoseStamped] | type[PoseWithCovarianceStamped]] = {
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "geometry_msgs/msg/PoseWithCovarianceStamped": PoseWithCovarianceStamped,
}
"""A pose source's ROS type -> its DDS type (:mod:`bridge.pose`)."""


CMD_VEL_TYPES: dict[str, type[Twist] | type[TwistStamped]] = {"Twist": Twist, "TwistStamped": TwistStamped}
"""``LinkSettings.cmd_vel_type`` -> the DDS type of ``cmd_vel`` (Twist on Humble, TwistStamped on Jazzy)."""


def twist_command(linear_x: float, angular_z: float) -> Twist:
    return Twist(linear=Vector3(x=float(linear_x)), angular=Vector3(z=float(angular_z)))
