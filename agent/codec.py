"""Every message on the wire, fleet and ROS, is encoded and decoded here, as CDR through one rosbags typestore.

The typestore is ROS 2 Jazzy's with the fleet's own types (``agent/msg/*.msg``, package ``triform_msgs``)
registered, so fleet messages are recorded in rosbag2 and viewed in Foxglove like any ROS 2 message.

Decoding validates as well as parses: a payload that is not CDR of the expected type, holds a non-finite
number, a name that is not a robot name, or an out-of-range state raises :class:`agent.errors.CodecError`
(the caller counts and drops it). Values handed out are plain frozen dataclasses in SI units: m, rad,
m/s, rad/s, ns since the Unix epoch.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields
from functools import cache
from importlib import resources
from typing import Any, Literal, TypeVar

import numpy as np

from agent.errors import CodecError

FLEET_PACKAGE = "triform_msgs"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"

CmdVelType = Literal["Twist", "TwistStamped"]
CMD_VEL_TYPENAMES: dict[str, str] = {"Twist": TWIST, "TwistStamped": TWIST_STAMPED}

NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")
"""A robot or frame name: a ROS 2 namespace segment, also safe as one Zenoh key chunk."""

FRAME_RE = re.compile(r"^[A-Za-z0-9_/.\-]{0,128}$")


LEGACY_PACKAGE = "triform_msgs_v0"
LEGACY_RELATIVE_POSITION = f"{LEGACY_PACKAGE}/msg/RelativePosition"
"""The earliest RelativePosition (no velocity), kept apart from the fleet's types so that it is decoded only."""
_LEGACY_RELATIVE_POSITION_MSG = """std_msgs/Header header
string sender
uint32 seq
float64 x
float64 y
"""
LEGACY_RELATIVE_POSITION_V1 = "triform_msgs_v1/msg/RelativePosition"
"""The RelativePosition with velocity but no formation version (decoded as version 0), decoded only."""
_LEGACY_RELATIVE_POSITION_V1_MSG = _LEGACY_RELATIVE_POSITION_MSG + "float64 vx\nfloat64 vy\n"
MAX_FORMATION_CHARS = 200_000
"""Longest formation (characters of JSON) a :class:`FormationShape` may carry: a formation of the most agents."""


