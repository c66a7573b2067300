"""The ``rmw_zenoh`` backend: a ROS 2 (Jazzy+) robot running ``RMW_IMPLEMENTATION=rmw_zenoh_cpp``.

Everything here follows ros2/rmw_zenoh's ``docs/design.md``, so the robot's ROS graph sees this link as an
ordinary node ``/<robot>/triform_bridge`` with a publisher on ``cmd_vel`` and a subscription on ``odom``
(``ros2 topic info /tb3_0/cmd_vel`` lists it):

- data keys ``<domain_id>/<fully qualified name without its leading />/<DDS type name>/<RIHS01 type hash>``,
  e.g. ``0/tb3_0/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0f...``; the hash comes from the
  rosbags typestore (:func:`agent.codec.rihs01`);
- payloads are the CDR of the message with its 4-byte encapsulation header (:mod:`agent.codec`);
- every sample carries an attachment: sequence number (from 1), source timestamp (ns since the Unix epoch) and the
  publisher's 16-byte GID, in one of two layouts (:data:`AttachmentFormat`; both zenoh-ext serializations, integers
  little-endian, lengths LEB128): ``positional``, 33 bytes, int64, int64, the byte 16 and the GID (Jazzy >= 0.2.4,
  Kilted, Rolling; ``attachment_helpers.cpp`` at ros2/rmw_zenoh 534747d), or ``labelled``, 77 bytes, each value
  after its name as a string (``0f "sequence_number"`` int64, ``10 "source_timestamp"`` int64, ``0a "source_gid"``
  ``10`` GID: Jazzy 0.2.0-0.2.3; ros2/rmw_zenoh 5ae0e3a). Odometry is read in either; commands are written in the
  robot's (``options.attachment``: ``positional``, ``labelled``, or ``auto``, the default: the layout of the
  robot's last odometry sample, positional before the first);
- Humble's rmw_zenoh (0.1.x) has no type hashes: its keys and tokens carry :data:`NO_TYPE_HASH` in their place
  (``options.type_hash: none`` makes the link use it too);
- liveliness tokens, one for the node and one per publisher and subscription::

    @ros2_lv/<domain>/<session id>/<node id>/<node id>/NN/<enclave>/<namespace>/<node name>
    @ros2_lv/<domain>/<session id>/<node id>/<entity id>/MP|MS/<enclave>/<namespace>/<node name>/
        <topic>/<DDS type name>/<RIHS01 hash>/<qos>

  where names are mangled (``/`` -> ``%``; an empty enclave or namespace is ``%``) and ``<qos>`` is
  rmw_zenoh's compact form: fields equal to its defaults (reliable, volatile, keep last 42, infinite
  deadline, lifespan and lease, automatic liveliness) are left empty, so turtlebot3_node's keep-last-10
  reliable volatile profile is ``::,10:,:,:,,``.

rmw_zenoh_cpp derives an entity's GID from a hash (XXH3-128) of its token; here it is a BLAKE2b-128 of the
token: equally stable and unique, and no subscriber recomputes it. Incoming odometry must carry a well-formed
attachment, as rmw_zenoh's own publishers always send; a sample without one is counted malformed and dropped.
Gaps in a publisher's sequence numbers are counted as lost samples.

The robot's own cmd_vel type comes from the liveliness tokens of its subscriptions (``MS`` on ``cmd_vel``: the
token carries the DDS type name): while one of them has another type than the configured one, the link refuses to
drive (:class:`~bridge.linkbase.LinkBase`). ``cmd_vel: auto`` is not supported here yet.
"""

from __future__ import annotations

import contextlib
import hashlib
import struct
import time
from dataclasses import dataclass
from typing import Any, Literal, cast

from agent import codec
from agent.errors import CodecError
from bridge.errors import LinkError
from bridge.link import LinkSettings, RobotLink
from bridge.linkbase import OutgoingCommand, ZenohLink
from bridge.rosnames import dds_type_name, fully_qualified, mangle, ros_domain, ros_namespace

