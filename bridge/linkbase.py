"""What every robot link does alike, whatever its transport (:class:`LinkBase`), and the Zenoh side the
``ros2dds`` and ``rmw_zenoh`` links share (:class:`ZenohLink`).

The contract every backend keeps, because only this module implements it:

- a command with a non-finite field goes out as zero velocity and is counted (``stats.cmd_nonfinite``);
- a finite command beyond the link's limits (``LinkSettings.v_max`` m/s, ``w_max`` rad/s) goes out clamped
  to them, each field keeping its sign, and is counted (``stats.cmd_clamped``);
- every stamp a sample carries (a TwistStamped header; the source timestamp of an rmw_zenoh attachment or of a
  DDS sample, Twist or TwistStamped alike) is :func:`command_stamp`'s: the caller's, or the link's wall clock at
  the send when the caller gave none;
- :meth:`LinkBase.close` releases the transport once; a second close does nothing, and a command sent after
  close is dropped and counted (``stats.cmd_after_close``), not raised: the bridge's timer and Zenoh's
  callback threads may still be sending while the process shuts down;
- while the link knows the robot's own cmd_vel reader to have another type than the one it would send (or, with
  ``cmd_vel_auto``, knows no type yet), nothing goes out: every command is counted (``stats.cmd_refused``) and
  ``stats.cmd_vel_refusal`` says why; a mismatch is logged once, as one warning line, when it starts;
- settings a link cannot keep its contract with (limits not positive and finite, an unknown ``cmd_vel_type``)
  are a :class:`~bridge.errors.LinkError` before anything is declared, and a transport that fails half-way
  through opening is released before the :class:`~bridge.errors.LinkError` is raised.

A backend implements its transport only: :meth:`LinkBase._open` (declare), :meth:`LinkBase._publish` (one
bounded, stamped command) and :meth:`LinkBase._release` (undo whatever ``_open`` got done, even half of it);
the odometry it receives it hands to :meth:`LinkBase._deliver` (decoded) or :meth:`LinkBase._deliver_cdr`. To carry
a map-frame pose source (``LinkSettings.pose``) it subscribes a topic by name and type
(:meth:`LinkBase._subscribe_topic`; on Zenoh just the key, :meth:`ZenohLink._topic_key`); decoding, the frame check
and the counts are done here, once (:meth:`LinkBase._deliver_pose_cdr`). Odometry in other frames than the robot's
``odom``/``base_footprint`` (with or without its namespace) is counted (``stats.odom_wrong_frame``) and dropped.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar, Literal, Self, get_args

from bridge.errors import LinkError
from bridge.link import (
    CmdVelType,
    LinkSettings,
    LinkStats,
    OdometryHandler,
    OdometrySample,
    VelocityCommand,
    robot_namespace,
)
from bridge.pose import PoseHandler, decode_pose, odometry_frames
from bridge.rosnames import dds_type_name

log = logging.getLogger(__name__)

Bounding = Literal["ok", "nonfinite", "clamped"]


@dataclass(frozen=True)
class OutgoingCommand:
    """A command as it leaves a link: finite, within the limits, stamped (ns since the Unix epoch)."""

    linear_x: float
    angular_z: float
    stamp_ns: int
    frame_id: str


def bound_command(linear_x: float, angular_z: float, v_max: float, w_max: float) -> tuple[float, float, Bounding]:
    """``(v m/s, w rad/s, what was done)``: zero for a non-finite command, else each field clamped to ±its limit."""
    if not (math.isfinite(linear_x) and math.isfinite(angular_z)):
        return 0.0, 0.0, "nonfinite"
    v = min(max(linear_x, -v_max), v_max)
    w = min(max(angular_z, -w_max), w_max)
    return v, w, "ok" if (v, w) == (linear_x, angular_z) else "clamped"


def command_stamp(cmd: VelocityCommand, wall_ns: Callable[[], int]) -> int:
    """The stamp (ns since the Unix epoch) a command goes out with: the caller's, else ``wall_ns()`` now."""
    return wall_ns() if cmd.stamp_ns is None else int(cmd.stamp_ns)


def cmd_vel_type_of(type_name: str) -> CmdVelType | None:
    """``Twist`` or ``TwistStamped`` for their DDS type names (``geometry_msgs::msg::dds_::Twist_``), else ``None``."""
    from agent import codec

    kinds: tuple[CmdVelType, ...] = get_args(CmdVelType)
    return next((k for k in kinds if dds_type_name(codec.CMD_VEL_TYPENAMES[k]) == type_name), None)