@cache
def typestore() -> Any:
    """The one typestore: ROS 2 Jazzy plus every ``agent/msg/*.msg`` as ``triform_msgs/msg/<Name>``."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for entry in sorted(resources.files("agent").joinpath("msg").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".msg"):
            types.update(get_types_from_msg(entry.read_text(), f"{FLEET_PACKAGE}/msg/{entry.name[:-4]}"))
    types.update(get_types_from_msg(_LEGACY_RELATIVE_POSITION_MSG, LEGACY_RELATIVE_POSITION))
    types.update(get_types_from_msg(_LEGACY_RELATIVE_POSITION_V1_MSG, LEGACY_RELATIVE_POSITION_V1))
    ts.register(types)
    return ts


def fleet_typenames() -> list[str]:
    """Type names of every fleet message, e.g. ``triform_msgs/msg/RelativePosition``."""
    return sorted(t for t in typestore().types if t.startswith(f"{FLEET_PACKAGE}/"))


def rihs01(typename: str) -> str:
    """The ROS 2 type hash (``RIHS01_...``) of ``typename``, as rmw_zenoh puts it in its keys."""
    return str(typestore().hash_rihs01(typename))


def _serialize(msg: Any, typename: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, typename))


def deserialize(raw: bytes | memoryview, typename: str) -> Any:
    """The rosbags message object of ``raw``; :class:`CodecError` if it is not CDR of ``typename``."""
    try:
        return typestore().deserialize_cdr(raw, typename)
    except Exception as exc:  # rosbags raises SerdeError, but a hostile payload may trip anything
        raise CodecError(f"{typename}: cannot decode {len(raw)} bytes ({exc})") from None


def _time(stamp_ns: int) -> Any:
    t = typestore().types["builtin_interfaces/msg/Time"]
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return t(sec=sec, nanosec=nsec)


def _header(stamp_ns: int, frame_id: str) -> Any:
    return typestore().types["std_msgs/msg/Header"](stamp=_time(stamp_ns), frame_id=frame_id)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _finite(typename: str, **values: float) -> None:
    for name, v in values.items():
        if not math.isfinite(v):
            raise CodecError(f"{typename}: {name} is not finite ({v})")


def _name(typename: str, field: str, value: str) -> None:
    if not NAME_RE.match(value):
        raise CodecError(f"{typename}: {field} {value[:40]!r} is not a robot name")


def _frame(typename: str, value: str) -> None:
    if not FRAME_RE.match(value):
        raise CodecError(f"{typename}: frame_id {value[:40]!r} is not a frame name")


# ---------------------------------------------------------------------------------------------------------
# ROS 2 messages of a TurtleBot3


@dataclass(frozen=True)
class CmdVel:
    """A decoded Twist or TwistStamped: ``linear_x`` (m/s), ``angular_z`` (rad/s); header stamp if stamped."""

    linear_x: float
    angular_z: float
    stamp_ns: int = 0
    frame_id: str = ""


def encode_cmd_vel(kind: CmdVelType, linear_x: float, angular_z: float, stamp_ns: int = 0, frame_id: str = "") -> bytes:
    """CDR of a ``geometry_msgs/msg/Twist`` (``kind="Twist"``) or ``TwistStamped`` moving at (v, w)."""
    ts = typestore()
    vec = ts.types["geometry_msgs/msg/Vector3"]
    twist = ts.types[TWIST](linear=vec(x=float(linear_x), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(angular_z)))
    if kind == "Twist":
        return _serialize(twist, TWIST)
    if kind == "TwistStamped":
        return _serialize(ts.types[TWIST_STAMPED](header=_header(stamp_ns, frame_id), twist=twist), TWIST_STAMPED)
    raise ValueError(f"cmd_vel type must be Twist or TwistStamped, got {kind!r}")


def decode_cmd_vel(raw: bytes | memoryview, kind: CmdVelType) -> CmdVel:
    """Decode a cmd_vel of ``kind``; every one of the six components must be finite."""
    typename = CMD_VEL_TYPENAMES[kind]
    msg = deserialize(raw, typename)
    twist = msg if kind == "Twist" else msg.twist
    lin, ang = twist.linear, twist.angular
    _finite(typename, linear_x=lin.x, linear_y=lin.y, linear_z=lin.z, angular_x=ang.x, angular_y=ang.y, angular_z=ang.z)
    if kind == "Twist":
        return CmdVel(float(lin.x), float(ang.z))
    return CmdVel(float(lin.x), float(ang.z), _stamp_ns(msg.header), str(msg.header.frame_id))


@dataclass(frozen=True)
class Odometry2D:
    """The planar part of a nav_msgs/Odometry: pose ``x``, ``y`` (m), ``yaw`` (rad); twist (m/s, rad/s)."""

    x: float
    y: float
    yaw: float
    linear_x: float
    angular_z: float
    stamp_ns: int
    frame_id: str = "odom"
    child_frame_id: str = "base_footprint"


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Rotation about z (rad, in (-pi, pi]) of a unit quaternion (the other two angles are ignored: a TurtleBot3
    stays flat)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation by ``yaw`` (rad) about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def encode_odometry(o: Odometry2D) -> bytes:
    """CDR of a nav_msgs/Odometry as turtlebot3_node publishes it (planar; covariances zero)."""
    ts = typestore()
    t = ts.types
    qx, qy, qz, qw = quaternion_from_yaw(o.yaw)
    pose = t["geometry_msgs/msg/PoseWithCovariance"](
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(o.x), y=float(o.y), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
        covariance=np.zeros(36, dtype=np.float64),
    )
    vec = t["geometry_msgs/msg/Vector3"]
    twist = t["geometry_msgs/msg/TwistWithCovariance"](
        twist=t[TWIST](linear=vec(x=float(o.linear_x), y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=float(o.angular_z))),
        covariance=np.zeros(36, dtype=np.float64),
    )
    msg = t[ODOMETRY](header=_header(o.stamp_ns, o.frame_id), child_frame_id=o.child_frame_id, pose=pose, twist=twist)
    return _serialize(msg, ODOMETRY)


def decode_odometry(raw: bytes | memoryview) -> Odometry2D:
    """Decode a nav_msgs/Odometry; position, orientation and twist must be finite, the quaternion non-zero."""
    msg = deserialize(raw, ODOMETRY)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    _finite(ODOMETRY, x=p.x, y=p.y, z=p.z, qx=q.x, qy=q.y, qz=q.z, qw=q.w, linear_x=lin.x, angular_z=ang.z)
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not 0.5 < norm < 2.0:
        raise CodecError(f"{ODOMETRY}: orientation quaternion has norm {norm:.3g}, not a rotation")
    return Odometry2D(
        x=float(p.x),
        y=float(p.y),
        yaw=yaw_from_quaternion(q.x / norm, q.y / norm, q.z / norm, q.w / norm),
        linear_x=float(lin.x),
        angular_z=float(ang.z),
        stamp_ns=_stamp_ns(msg.header),
        frame_id=str(msg.header.frame_id),
        child_frame_id=str(msg.child_frame_id),
    )


# ---------------------------------------------------------------------------------------------------------
# Fleet messages (agent/msg/*.msg)

(
    STATE_STARTING,
    STATE_RUNNING,
    STATE_STALE,
    STATE_NO_POSE,
    STATE_INVALID,
    STATE_STOPPED,
    STATE_NEAR_STALE,
    STATE_INFEASIBLE,
) = range(8)
AGENT_STATES = ("starting", "running", "stale", "no_pose", "invalid", "stopped", "near_stale", "infeasible")
(
    BRIDGE_STARTING,
    BRIDGE_DRIVING,
    BRIDGE_AGENT_STALE,
    BRIDGE_ODOM_STALE,
    BRIDGE_STOPPED,
    BRIDGE_NO_STOP_CHANNEL,
    BRIDGE_CMD_VEL_REFUSED,
) = range(7)
BRIDGE_STATES = ("starting", "driving", "agent_stale", "odom_stale", "stopped", "no_stop_channel", "cmd_vel_refused")
OPS_STOP, OPS_RESUME = range(2)
OPS_ACTIONS = ("stop", "resume")


@dataclass(frozen=True)
class RelativePosition:
    """``triform_msgs/msg/RelativePosition``: ``sender``'s control point (x, y) m relative to ``reference``'s origin,
    the velocity (vx, vy) m/s it applies from then on (zero in a message of the earliest format), and the formation
    ``version`` the sender computes in (0 in a message of an earlier format)."""

    sender: str
    reference: str
    stamp_ns: int
    seq: int
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    version: int = 0

    TYPENAME = f"{FLEET_PACKAGE}/msg/RelativePosition"


@dataclass(frozen=True)
class LeaderVelocity:
    """``triform_msgs/msg/LeaderVelocity``: the virtual leader's velocity (vx, vy) m/s in ``frame``, which every
    agent adds to its command while it is fresh (``triform fleet move``)."""

    frame: str
    stamp_ns: int
    seq: int
    vx: float
    vy: float

    TYPENAME = f"{FLEET_PACKAGE}/msg/LeaderVelocity"


@dataclass(frozen=True)
class ControlPoint:
    """``triform_msgs/msg/ControlPoint``: a robot's own control point (m) and heading (rad) in ``frame``."""

    robot: str
    frame: str
    stamp_ns: int
    seq: int
    x: float
    y: float
    heading: float

    TYPENAME = f"{FLEET_PACKAGE}/msg/ControlPoint"