ADMIN_SPACE = "@ros2_lv"
GID_SIZE = 16
ATTACHMENT = struct.Struct("<qqB16s")
"""The positional layout: sequence number, source timestamp (ns), GID length (16), GID: 33 bytes."""
AttachmentFormat = Literal["positional", "labelled"]
ATTACHMENT_FORMATS: tuple[AttachmentFormat, ...] = ("positional", "labelled")
LABELS = ("sequence_number", "source_timestamp", "source_gid")
"""The names the labelled layout puts before each value, in order."""
NO_TYPE_HASH = "TypeHashNotSupported"
"""What Humble's rmw_zenoh writes where later releases write a RIHS01 type hash (Humble has no type hashes)."""
EntityKind = Literal["NN", "MP", "MS", "SS", "SC"]
DEFAULT_DEPTH = 42
"""rmw_zenoh's history depth when a profile asks for the system default; a depth equal to it is left out."""
NODE_NAME = "triform_bridge"
NODE_ID, PUBLISHER_ID, SUBSCRIPTION_ID = 0, 1, 2


@dataclass(frozen=True)
class QosProfile:
    """The QoS fields rmw_zenoh encodes in a token (ROS 2 enum values: reliable 1, best effort 2; etc.)."""

    reliable: bool = True
    transient_local: bool = False
    keep_all: bool = False
    depth: int = 10

    def token(self) -> str:
        """``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>``
        with every field at rmw_zenoh's default left empty."""
        reliability = "" if self.reliable else "2"
        durability = "1" if self.transient_local else ""
        history = "2" if self.keep_all else ""
        depth = "" if self.depth == DEFAULT_DEPTH else str(self.depth)
        return f"{reliability}:{durability}:{history},{depth}:,:,:,,"


TURTLEBOT3_QOS = QosProfile(reliable=True, depth=10)
"""What turtlebot3_node uses on cmd_vel and odom: ``rclcpp::QoS(rclcpp::KeepLast(10))``."""


def data_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    """``<domain>/<topic without leading or trailing />/<DDS type name>/<hash>`` (design.md's topic mapping)."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def node_token(
    domain_id: int, session_id: str, node_id: int, namespace: str, node_name: str, enclave: str = "/"
) -> str:
    """The liveliness token of a node (kind ``NN``); ``namespace`` like ``/tb3_0`` (``/`` for none)."""
    return "/".join(
        (ADMIN_SPACE, str(domain_id), session_id, str(node_id), str(node_id), "NN", _mangled(enclave),
         _mangled(namespace), node_name)
    )  # fmt: skip


def entity_token(
    domain_id: int,
    session_id: str,
    node_id: int,
    entity_id: int,
    kind: EntityKind,
    namespace: str,
    node_name: str,
    topic: str,
    ros_type: str,
    type_hash: str,
    qos: QosProfile,
    enclave: str = "/",
) -> str:
    """The liveliness token of a publisher (``MP``), subscription (``MS``) or service entity on ``topic``."""
    return "/".join(
        (ADMIN_SPACE, str(domain_id), session_id, str(node_id), str(entity_id), kind, _mangled(enclave),
         _mangled(namespace), node_name, mangle(topic), dds_type_name(ros_type), type_hash, qos.token())
    )  # fmt: skip


def _mangled(name: str) -> str:
    """A namespace or enclave as it appears in a token: mangled, and ``%`` when empty (``/``)."""
    return mangle(name) if name not in ("", "/") else "%"


def entity_gid(token: str) -> bytes:
    """A 16-byte GID for the entity of ``token`` (stable: the same token always gives the same GID)."""
    return hashlib.blake2b(token.encode(), digest_size=GID_SIZE).digest()


def _leb128(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


class _Reader:
    """zenoh-ext's deserializer for the parts attachments use: int64 LE, and LEB128-length-prefixed bytes."""

    def __init__(self, raw: bytes) -> None:
        self.raw, self.at = raw, 0

    def take(self, n: int) -> bytes:
        if self.at + n > len(self.raw):
            raise CodecError(f"rmw_zenoh attachment: {len(self.raw)} bytes end inside a field")
        out = self.raw[self.at : self.at + n]
        self.at += n
        return out

    def int64(self) -> int:
        return int(struct.unpack("<q", self.take(8))[0])

    def sized(self) -> bytes:
        n, shift = 0, 0
        while True:
            byte = self.take(1)[0]
            n |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                return self.take(n)
            if shift > 63:
                raise CodecError("rmw_zenoh attachment: a length longer than 64 bits")

    def label(self, name: str) -> None:
        found = self.sized()
        if found != name.encode():
            raise CodecError(f"rmw_zenoh attachment: expected the label {name!r}, found {found[:32]!r}")