def cmd_vel_verdict(
    reader_types: set[str], configured: CmdVelType, auto: bool
) -> tuple[CmdVelType | None, str | None, bool]:
    """What to send, given the DDS type names of the robot's cmd_vel readers: ``(type to send or None, why not
    or None, a mismatch)``. No reader yet: the configured type (``None`` with ``auto``)."""
    names = sorted(reader_types)
    shown = " and ".join(sorted(n.split("::")[-1].rstrip("_") for n in names))
    if not names:
        return (
            (None, "no cmd_vel reader of the robot discovered yet (cmd_vel: auto)", False)
            if auto
            else (configured, None, False)
        )
    if len(names) > 1:
        return (
            None,
            f"the robot's cmd_vel has readers of more than one type ({shown}): cannot tell which it reads",
            True,
        )
    kind = cmd_vel_type_of(names[0])
    if kind is None:
        return None, f"the robot subscribes cmd_vel as {names[0]}, neither Twist nor TwistStamped", True
    if auto or kind == configured:
        return kind, None, False
    return (
        None,
        f"the robot subscribes cmd_vel as {kind} but the fleet file says {configured} (set cmd_vel: {kind} or auto)",
        True,
    )


def check_settings(settings: LinkSettings) -> None:
    """:class:`LinkError` unless the limits are positive and finite and ``cmd_vel_type`` is Twist or TwistStamped."""
    for name, value in (("v_max", settings.v_max), ("w_max", settings.w_max)):
        if not (math.isfinite(value) and value > 0):
            raise LinkError(f"{settings.robot}: {name} must be positive and finite, got {value!r}")
    if settings.cmd_vel_type not in get_args(CmdVelType):
        raise LinkError(f"{settings.robot}: cmd_vel_type must be Twist or TwistStamped, got {settings.cmd_vel_type!r}")


