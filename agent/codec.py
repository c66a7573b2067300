"""Every message on the wire, fleet and ROS, is encoded and decoded here, as CDR through one rosbags typestore.

The typestore is ROS 2 Jazzy's with the fleet's own types (``agent/msg/*.msg``, package ``triform_msgs``)
registered, so fleet messages are recorded in rosbag2 and viewed in Foxglove like any ROS 2 message. Flat
messages (every one a control loop carries) go through their one-struct layouts (:mod:`agent.cdr`, read from
that typestore), and through rosbags whenever a payload is not in their canonical form.

Decoding validates as well as parses: a payload that is not CDR of the expected type, holds a non-finite
number, a name that is not a robot name, or an out-of-range state raises :class:`agent.errors.CodecError`
(the caller counts and drops it). Values handed out are plain frozen dataclasses in SI units: m, rad,
m/s, rad/s, ns since the Unix epoch.
"""

from __future__ import annotations

import math
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import cache, reduce
from importlib import resources
from operator import attrgetter, itemgetter
from typing import Any, Literal, TypeVar, get_args

import numpy as np

from agent.cdr import Layout, leaves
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
NS = 1_000_000_000
_ZERO_COVARIANCE = (0.0,) * 36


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


_TYPESTORE: list[Any] = []
_TYPESTORE_LOCK = threading.RLock()
_LAYOUTS: dict[str, Layout | None] = {}


def typestore() -> Any:
    """The one typestore: ROS 2 Jazzy plus every ``agent/msg/*.msg`` as ``triform_msgs/msg/<Name>``.

    Built once, under a lock: a process whose first samples arrive on many subscriptions' threads at once (a fleet
    monitor, a packed process) would otherwise build it on each of them (``functools.cache`` does not wait for a
    call under way), about 0.2 s of CPU each at start-up."""
    if not _TYPESTORE:
        with _TYPESTORE_LOCK:
            if not _TYPESTORE:
                _TYPESTORE.append(_build_typestore())
    return _TYPESTORE[0]


def _build_typestore() -> Any:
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


def layout(typename: str) -> Layout | None:
    """The one-struct CDR layout of ``typename`` (:mod:`agent.cdr`), ``None`` if it holds sequences; made once,
    under the typestore's lock (as :func:`typestore`)."""
    try:
        return _LAYOUTS[typename]
    except KeyError:
        pass
    with _TYPESTORE_LOCK:
        if typename not in _LAYOUTS:
            found = leaves(typestore(), typename)
            _LAYOUTS[typename] = None if found is None else Layout(typename, found)
    return _LAYOUTS[typename]


@cache
def _picker(typename: str, paths: tuple[str, ...]) -> Callable[[list[Any]], tuple[Any, ...]]:
    lay = layout(typename)
    assert lay is not None and len(paths) > 1
    return itemgetter(*(lay.index(p) for p in paths))


def _pick(raw: bytes | memoryview, typename: str, paths: tuple[str, ...]) -> tuple[Any, ...]:
    """The values of ``raw``'s leaves at the dotted ``paths`` (``header.stamp.sec``): from its layout when ``raw`` is
    canonical, else from rosbags' decoding, which raises :class:`CodecError` for what is not a ``typename``."""
    lay = layout(typename)
    got = None if lay is None else lay.decode(raw)
    if got is not None:
        return _picker(typename, paths)(got)
    msg = deserialize(raw, typename)
    return tuple(reduce(getattr, p.split("."), msg) for p in paths)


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
    twist = (float(linear_x), 0.0, 0.0, 0.0, 0.0, float(angular_z))
    if kind == "Twist":
        return _layout(TWIST).encode(twist)
    if kind == "TwistStamped":
        sec, nsec = divmod(int(stamp_ns), NS)
        return _layout(TWIST_STAMPED).encode((sec, nsec, frame_id, *twist))
    raise ValueError(f"cmd_vel type must be Twist or TwistStamped, got {kind!r}")


def _layout(typename: str) -> Layout:
    lay = layout(typename)
    assert lay is not None, f"{typename} is flat"
    return lay


