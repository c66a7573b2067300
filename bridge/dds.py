"""The ``dds`` backend: a stock TurtleBot3 reached straight over DDS, with no Zenoh on the robot.

One Cyclone DDS participant per robot, in the robot's ROS 2 domain (:func:`bridge.rosnames.ros_domain`: the
fleet file's, or ``ROS_DOMAIN_ID`` where the fleet file leaves it at 0). The namespace is the robot's name
unless ``options.namespace`` says otherwise (``""`` for a robot launched without one, alone in its domain).
ROS 2's ``/<ns>/cmd_vel`` is the DDS topic ``rt/<ns>/cmd_vel`` of type ``geometry_msgs::msg::dds_::Twist_``
(Humble) or ``...TwistStamped_`` (Jazzy); ``/<ns>/odom`` is ``rt/<ns>/odom`` of ``nav_msgs::msg::dds_::Odometry_``.
Both use the QoS turtlebot3_node declares (reliable, keep last 10, volatile), so its subscription matches our
writer and our reader its writer.

The robot's own cmd_vel type: the link reads Cyclone's builtin ``DCPSSubscription`` topic, which gives the topic and
type name of every reader DDS discovery finds, and keeps the readers of ``rt/<ns>/cmd_vel`` in other participants.
While one of them has another type than the configured one (a turtlebot3 <= 2.2.5 on Jazzy reads Twist), or readers
of both types are there, the link refuses to drive (:class:`~bridge.linkbase.LinkBase`: nothing is sent, each command
is counted in ``stats.cmd_refused``, ``stats.cmd_vel_refusal`` says why). With ``cmd_vel_auto`` it writes in the type
discovered, once there is one (a writer of that type is created then), and sends nothing before. Until a reader is
seen the configured type is sent as before: DDS itself delivers it only to readers of the same type name.

Robots on Fast DDS 3 (Kilted and later) need a Cyclone setting the link adds itself
(:func:`bridge.ddsconfig.use_fastdds3_compat`), or their Odometry never matches.

Cyclone serializes the :mod:`bridge.dds_types` structs itself; their CDR equals rosbags' (pinned in the
tests). A command's stamp is also its DDS source timestamp (what ROS 2 reports as the message's). Odometry
is taken on a thread of the link's own (a wait set, not a Cyclone listener: a listener runs on Cyclone's
receive thread, where writing, as a handler may do, can deadlock).

``options.command_log`` (a path) appends every command as the link wrote it to ``cmd_vel`` to that file, one JSON
object a line (``stamp_ns`` = the DDS source timestamp, ``linear_x`` m/s, ``angular_z`` rad/s, and ``frame_id``
for TwistStamped): what interop tests compare with what a ROS 2 node received.

``cyclonedds`` is optional (``pip install triform[dds]``); without it :func:`open_link` raises a
:class:`~bridge.errors.LinkError` that says so, and the rest of the package still imports.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, Any

from bridge.ddsconfig import fastdds3_problem, require_cyclonedds, use_fastdds3_compat
from bridge.errors import LinkError
from bridge.link import CmdVelType, LinkSettings, OdometrySample
from bridge.linkbase import LinkBase, OutgoingCommand, cmd_vel_verdict
from bridge.rosnames import dds_topic, ros_domain, ros_namespace

log = logging.getLogger(__name__)

HISTORY_DEPTH = 10
"""turtlebot3_node's ``rclcpp::QoS(rclcpp::KeepLast(10))`` on ``cmd_vel`` and ``odom``."""
_WAIT_S = 0.2