@dataclass(frozen=True)
class ControlVelocity:
    """``triform_msgs/msg/ControlVelocity``: the desired control-point velocity (ux, uy) m/s in ``frame``."""

    robot: str
    frame: str
    stamp_ns: int
    seq: int
    pose_seq: int
    state: int
    ux: float
    uy: float

    TYPENAME = f"{FLEET_PACKAGE}/msg/ControlVelocity"


@dataclass(frozen=True)
class AgentStatus:
    """``triform_msgs/msg/AgentStatus``: an agent's state (``STATE_*``), stale neighbours and counters."""

    robot: str
    stamp_ns: int
    state: int
    stale_neighbours: tuple[str, ...]
    cycles: int
    zero_cycles: int
    received: int
    malformed: int
    out_of_order: int
    published: int
    stamp_refused: int = 0
    late: int = 0
    out_of_bounds: int = 0
    implausible_motion: int = 0
    rate_limited: int = 0
    restarts: int = 0
    clock_jumps: int = 0
    offset_peers: tuple[str, ...] = ()
    offset_s: tuple[float, ...] = ()
    """Measured clock offset (s) of each of ``offset_peers``: this agent's clock minus the peer's stamps."""
    filter_active: int = 0
    filter_infeasible: int = 0
    escapes: int = 0
    unknown_senders: int = 0
    near: tuple[str, ...] = ()
    """Robots within sensing range at the last cycle (neighbours included)."""
    version: int = 0
    """The formation version the agent computes in (0: the fleet file's)."""
    version_mismatch: int = 0
    shape_refused: int = 0

    TYPENAME = f"{FLEET_PACKAGE}/msg/AgentStatus"