@dataclass(frozen=True)
class Attachment:
    """rmw_zenoh's per-sample attachment: sequence number, source timestamp (ns since the epoch), publisher GID."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def pack(self, fmt: AttachmentFormat = "positional") -> bytes:
        """The attachment in ``fmt``'s layout (see the module docstring)."""
        if len(self.gid) != GID_SIZE:
            raise ValueError(f"a GID has {GID_SIZE} bytes, not {len(self.gid)}")
        if fmt == "positional":
            return ATTACHMENT.pack(self.sequence_number, self.source_timestamp_ns, GID_SIZE, self.gid)
        seq, stamp, gid = (_leb128(len(label)) + label.encode() for label in LABELS)
        return b"".join(
            (seq, struct.pack("<q", self.sequence_number), stamp, struct.pack("<q", self.source_timestamp_ns),
             gid, _leb128(GID_SIZE), self.gid)
        )  # fmt: skip

    @classmethod
    def unpack(cls, raw: bytes) -> Attachment:
        """Parse an attachment of either layout; :class:`CodecError` unless it is one, with a 16-byte GID."""
        return cls.unpack_format(raw)[0]

    @classmethod
    def unpack_format(cls, raw: bytes) -> tuple[Attachment, AttachmentFormat]:
        """The attachment and the layout it came in (the labelled one starts with its first label)."""
        label = _leb128(len(LABELS[0])) + LABELS[0].encode()
        if raw.startswith(label):
            r = _Reader(raw)
            r.label(LABELS[0])
            seq = r.int64()
            r.label(LABELS[1])
            stamp = r.int64()
            r.label(LABELS[2])
            gid = r.sized()
            if len(gid) != GID_SIZE:
                raise CodecError(f"rmw_zenoh attachment: a GID of {len(gid)} bytes, expected {GID_SIZE}")
            if r.at != len(raw):
                raise CodecError(f"rmw_zenoh attachment: {len(raw) - r.at} bytes after the GID")
            return cls(seq, stamp, gid), "labelled"
        if len(raw) != ATTACHMENT.size:
            raise CodecError(f"rmw_zenoh attachment: {len(raw)} bytes, expected {ATTACHMENT.size} (or labelled)")
        seq, stamp, n, gid = ATTACHMENT.unpack(raw)
        if n != GID_SIZE:
            raise CodecError(f"rmw_zenoh attachment: GID length byte is {n}, expected {GID_SIZE}")
        return cls(seq, stamp, gid), "positional"


def attachment_setting(options: dict[str, Any]) -> AttachmentFormat | None:
    """``options.attachment``: the layout to write, or ``None`` for ``auto`` (the robot's); :class:`ValueError`
    for anything else."""
    value = options.get("attachment", "auto")
    if value == "auto":
        return None
    if value not in ATTACHMENT_FORMATS:
        raise ValueError(f"attachment must be auto, positional or labelled, not {value!r}")
    return cast(AttachmentFormat, value)