def ros_qos() -> Any:
    """Reliable, keep last 10, volatile: what turtlebot3_node declares (rclcpp's defaults with depth 10)."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(
        Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
        Policy.History.KeepLast(HISTORY_DEPTH),
        Policy.Durability.Volatile,
    )


def delete_entities(*entities: Any) -> None:
    """Delete Cyclone entities now, children first (Cyclone otherwise deletes them when Python collects them)."""
    for entity in entities:
        if entity is None:
            continue
        try:
            entity.__del__()
        except Exception:  # a handle Cyclone already deleted with its parent
            log.debug("entity already deleted", exc_info=True)


def odometry_sample(msg: Any, received_ns: int) -> OdometrySample | None:
    """An :class:`OdometrySample` from a ``dds_types.Odometry``, or ``None`` when a number is not finite."""
    pose = msg.pose.pose
    twist = msg.twist.twist
    yaw = pose.orientation.yaw()
    values = (pose.position.x, pose.position.y, yaw, twist.linear.x, twist.angular.z)
    if not all(math.isfinite(v) for v in values):
        return None
    return OdometrySample(
        x=float(pose.position.x),
        y=float(pose.position.y),
        yaw=float(yaw),
        linear_x=float(twist.linear.x),
        angular_z=float(twist.angular.z),
        stamp_ns=msg.header.stamp.to_ns(),
        received_ns=received_ns,
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
    )


@dataclass(frozen=True)
class Endpoint:
    """A reader or writer seen through DDS discovery: its topic, DDS type name and reliability."""

    topic: str
    type_name: str
    reliable: bool


class DdsLink(LinkBase):
    """A :class:`~bridge.link.RobotLink` over plain DDS (see the module docstring)."""

    backend = "dds"

    def __init__(self, settings: LinkSettings) -> None:
        self._entities: list[Any] = []
        self._stop: Any = None
        self._thread: threading.Thread | None = None
        self._command_log: IO[str] | None = None
        self._writers: dict[str, Any] = {}
        self._sending: CmdVelType | None = None
        self._topic_readers: list[tuple[Any, Callable[[bytes, int], None]]] = []
        super().__init__(settings)

    def _keep(self, entity: Any) -> Any:
        """Keep a Cyclone entity to delete it on close (newest first); returns it."""
        self._entities.append(entity)
        return entity

    def _open(self) -> None:
        require_cyclonedds()
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsSubscription
        from cyclonedds.core import GuardCondition, InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from bridge import dds_types

        settings = self._settings
        self._types = dds_types
        try:
            self.domain_id = ros_domain(settings.ros_domain_id, settings.options)
            self.namespace = ros_namespace(settings.robot, settings.options)
        except ValueError as exc:
            raise LinkError(f"{settings.robot}: {exc}") from None
        self.cmd_topic = dds_topic(self.namespace, "cmd_vel")
        self.odom_topic = dds_topic(self.namespace, "odom")
        qos = ros_qos()
        if not use_fastdds3_compat():
            log.warning("%s: %s", settings.robot, fastdds3_problem())
        try:
            self._participant: Any = self._keep(DomainParticipant(self.domain_id))
        except Exception as exc:
            raise LinkError(
                f"{settings.robot}: cannot create a DDS participant in domain {self.domain_id}: {exc}"
            ) from None
        self._qos = qos
        if not settings.cmd_vel_auto:
            self._sending = settings.cmd_vel_type
            self._writer_for(settings.cmd_vel_type)
        else:
            self._refuse(cmd_vel_verdict(set(), settings.cmd_vel_type, True)[1], mismatch=False)
        odom_t = self._keep(Topic(self._participant, self.odom_topic, dds_types.Odometry, qos=qos))
        self._reader: Any = self._keep(DataReader(self._participant, odom_t, qos=qos))
        ready = self._keep(ReadCondition(self._reader, SampleState.NotRead | ViewState.Any | InstanceState.Any))
        self._subscriptions: Any = self._keep(BuiltinDataReader(self._participant, BuiltinTopicDcpsSubscription))
        discovered = self._keep(
            ReadCondition(self._subscriptions, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        )
        self._stop = self._keep(GuardCondition(self._participant))
        self._waitset: Any = self._keep(WaitSet(self._participant))
        self._waitset.attach(ready)
        self._waitset.attach(discovered)
        self._waitset.attach(self._stop)
        log_path = settings.options.get("command_log")
        if log_path:
            try:
                self._command_log = open(log_path, "a", encoding="utf-8")  # noqa: SIM115 (closed in _release)
            except OSError as exc:
                raise LinkError(f"{settings.robot}: cannot open the command log {log_path}: {exc}") from None
        self._thread = threading.Thread(target=self._take_loop, name=f"dds-odom-{settings.robot}", daemon=True)
        self._thread.start()

    def _subscribe_topic(self, topic: str, ros_type: str, deliver: Callable[[bytes, int], None]) -> None:
        """A reader of ``topic`` (``rt/<topic>``) in the ROS QoS; its samples go to ``deliver`` as CDR (Cyclone's
        own serialization, the same bytes as the robot's) from the odometry thread."""
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        kind = self._types.POSE_TYPES.get(ros_type)
        if kind is None:
            raise LinkError(f"{self.robot}: the dds backend has no DDS type for {ros_type}")
        t = self._keep(Topic(self._participant, "rt" + topic, kind, qos=self._qos))
        reader = self._keep(DataReader(self._participant, t, qos=self._qos))
        self._waitset.attach(self._keep(ReadCondition(reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)))
        with self._lock:
            self._topic_readers.append((reader, deliver))

    def _writer_for(self, kind: CmdVelType) -> Any:
        """The ``cmd_vel`` writer of ``kind``, created on first use (under :attr:`_lock` once the link is open)."""
        writer = self._writers.get(kind)
        if writer is None:
            from cyclonedds.pub import DataWriter
            from cyclonedds.topic import Topic

            topic = self._keep(Topic(self._participant, self.cmd_topic, self._types.CMD_VEL_TYPES[kind], qos=self._qos))
            writer = self._writers[kind] = self._keep(DataWriter(self._participant, topic, qos=self._qos))
        return writer

    @property
    def _writer(self) -> Any:
        """The writer of the type being sent (the configured one before any is discovered)."""
        return self._writers.get(self._sending or self._settings.cmd_vel_type)

    @property
    def sending(self) -> CmdVelType | None:
        """The cmd_vel type commands go out in now (``None``: none, with ``cmd_vel_auto`` before discovery)."""
        return self._sending

    def _publish(self, cmd: OutgoingCommand) -> None:
        kind = self._sending
        writer = None if kind is None else self._writers.get(kind)
        if kind is None or writer is None:
            return
        stamped = kind == "TwistStamped"
        t = self._types
        msg: Any = t.twist_command(cmd.linear_x, cmd.angular_z)
        if stamped:
            header = t.Header(stamp=t.Time.from_ns(cmd.stamp_ns), frame_id=cmd.frame_id)
            msg = t.TwistStamped(header=header, twist=msg)
        writer.write(msg, timestamp=cmd.stamp_ns)
        if self._command_log is not None:
            entry: dict[str, Any] = {"stamp_ns": cmd.stamp_ns, "linear_x": cmd.linear_x, "angular_z": cmd.angular_z}
            if stamped:
                entry["frame_id"] = cmd.frame_id
            self._command_log.write(json.dumps(entry) + "\n")
            self._command_log.flush()

    def matched_subscribers(self) -> int:
        """How many DDS readers of ``cmd_vel`` (same topic, type and compatible QoS) our writer reaches now."""
        writer = self._writer
        return 0 if writer is None else int(writer.get_publication_matched_status().current_count)

    def matched_publishers(self) -> int:
        """How many DDS writers of ``odom`` our reader is matched with now."""
        return int(self._reader.get_subscription_matched_status().current_count)

    def discovered(self, timeout_s: float = 1.0) -> tuple[list[Endpoint], list[Endpoint]]:
        """Readers of ``cmd_vel`` and writers of ``odom`` seen through discovery, *whatever their type*.

        A robot whose ``cmd_vel`` subscription has another type than ours (Twist vs TwistStamped) never
        matches; this is how the doctor sees it.
        """
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription

        readers: list[Endpoint] = []
        writers: list[Endpoint] = []
        subs = BuiltinDataReader(self._participant, BuiltinTopicDcpsSubscription)
        pubs = BuiltinDataReader(self._participant, BuiltinTopicDcpsPublication)
        own = self._participant.guid
        try:
            time.sleep(timeout_s)  # discovery data arrives in the background
            for sample in subs.take(N=256):
                if getattr(sample, "topic_name", None) == self.cmd_topic and sample.participant_key != own:
                    readers.append(Endpoint(sample.topic_name, sample.type_name, _is_reliable(sample.qos)))
            for sample in pubs.take(N=256):
                if getattr(sample, "topic_name", None) == self.odom_topic and sample.participant_key != own:
                    writers.append(Endpoint(sample.topic_name, sample.type_name, _is_reliable(sample.qos)))
        finally:
            delete_entities(subs, pubs)
        return readers, writers

    def _on_subscriptions(self, samples: list[Any]) -> None:
        """Discovery news of readers (under :attr:`_lock`): track the robot's cmd_vel readers, judge their type."""
        from cyclonedds.core import InstanceState

        own = self._participant.guid
        changed = False
        for sample in samples:
            key = str(sample.key)
            if sample.sample_info.instance_state != InstanceState.Alive:
                changed |= self._cmd_vel_reader(key, None)
            elif sample.topic_name == self.cmd_topic and sample.participant_key != own:
                changed |= self._cmd_vel_reader(key, sample.type_name)
        if not changed:
            return
        s = self._settings
        kind = self._judge_cmd_vel()
        if kind is not None:
            self._writer_for(kind)
            if kind != self._sending:
                log.info("%s: sending cmd_vel as %s (the robot's reader)", self.robot, kind)
        self._sending = kind if kind is not None or s.cmd_vel_auto else self._sending

    def _discover(self) -> None:
        try:
            news = self._subscriptions.take(N=64)
            if news:
                self._on_subscriptions(news)
        except Exception:  # a discovery sample that does not decode must not stop odometry
            log.warning("%s: reading DDS discovery failed", self.robot, exc_info=True)

    def _take_loop(self) -> None:
        odometry_type = self._types.Odometry
        while not self._closed:
            try:
                self._waitset.wait(int(_WAIT_S * 1e9))
                with self._lock:
                    if self._closed:
                        return
                    self._discover()
                    samples = self._reader.take(N=32)
                    topics = [(r.take(N=32), deliver) for r, deliver in self._topic_readers]
            except Exception:
                if self._closed:
                    return
                self._deliver(None)
                log.debug("%s: undecodable odometry sample", self.robot, exc_info=True)
                continue
            now = time.monotonic_ns()
            for msg in samples:
                if isinstance(msg, odometry_type):  # else an instance-state notice (a writer went away), not data
                    self._deliver(odometry_sample(msg, now))
            for taken, deliver in topics:
                for msg in taken:
                    if hasattr(msg, "serialize"):
                        deliver(msg.serialize(), now)

    def _release(self) -> None:
        """Stop the odometry thread, then delete the participant and everything in it."""
        if self._stop is not None:
            self._stop.set(True)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._lock:
            delete_entities(*reversed(self._entities))
            self._entities.clear()
            if self._command_log is not None:
                self._command_log.close()
                self._command_log = None


def _is_reliable(qos: Any) -> bool:
    from cyclonedds.core import Policy

    try:
        return isinstance(qos[Policy.Reliability], Policy.Reliability.Reliable)
    except Exception:
        return False


def open_link(settings: LinkSettings) -> DdsLink:
    """The ``dds`` backend's factory (see :data:`bridge.link.BACKEND_MODULES`)."""
    return DdsLink(settings)