@dataclass(frozen=True)
class BridgeStatus:
    """``triform_msgs/msg/BridgeStatus``: a bridge's state (``BRIDGE_*``), counters and latency (s)."""

    robot: str
    stamp_ns: int
    state: int
    odom_received: int
    odom_malformed: int
    commands_received: int
    commands_malformed: int
    cmd_sent: int
    zero_sent: int
    published: int
    latency_p50: float
    latency_p99: float
    commands_out_of_order: int = 0
    commands_stamp_refused: int = 0
    commands_implausible: int = 0
    odom_stamp_refused: int = 0
    late: int = 0
    odom_implausible: int = 0
    agent_offset_s: float = 0.0
    robot_offset_s: float = 0.0
    latched: bool = False
    """The operator's stop holds."""
    operator_seq: int = 0
    """The last operator command the bridge took (:class:`OperatorCommand` ``seq``; 0: none)."""
    pose_received: int = 0
    """Map-frame poses of the robot's pose source taken (0 where odometry is the source)."""
    frames_refused: int = 0
    """Odometry and poses dropped for a frame id other than the robot's (``odom``, ``map``, the mocap frame)."""

    TYPENAME = f"{FLEET_PACKAGE}/msg/BridgeStatus"


@dataclass(frozen=True)
class OperatorCommand:
    """``triform_msgs/msg/OperatorCommand``: stop (latched) or resume every bridge (``OPS_*``), ``seq`` echoed."""

    stamp_ns: int
    action: int
    seq: int

    TYPENAME = f"{FLEET_PACKAGE}/msg/OperatorCommand"


@dataclass(frozen=True)
class FormationShape:
    """``triform_msgs/msg/FormationShape``: the operator's formation ``version`` for the fleet, the formation as JSON
    of its resolved spec (``triform fleet shape``)."""

    stamp_ns: int
    version: int
    formation: str

    TYPENAME = f"{FLEET_PACKAGE}/msg/FormationShape"


@dataclass(frozen=True)
class NetworkStatus:
    """``triform_msgs/msg/NetworkStatus``: the network emulator's counters over every link."""

    stamp_ns: int
    offered: int
    passed: int
    dropped: int
    delayed: int
    duplicated: int
    reordered: int

    TYPENAME = f"{FLEET_PACKAGE}/msg/NetworkStatus"


FleetMessage = (
    RelativePosition
    | ControlPoint
    | ControlVelocity
    | AgentStatus
    | BridgeStatus
    | NetworkStatus
    | LeaderVelocity
    | OperatorCommand
    | FormationShape
)
M = TypeVar(
    "M",
    RelativePosition,
    ControlPoint,
    ControlVelocity,
    AgentStatus,
    BridgeStatus,
    NetworkStatus,
    LeaderVelocity,
    OperatorCommand,
    FormationShape,
)

_FRAME_FIELD = {RelativePosition: "reference", ControlPoint: "frame", ControlVelocity: "frame", LeaderVelocity: "frame"}
_NAME_FIELDS = {"sender", "robot"}
_FLOAT_ARRAYS = {"offset_s"}
UINT32_MAX = 2**32 - 1
_UINT32_MAX = UINT32_MAX