def type_hash(ros_type: str, options: dict[str, Any]) -> str:
    """The type hash of ``ros_type`` in keys and tokens: RIHS01, or :data:`NO_TYPE_HASH` with
    ``options.type_hash: none`` (a Humble robot)."""
    value = options.get("type_hash", "rihs01")
    if value not in ("rihs01", "none"):
        raise ValueError(f"type_hash must be rihs01 or none, not {value!r}")
    return NO_TYPE_HASH if value == "none" else codec.rihs01(ros_type)


class RmwZenohLink(ZenohLink):
    """A :class:`~bridge.link.RobotLink` speaking rmw_zenoh on the bridge's Zenoh session (see the module docstring).

    ``settings.options`` may hold ``domain_id`` (overrides ``ros_domain_id``; see :func:`bridge.rosnames.ros_domain`),
    ``namespace`` (default: the robot's name) and ``node_name``. A command's attachment carries its stamp
    (:func:`bridge.linkbase.command_stamp`) as the source timestamp.
    """

    backend = "rmw_zenoh"
    drop_when_congested = True

    def __init__(self, settings: LinkSettings) -> None:
        self._seq = 1
        self._last_seq: dict[bytes, int] = {}
        self._write_format: AttachmentFormat | None = None
        self.robot_format: AttachmentFormat | None = None
        """The attachment layout of the robot's last odometry sample (``None`` before the first)."""
        self.lost = 0
        """Odometry samples missing from a publisher's sequence numbers."""
        super().__init__(settings)

    def _declare(self, session: Any) -> None:
        settings = self._settings
        try:
            domain = ros_domain(settings.ros_domain_id, settings.options)
            ns = ros_namespace(settings.robot, settings.options)
            self._write_format = attachment_setting(settings.options)
            cmd_hash = type_hash(codec.CMD_VEL_TYPENAMES[settings.cmd_vel_type], settings.options)
            odom_hash = type_hash(codec.ODOMETRY, settings.options)
        except ValueError as exc:
            raise LinkError(f"{settings.robot}: {exc}") from None
        node_name = str(settings.options.get("node_name", NODE_NAME))
        self.domain_id = domain
        self.namespace = "/" + ns
        self.cmd_vel_type = codec.CMD_VEL_TYPENAMES[settings.cmd_vel_type]
        self.cmd_topic = fully_qualified(ns, "cmd_vel")
        self.odom_topic = fully_qualified(ns, "odom")
        self.cmd_key = data_key(domain, self.cmd_topic, self.cmd_vel_type, cmd_hash)
        self.odom_key = data_key(domain, self.odom_topic, codec.ODOMETRY, odom_hash)
        zid = str(session.zid())
        self.tokens = {
            "node": node_token(domain, zid, NODE_ID, self.namespace, node_name),
            "publisher": entity_token(domain, zid, NODE_ID, PUBLISHER_ID, "MP", self.namespace, node_name,
                                      self.cmd_topic, self.cmd_vel_type, cmd_hash, TURTLEBOT3_QOS),
            "subscription": entity_token(domain, zid, NODE_ID, SUBSCRIPTION_ID, "MS", self.namespace, node_name,
                                         self.odom_topic, codec.ODOMETRY, odom_hash, TURTLEBOT3_QOS),
        }  # fmt: skip
        self.gid = entity_gid(self.tokens["publisher"])
        self._declare_cmd_publisher(session, self.cmd_key)
        self._subscribe_odom(session, self.odom_key, self._on_odom)
        for token in self.tokens.values():
            self._keep(session.liveliness().declare_token(token))
        self._zid = zid
        self._keep(session.liveliness().declare_subscriber(f"{ADMIN_SPACE}/{domain}/**", self._on_token, history=True))

    def _on_token(self, sample: Any) -> None:
        """A liveliness token came or went: track the robot's cmd_vel subscriptions and judge their type."""
        import zenoh

        key = str(sample.key_expr)
        entity = parse_token(key)
        if entity is None or entity.kind != "MS" or entity.topic != self.cmd_topic or entity.session_id == self._zid:
            return
        with self._lock:
            if self._cmd_vel_reader(key, entity.type_name if sample.kind == zenoh.SampleKind.PUT else None):
                self._judge_cmd_vel()

    def _topic_key(self, topic: str, ros_type: str) -> str:
        return data_key(self.domain_id, topic, ros_type, type_hash(ros_type, self._settings.options))

    def _topic_payload(self, sample: Any) -> bytes | None:
        try:
            if sample.attachment is None:
                raise CodecError("rmw_zenoh sample without an attachment")
            Attachment.unpack(sample.attachment.to_bytes())
        except CodecError:
            return None
        return bytes(sample.payload.to_bytes())

    @property
    def attachment_format(self) -> AttachmentFormat:
        """The layout commands go out in: the configured one, else the robot's, else positional."""
        return self._write_format or self.robot_format or "positional"

    def _publish(self, cmd: OutgoingCommand) -> None:
        kind = self._settings.cmd_vel_type
        raw = codec.encode_cmd_vel(kind, cmd.linear_x, cmd.angular_z, cmd.stamp_ns, cmd.frame_id)
        attachment = Attachment(self._seq, cmd.stamp_ns, self.gid).pack(self.attachment_format)
        self._seq += 1
        self._pub.put(raw, attachment=attachment)

    def _on_odom(self, sample: Any) -> None:
        rx = time.monotonic_ns()
        try:
            if sample.attachment is None:
                raise CodecError("rmw_zenoh sample without an attachment")
            att, fmt = Attachment.unpack_format(sample.attachment.to_bytes())
        except CodecError:
            self._deliver(None)
            return
        with self._lock:
            self.robot_format = fmt
            last = self._last_seq.get(att.gid)
            if last is not None and att.sequence_number > last + 1:
                self.lost += att.sequence_number - last - 1
            self._last_seq[att.gid] = att.sequence_number
        self._deliver_cdr(sample.payload.to_bytes(), rx)