def decode_cmd_vel(raw: bytes | memoryview, kind: CmdVelType) -> CmdVel:
    """Decode a cmd_vel of ``kind``; every one of the six components must be finite."""
    typename = CMD_VEL_TYPENAMES[kind]
    stamped = kind == "TwistStamped"
    got = _pick(raw, typename, _TWIST_STAMPED_LEAVES if stamped else _TWIST_LEAVES)
    comp = dict(zip(_TWIST_COMPONENTS, got[-6:], strict=True))
    _finite(typename, **comp)
    if not stamped:
        return CmdVel(float(comp["linear_x"]), float(comp["angular_z"]))
    return CmdVel(float(comp["linear_x"]), float(comp["angular_z"]), int(got[0]) * NS + int(got[1]), str(got[2]))


_TWIST_COMPONENTS = tuple(f"{a}_{c}" for a in ("linear", "angular") for c in "xyz")
_TWIST_LEAVES = tuple(f"{a}.{c}" for a in ("linear", "angular") for c in "xyz")
_HEADER_LEAVES = ("header.stamp.sec", "header.stamp.nanosec", "header.frame_id")
_TWIST_STAMPED_LEAVES = (*_HEADER_LEAVES, *(f"twist.{p}" for p in _TWIST_LEAVES))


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
    sec, nsec = divmod(int(o.stamp_ns), NS)
    return _layout(ODOMETRY).encode(
        (
            sec,
            nsec,
            o.frame_id,
            o.child_frame_id,
            float(o.x),
            float(o.y),
            0.0,
            *quaternion_from_yaw(o.yaw),
            _ZERO_COVARIANCE,
            float(o.linear_x),
            0.0,
            0.0,
            0.0,
            0.0,
            float(o.angular_z),
            _ZERO_COVARIANCE,
        )
    )


def decode_odometry(raw: bytes | memoryview) -> Odometry2D:
    """Decode a nav_msgs/Odometry; position, orientation and twist must be finite, the quaternion non-zero."""
    sec, nsec, frame, child, x, y, z, qx, qy, qz, qw, lin, ang = _pick(raw, ODOMETRY, _ODOMETRY_LEAVES)
    _finite(ODOMETRY, x=x, y=y, z=z, qx=qx, qy=qy, qz=qz, qw=qw, linear_x=lin, angular_z=ang)
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not 0.5 < norm < 2.0:
        raise CodecError(f"{ODOMETRY}: orientation quaternion has norm {norm:.3g}, not a rotation")
    return Odometry2D(
        x=float(x),
        y=float(y),
        yaw=yaw_from_quaternion(qx / norm, qy / norm, qz / norm, qw / norm),
        linear_x=float(lin),
        angular_z=float(ang),
        stamp_ns=int(sec) * NS + int(nsec),
        frame_id=str(frame),
        child_frame_id=str(child),
    )