class LinkBase(ABC):
    """A :class:`~bridge.link.RobotLink` whose transport a subclass supplies (see the module docstring).

    :attr:`_lock` guards ``_closed`` and is held around :meth:`_publish`; a subclass may take it for state of
    its own, but not inside ``_publish`` (it is not re-entrant).
    """

    backend: ClassVar[str]
    """The backend's name in :data:`bridge.link.BACKEND_MODULES` (for messages)."""

    def __init__(self, settings: LinkSettings) -> None:
        check_settings(settings)
        self._settings = settings
        self._stats = LinkStats()
        self._handler: OdometryHandler | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._cmd_vel_readers: dict[str, str] = {}
        """The robot's cmd_vel readers seen in its graph (not this link's own), by their key: their DDS type names."""
        self._pose_handler: PoseHandler | None = None
        self._odom_frames = odometry_frames(robot_namespace(settings.robot, settings.options))
        try:
            self._open()
            if settings.pose is not None:
                self._subscribe_topic(settings.pose.topic, settings.pose.ros_type, self._deliver_pose_cdr)
        except LinkError:
            self._abandon()
            raise
        except Exception as exc:
            self._abandon()
            raise LinkError(f"{settings.robot}: cannot open the {self.backend} link: {exc}") from None

    @abstractmethod
    def _open(self) -> None:
        """Declare the transport: a ``cmd_vel`` publisher and an ``odom`` subscription (raise to give up)."""

    def _subscribe_topic(self, topic: str, ros_type: str, deliver: Callable[[bytes, int], None]) -> None:
        """Subscribe the ROS topic ``topic`` (fully qualified) of ``ros_type``; hand each sample's CDR and its receipt
        (``time.monotonic_ns()``) to ``deliver``. What a backend must do to carry a pose source."""
        raise LinkError(f"{self.robot}: the {self.backend} backend cannot subscribe {topic} (pose sources)")

    def set_pose_handler(self, handler: PoseHandler | None) -> None:
        """The callback given every map-frame pose of ``settings.pose`` in its frame (others counted, dropped)."""
        self._pose_handler = handler

    def _deliver_pose_cdr(self, raw: bytes, rx_ns: int) -> None:
        """Decode one pose of the configured source, check its frame, hand it to the pose handler."""
        from agent.errors import CodecError

        source = self._settings.pose
        if source is None:
            return
        try:
            pose = decode_pose(raw, source.ros_type, rx_ns)
        except CodecError:
            self._stats.add(pose_malformed=1)
            return
        if pose.frame_id.lstrip("/") != source.frame:
            self._stats.add(pose_wrong_frame=1)
            return
        self._stats.add(pose_received=1)
        handler = self._pose_handler
        if handler is not None:
            try:
                handler(pose)
            except Exception:
                log.exception("%s: pose handler failed", self.robot)

    @abstractmethod
    def _publish(self, cmd: OutgoingCommand) -> None:
        """Put ``cmd`` on ``cmd_vel`` now, encoded per ``cmd_vel_type`` (called under :attr:`_lock`, never closed)."""

    @abstractmethod
    def _release(self) -> None:
        """Undeclare whatever :meth:`_open` declared, even if it stopped half-way (called once, not under the lock)."""

    def _abandon(self) -> None:
        self._closed = True
        try:
            self._release()
        except Exception:  # the open's own error is the one to report
            log.debug("%s: releasing a half-open link failed", self.robot, exc_info=True)

    @property
    def robot(self) -> str:
        return self._settings.robot

    @property
    def settings(self) -> LinkSettings:
        return self._settings

    @property
    def stats(self) -> LinkStats:
        return self._stats

    @property
    def closed(self) -> bool:
        return self._closed

    def send_velocity(self, cmd: VelocityCommand) -> None:
        """Send ``cmd`` bounded and stamped per the contract; after :meth:`close`, drop it and count it."""
        s = self._settings
        v, w, bounding = bound_command(cmd.linear_x, cmd.angular_z, s.v_max, s.w_max)
        out = OutgoingCommand(v, w, command_stamp(cmd, s.wall_ns), cmd.frame_id)
        with self._lock:
            if self._closed:
                self._stats.add(cmd_after_close=1)
                return
            if self._stats.cmd_vel_refusal is not None:
                self._stats.add(cmd_refused=1)
                return
            self._publish(out)
        self._stats.add(cmd_sent=1, cmd_nonfinite=bounding == "nonfinite", cmd_clamped=bounding == "clamped")

    def set_odometry_handler(self, handler: OdometryHandler | None) -> None:
        self._handler = handler

    def cmd_vel_readers(self) -> dict[str, str]:
        """The robot's cmd_vel readers seen so far: DDS type name by reader key (a GUID, a liveliness token)."""
        with self._lock:
            return dict(self._cmd_vel_readers)

    def _cmd_vel_reader(self, key: str, type_name: str | None) -> bool:
        """The robot's cmd_vel reader ``key`` was seen with ``type_name`` (``None``: it went away); whether that
        changed anything (call under :attr:`_lock`, then :meth:`_judge_cmd_vel` if it did)."""
        if type_name is None:
            return self._cmd_vel_readers.pop(key, None) is not None
        changed = self._cmd_vel_readers.get(key) != type_name
        self._cmd_vel_readers[key] = type_name
        return changed

    def _judge_cmd_vel(self) -> CmdVelType | None:
        """Refuse or drive per :func:`cmd_vel_verdict` of the readers seen; the type to send (under :attr:`_lock`)."""
        s = self._settings
        kind, refusal, mismatch = cmd_vel_verdict(set(self._cmd_vel_readers.values()), s.cmd_vel_type, s.cmd_vel_auto)
        self._refuse(refusal, mismatch=mismatch)
        return kind

    def _refuse(self, reason: str | None, *, mismatch: bool = True) -> None:
        """Refuse to send (``reason``) or drive again (``None``); a new ``mismatch`` is logged as a warning."""
        previous = self._stats.cmd_vel_refusal
        if reason == previous:
            return
        self._stats.cmd_vel_refusal = reason
        if reason is None:
            log.info("%s: cmd_vel type confirmed, driving", self.robot)
        elif mismatch:
            log.warning("%s: refusing to drive: %s", self.robot, reason)
        else:
            log.info("%s: not driving yet: %s", self.robot, reason)

    def _deliver(self, sample: OdometrySample | None) -> None:
        """Hand one odometry sample to the handler; ``None`` (it did not decode) is counted malformed.

        A sample with no handler yet is counted unhandled; a handler that raises is logged, never propagated
        into the transport's thread.
        """
        if sample is None:
            self._stats.add(odom_malformed=1)
            return
        frames, children = self._odom_frames
        if sample.frame_id not in frames or sample.child_frame_id not in children:
            self._stats.add(odom_wrong_frame=1)
            return
        handler = self._handler
        if handler is None:
            self._stats.add(odom_unhandled=1)
            return
        self._stats.add(odom_received=1)
        try:
            handler(sample)
        except Exception:
            log.exception("%s: odometry handler failed", self.robot)

    def _deliver_cdr(self, raw: bytes, rx_ns: int) -> None:
        """Decode one nav_msgs/Odometry CDR sample received at ``rx_ns`` (monotonic) and :meth:`_deliver` it."""
        from agent import codec
        from agent.errors import CodecError

        try:
            o = codec.decode_odometry(raw)
        except CodecError:
            self._deliver(None)
            return
        self._deliver(
            OdometrySample(o.x, o.y, o.yaw, o.linear_x, o.angular_z, o.stamp_ns, rx_ns, o.frame_id, o.child_frame_id)
        )

    def close(self) -> None:
        """Release the transport; a second call does nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._release()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class ZenohLink(LinkBase):
    """A link on the bridge's Zenoh session (``settings.session``), which it uses but does not own.

    A subclass declares its keys in :meth:`_declare` through :meth:`_declare_cmd_publisher`, :meth:`_subscribe_odom`
    and :meth:`_keep`; everything kept is undeclared, newest first, on close.
    """

    drop_when_congested: ClassVar[bool] = False
    """``cmd_vel`` puts drop rather than block when the network backs up."""

    def __init__(self, settings: LinkSettings) -> None:
        self._declared: list[Any] = []
        self._pub: Any = None
        super().__init__(settings)

    def _open(self) -> None:
        session = self._settings.session
        if self._settings.cmd_vel_auto:
            raise LinkError(f"{self.robot}: cmd_vel: auto is not supported by the {self.backend} backend yet")
        if session is None:
            raise LinkError(f"{self.robot}: the {self.backend} link needs a Zenoh session")
        self._declare(session)

    @abstractmethod
    def _declare(self, session: Any) -> None:
        """Declare this backend's publisher, subscriber and tokens on ``session``."""

    def _keep(self, entity: Any) -> Any:
        """Keep ``entity`` to undeclare it on close; returns it."""
        self._declared.append(entity)
        return entity

    def _declare_cmd_publisher(self, session: Any, key: str) -> None:
        import zenoh

        congestion = zenoh.CongestionControl.DROP if self.drop_when_congested else zenoh.CongestionControl.BLOCK
        self._pub = self._keep(
            session.declare_publisher(
                key,
                encoding=zenoh.Encoding.APPLICATION_CDR,
                congestion_control=congestion,
                reliability=zenoh.Reliability.RELIABLE,
                express=True,
            )
        )

    def _subscribe_odom(self, session: Any, key: str, on_sample: Callable[[Any], None]) -> None:
        self._keep(session.declare_subscriber(key, on_sample))

    def _topic_key(self, topic: str, ros_type: str) -> str:
        """The Zenoh key of the ROS topic ``topic`` of ``ros_type`` on this backend."""
        raise NotImplementedError

    def _topic_payload(self, sample: Any) -> bytes | None:
        """A sample's CDR, or ``None`` when the backend finds it malformed (an rmw_zenoh attachment missing)."""
        return bytes(sample.payload.to_bytes())

    def _subscribe_topic(self, topic: str, ros_type: str, deliver: Callable[[bytes, int], None]) -> None:
        import time

        assert self._settings.session is not None  # checked in _open

        def on_sample(sample: Any) -> None:
            rx = time.monotonic_ns()
            raw = self._topic_payload(sample)
            if raw is None:
                self._stats.add(pose_malformed=1)
                return
            deliver(raw, rx)

        self._keep(self._settings.session.declare_subscriber(self._topic_key(topic, ros_type), on_sample))

    def cmd_vel_matched(self) -> bool:
        """True once Zenoh routes ``cmd_vel`` to at least one subscriber (the robot is listening)."""
        with self._lock:
            return not self._closed and self._pub is not None and bool(self._pub.matching_status.matching)

    def _release(self) -> None:
        for entity in reversed(self._declared):
            with contextlib.suppress(Exception):  # the session may be closing already
                entity.undeclare()
        self._declared.clear()