@dataclass(frozen=True)
class GraphEntity:
    """One entity of a robot's ROS graph, parsed from its rmw_zenoh liveliness token."""

    domain_id: int
    session_id: str
    kind: str
    namespace: str
    node_name: str
    topic: str | None = None
    type_name: str | None = None
    type_hash: str | None = None
    qos: str | None = None


def parse_token(key: str) -> GraphEntity | None:
    """A :class:`GraphEntity` from a ``@ros2_lv/...`` token, or ``None`` if ``key`` is not of that form."""
    parts = key.split("/")
    if len(parts) < 9 or parts[0] != ADMIN_SPACE or parts[5] not in ("NN", "MP", "MS", "SS", "SC"):
        return None
    try:
        domain = int(parts[1])
    except ValueError:
        return None
    ns = "/" if parts[7] == "%" else parts[7].replace("%", "/")
    if parts[5] == "NN":
        return GraphEntity(domain, parts[2], parts[5], ns, parts[8])
    if len(parts) != 13:
        return None
    return GraphEntity(domain, parts[2], parts[5], ns, parts[8], parts[9].replace("%", "/"), parts[10], parts[11],
                       parts[12])  # fmt: skip


def graph(session: Any, domain_id: int, timeout_s: float = 2.0) -> list[GraphEntity]:
    """Every entity of ROS domain ``domain_id`` reachable from ``session`` (a liveliness query, as rmw_zenoh does)."""
    out: list[GraphEntity] = []
    for reply in session.liveliness().get(f"{ADMIN_SPACE}/{domain_id}/**", timeout=timeout_s):
        with contextlib.suppress(Exception):
            entity = parse_token(str(reply.ok.key_expr))
            if entity is not None:
                out.append(entity)
    return out


def open_link(settings: LinkSettings) -> RobotLink:
    """The ``rmw_zenoh`` backend's factory (see :data:`bridge.link.BACKEND_MODULES`)."""
    return RmwZenohLink(settings)