_ODOMETRY_LEAVES = (
    *_HEADER_LEAVES,
    "child_frame_id",
    *(f"pose.pose.position.{c}" for c in "xyz"),
    *(f"pose.pose.orientation.{c}" for c in "xyzw"),
    "twist.twist.linear.x",
    "twist.twist.angular.z",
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


@dataclass(frozen=True)
class _FleetPlan:
    """A flat fleet type's layout, the getter of its fields after the header (in wire order), and what decoding
    checks of them: finite floats, robot names."""

    layout: Layout
    get: Callable[[Any], tuple[Any, ...]]
    names: tuple[str, ...]
    checks: tuple[tuple[str, bool], ...]
    """The fields decoding checks, as ``(name, is a robot name)`` (else a float that must be finite), in the order
    of the message's fields, as :func:`_decode_slow` checks them (the first problem is the one reported)."""


def _one(get: Callable[[Any], Any]) -> Callable[[Any], tuple[Any, ...]]:
    def one(m: Any) -> tuple[Any, ...]:
        return (get(m),)

    return one


def _fleet_plan(cls: type[Any]) -> _FleetPlan | None:
    return _fleet_plans()[cls]


@cache
def _fleet_plans() -> dict[type[Any], _FleetPlan | None]:
    """Per fleet type, its plan; ``None`` for a type with sequences."""
    plans: dict[type[Any], _FleetPlan | None] = {}
    for cls in get_args(FleetMessage):
        lay = layout(cls.TYPENAME)
        if lay is None:
            plans[cls] = None
            continue
        assert lay.paths[:3] == ("header.stamp.sec", "header.stamp.nanosec", "header.frame_id")
        names = lay.paths[3:]
        assert all("." not in p for p in names), f"{cls.TYPENAME} nests a message beyond its header"
        get = attrgetter(*names)
        codes = dict(zip(lay.paths, (code for _, code, _ in lay.leaves), strict=True))
        plans[cls] = _FleetPlan(
            lay,
            get if len(names) > 1 else _one(get),
            names,
            tuple(
                (n, n in _NAME_FIELDS)
                for n in _field_names(cls)
                if n in _NAME_FIELDS or (n in codes and codes[n] in ("f", "d"))
            ),
        )
    return plans


def encode(msg: FleetMessage) -> bytes:
    """CDR of a fleet message (its ``TYPENAME``); the header carries ``stamp_ns`` and the frame, if any."""
    cls = type(msg)
    plan = _fleet_plan(cls)
    if plan is None:
        return _encode_slow(msg)
    frame_field = _FRAME_FIELD.get(cls)
    frame = str(getattr(msg, frame_field)) if frame_field else ""
    sec, nsec = divmod(int(msg.stamp_ns), NS)
    return plan.layout.encode((sec, nsec, frame, *plan.get(msg)))


def _encode_slow(msg: FleetMessage) -> bytes:
    """:func:`encode` through rosbags: a type with sequences (and the reference the layouts are tested against)."""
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


def _field_names(cls: type[Any]) -> tuple[str, ...]:
    return _all_field_names()[cls]


@cache
def _all_field_names() -> dict[type[Any], tuple[str, ...]]:
    return {cls: tuple(f.name for f in fields(cls)) for cls in get_args(FleetMessage)}


def _fleet_msg(raw: bytes | memoryview, typename: str) -> Any:
    """rosbags' decoding of a fleet message; a RelativePosition may also be of an earlier format."""
    try:
        return deserialize(raw, typename)
    except CodecError:
        if typename != RelativePosition.TYPENAME:
            raise
        return _legacy_relative_position(raw)


def decode(raw: bytes | memoryview, cls: type[M]) -> M:
    """Decode and validate a fleet message of class ``cls``; :class:`CodecError` when it is not one."""
    plan = _fleet_plan(cls)
    got = None if plan is None else plan.layout.decode(raw)
    if plan is None or got is None:
        return _decode_slow(raw, cls)
    typename = cls.TYPENAME
    values: dict[str, Any] = dict(zip(plan.names, got[3:], strict=True))
    values["stamp_ns"] = got[0] * NS + got[1]
    if frame_field := _FRAME_FIELD.get(cls):
        _frame(typename, got[2])
        values[frame_field] = got[2]
    for name, is_name in plan.checks:
        if is_name:
            _name(typename, name, values[name])
        elif not math.isfinite(values[name]):
            _finite(typename, **{name: values[name]})
    return _checked(cls, values)


def _decode_slow(raw: bytes | memoryview, cls: type[M]) -> M:
    """:func:`decode` through rosbags: a type with sequences, or a payload that is not canonical CDR."""
    typename = cls.TYPENAME
    msg = _fleet_msg(raw, typename)
    frame_field = _FRAME_FIELD.get(cls)
    values: dict[str, Any] = {"stamp_ns": _stamp_ns(msg.header)}
    if frame_field:
        frame = str(msg.header.frame_id)
        _frame(typename, frame)
        values[frame_field] = frame
    for name in _field_names(cls):
        if name in values:
            continue
        v = getattr(msg, name)
        if isinstance(v, float):
            _finite(typename, **{name: v})
        elif name in _FLOAT_ARRAYS:
            v = tuple(float(x) for x in v)
            _finite(typename, **{f"{name}[{j}]": x for j, x in enumerate(v)})
        elif name in _NAME_FIELDS:
            _name(typename, name, v)
        elif isinstance(v, list):
            for s in v:
                _name(typename, name, s)
            v = tuple(v)
        values[name] = v
    return _checked(cls, values)


def _checked(cls: type[M], values: dict[str, Any]) -> M:
    """The message of ``values`` once the checks beyond single fields pass (states and actions in range, sizes)."""
    typename = cls.TYPENAME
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