def encode(msg: FleetMessage) -> bytes:
    """CDR of a fleet message (its ``TYPENAME``); the header carries ``stamp_ns`` and the frame, if any."""
    cls = type(msg)
    typename = cls.TYPENAME
    frame_field = _FRAME_FIELD.get(cls)
    frame = str(getattr(msg, frame_field)) if frame_field else ""
    values: dict[str, Any] = {"header": _header(msg.stamp_ns, frame)}
    for f in fields(msg):
        if f.name in ("stamp_ns", frame_field):
            continue
        v = getattr(msg, f.name)
        if f.name in _FLOAT_ARRAYS:
            v = np.array(v, dtype=np.float64)
        values[f.name] = list(v) if isinstance(v, tuple) else v
    return _serialize(typestore().types[typename](**values), typename)


def _legacy_relative_position(raw: bytes | memoryview) -> Any:
    """A RelativePosition of an earlier format (no version; the earliest has no velocity either) as the current
    type's fields; only a payload that is exactly one such message (not a current one cut short)."""
    for typename in (LEGACY_RELATIVE_POSITION_V1, LEGACY_RELATIVE_POSITION):
        try:
            msg = deserialize(raw, typename)
        except CodecError:
            continue
        if len(_serialize(msg, typename)) != len(raw):
            continue
        if typename == LEGACY_RELATIVE_POSITION:
            msg.vx = msg.vy = 0.0
        msg.version = 0
        return msg
    raise CodecError(f"{RelativePosition.TYPENAME}: cannot decode {len(raw)} bytes (nor as an earlier format)")


def decode(raw: bytes | memoryview, cls: type[M]) -> M:
    """Decode and validate a fleet message of class ``cls``; :class:`CodecError` when it is not one."""
    typename = cls.TYPENAME
    try:
        msg = deserialize(raw, typename)
    except CodecError:
        if cls is not RelativePosition:
            raise
        msg = _legacy_relative_position(raw)
    frame_field = _FRAME_FIELD.get(cls)
    values: dict[str, Any] = {"stamp_ns": _stamp_ns(msg.header)}
    if frame_field:
        frame = str(msg.header.frame_id)
        _frame(typename, frame)
        values[frame_field] = frame
    for f in fields(cls):
        if f.name in values:
            continue
        v = getattr(msg, f.name)
        if isinstance(v, float):
            _finite(typename, **{f.name: v})
        elif f.name in _FLOAT_ARRAYS:
            v = tuple(float(x) for x in v)
            _finite(typename, **{f"{f.name}[{j}]": x for j, x in enumerate(v)})
        elif f.name in _NAME_FIELDS:
            _name(typename, f.name, v)
        elif isinstance(v, list):
            for s in v:
                _name(typename, f.name, s)
            v = tuple(v)
        values[f.name] = v
    if cls is ControlVelocity and not 0 <= values["state"] < len(AGENT_STATES):
        raise CodecError(f"{typename}: state {values['state']} is not one of 0..{len(AGENT_STATES) - 1}")
    if cls is AgentStatus and not 0 <= values["state"] < len(AGENT_STATES):
        raise CodecError(f"{typename}: state {values['state']} is not one of 0..{len(AGENT_STATES) - 1}")
    if cls is AgentStatus and len(values["offset_peers"]) != len(values["offset_s"]):
        n, m = len(values["offset_peers"]), len(values["offset_s"])
        raise CodecError(f"{typename}: {n} offset_peers for {m} offsets")
    if cls is BridgeStatus and not 0 <= values["state"] < len(BRIDGE_STATES):
        raise CodecError(f"{typename}: state {values['state']} is not one of 0..{len(BRIDGE_STATES) - 1}")
    if cls is FormationShape and len(values["formation"]) > MAX_FORMATION_CHARS:
        n = len(values["formation"])
        raise CodecError(f"{typename}: a formation of {n} characters (at most {MAX_FORMATION_CHARS})")
    if cls is OperatorCommand and not 0 <= values["action"] < len(OPS_ACTIONS):
        raise CodecError(f"{typename}: action {values['action']} is not one of 0..{len(OPS_ACTIONS) - 1}")
    return cls(**values)


def wrap_seq(seq: int) -> int:
    """A sequence number in uint32 range (the counter wraps after 2^32 - 1 messages)."""
    return seq & _UINT32_MAX
