"""Map-frame pose sources (nav2 AMCL's ``amcl_pose``, motion capture) as every robot link receives them.

What crosses the link is a :class:`PoseSample`: planar (x m, y m, yaw rad) in the source's frame, with its stamp
and its receipt on the monotonic clock. :func:`decode_pose` reads geometry_msgs/PoseWithCovarianceStamped (AMCL)
or geometry_msgs/PoseStamped (mocap); :func:`encode_pose` writes them (the simulated robots' map pose).
:func:`pose_source` turns a robot's fleet-file ``pose`` into what its link subscribes (:class:`PoseSource`).
Which frame ids a link accepts: :func:`odometry_frames` for odometry, the source's frame for a pose; anything else
is counted and dropped (:class:`bridge.link.LinkStats`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent import codec
from agent.errors import CodecError
from agent.sources import PoseSpec

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"


@dataclass(frozen=True)
class PoseSource:
    """What a link subscribes for a map-frame pose: ``topic`` (fully qualified), its ROS type, the frame required."""

    kind: str
    topic: str
    ros_type: str
    frame: str
    timeout_s: float = 1.0


def pose_source(spec: PoseSpec, namespace: str) -> PoseSource | None:
    """The :class:`PoseSource` of a robot in ROS namespace ``namespace``; ``None`` for ``pose: odometry``."""
    topic, ros_type = spec.resolved_topic(namespace), spec.ros_type
    if topic is None or ros_type is None or spec.frame is None:
        return None
    return PoseSource(spec.source, topic, ros_type, spec.frame, spec.timeout_s)


@dataclass(frozen=True)
class PoseSample:
    """A planar pose in ``frame_id``: ``x``, ``y`` (m), ``yaw`` (rad); ``stamp_ns`` the header's, ``received_ns``
    ``time.monotonic_ns()`` at receipt."""

    x: float
    y: float
    yaw: float
    stamp_ns: int
    received_ns: int
    frame_id: str


PoseHandler = Callable[[PoseSample], None]


def odometry_frames(namespace: str) -> tuple[set[str], set[str]]:
    """The frame ids (header, child) a robot's odometry may carry: ``odom``/``base_footprint``, or with the
    namespace prefix (``tb3_0/odom``) as turtlebot3_node writes them in a namespace."""
    ns = namespace.strip("/")
    frames, children = {"odom"}, {"base_footprint"}
    if ns:
        frames.add(f"{ns}/odom")
        children.add(f"{ns}/base_footprint")
    return frames, children


def decode_pose(raw: bytes | memoryview, ros_type: str, received_ns: int) -> PoseSample:
    """A :class:`PoseSample` of a PoseStamped or PoseWithCovarianceStamped; :class:`CodecError` if it does not
    decode, holds a non-finite number or a quaternion that is no rotation."""
    if ros_type not in (POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED):
        raise CodecError(f"{ros_type} is not a pose type")
    msg = codec.deserialize(raw, ros_type)
    pose = msg.pose.pose if ros_type == POSE_WITH_COVARIANCE_STAMPED else msg.pose
    p, q = pose.position, pose.orientation
    values = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in values):
        raise CodecError(f"{ros_type}: a non-finite number")
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not 0.5 < norm < 2.0:
        raise CodecError(f"{ros_type}: orientation quaternion has norm {norm:.3g}, not a rotation")
    yaw = codec.yaw_from_quaternion(q.x / norm, q.y / norm, q.z / norm, q.w / norm)
    stamp = msg.header.stamp
    return PoseSample(float(p.x), float(p.y), yaw, int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), received_ns,
                      str(msg.header.frame_id))  # fmt: skip


def encode_pose(ros_type: str, x: float, y: float, yaw: float, stamp_ns: int, frame_id: str) -> bytes:
    """CDR of a planar PoseStamped or PoseWithCovarianceStamped (covariance zero)."""
    t = codec.typestore().types
    half = 0.5 * yaw
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id)
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
    )
    if ros_type == POSE_STAMPED:
        msg = t[POSE_STAMPED](header=header, pose=pose)
    else:
        cov = t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36, dtype=np.float64))
        msg = t[POSE_WITH_COVARIANCE_STAMPED](header=header, pose=cov)
    return bytes(codec.typestore().serialize_cdr(msg, ros_type))
