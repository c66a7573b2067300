"""What a TurtleBot3 is to the fleet: odometry -> control point in the fleet frame; ``u`` -> cmd_vel; a watchdog.

- Odometry is in the robot's own ``odom`` frame, which starts at (0, 0, 0) where the robot booted. The
  robot's configured start pose ``(x0, y0, th0)`` places that frame in the fleet frame:
  ``(x, y) = (x0, y0) + R(th0) (x_odom, y_odom)``, ``heading = th0 + yaw_odom``; the control point is ``L``
  ahead of the axle (:func:`agent.kinematics.control_point`).
- ``u`` (the control point's desired velocity, fleet frame) becomes ``(v, w)`` by the unicycle transform
  with the *latest* heading, clipped at the robot's limits (:func:`agent.kinematics.saturated_command`),
  and goes out at once as Twist or TwistStamped through the robot link.
- A TurtleBot3 keeps its last command forever, so the bridge sends zero velocity itself, every tick, while
  the agent's command is older than ``command_s`` or odometry is older than ``odom_s``; and, with
  ``loop_timeout_s``, as soon as the command the robot drives answers odometry older than that (refused on arrival,
  cut at the next odometry or tick while held): on the bridge's own clock, whatever the agent's stamps say.
- With a map-frame pose source (AMCL, motion capture; the fleet file's ``pose``), each pose re-anchors the odometry
  frame (:meth:`Placement.anchored`): odometry still gives heading and motion between poses, the position is the
  source's; until the first pose no control point is sent, and a pose older than ``pose_timeout_s`` stops the
  robot as stale odometry does (state ``odom_stale``).
- Neither stream is trusted (:class:`agent.peers.PeerTrack`, one each): the agent's commands are ordered by
  its sequence number, dated on this bridge's clock with the agent's clock offset measured, refused when
  stamped outside a window of that offset, out of range, or above the rate limit; odometry carries no
  sequence number, so it is taken in the order it arrives and dated by its receipt, and refused when its
  stamp leaves the window around the robot's measured clock offset, when it places the robot beyond the
  fleet's arena or jumps farther than the robot can drive, or when it comes too fast.

The operator's stop (:meth:`Tb3Bridge.on_operator`) latches: from the stop on, no command of the agent reaches the
robot and every tick sends zero, until a resume. The latch is handed in at construction (the bridge process keeps it
in its state directory, so a restarted bridge is still stopped) and handed out on every change. With
``stop_channel`` required, a bridge that does not hear the stop channel's liveliness (:meth:`Tb3Bridge.on_stop_channel`)
holds the robot at zero too: a robot that cannot hear a stop must not move.

While the link refuses to drive (the robot's own cmd_vel reader has another type than configured:
``LinkStats.cmd_vel_refusal``), the state is ``cmd_vel_refused`` whatever else holds: nothing reaches the robot.

Latency: each control point sent to the agent has a sequence number; the agent echoes it in its command,
and the bridge measures odometry arrival -> cmd_vel sent on its own monotonic clock, with the instants in
between that it sees (:class:`LatencySample`).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from agent import codec
from agent.codec import (
    BRIDGE_AGENT_STALE,
    BRIDGE_CMD_VEL_REFUSED,
    BRIDGE_DRIVING,
    BRIDGE_NO_STOP_CHANNEL,
    BRIDGE_ODOM_STALE,
    BRIDGE_STARTING,
    BRIDGE_STOPPED,
    OPS_STOP,
    BridgeStatus,
    ControlPoint,
    ControlVelocity,
    OperatorCommand,
)
from agent.defaults import MAX_COORD_M, MAX_SPEED_M_S, MAX_TURN_RAD_S, NS
from agent.errors import CodecError
from agent.kinematics import saturated_command
from agent.peers import MAX_COMMAND_M_S, PeerTrack, TrackCounters, TrackPolicy, Verdict
from bridge.link import OdometrySample, RobotLink, VelocityCommand
from bridge.pose import PoseSample

RATE_FACTOR = 5.0
"""Odometry and commands are rate limited at this many times their configured rate."""
LATENCY_WINDOW = 400
"""Latencies behind the p50/p99 of each status message: the last this many commands (20 s at 20 Hz)."""
LATENCY_SAMPLES = 5000
"""Latencies a bridge keeps for its report: the last this many commands (over 4 min at 20 Hz, longer than a
demo or benchmark run, so there they are every one measured); older ones are dropped, keeping memory bounded
on a robot that runs for days."""
PENDING_POSES = 64


@dataclass(frozen=True)
class Placement:
    """Where a robot's odometry frame sits in the fleet frame: its start pose (x m, y m, th rad)."""

    x0: float
    y0: float
    th0: float

    @classmethod
    def anchored(cls, odom: tuple[float, float, float], pose: tuple[float, float, float]) -> Placement:
        """The placement that puts the odometry pose ``odom`` (x, y, yaw in ``odom``) at the fleet-frame ``pose``."""
        th0 = pose[2] - odom[2]
        c, s = math.cos(th0), math.sin(th0)
        return cls(pose[0] - (c * odom[0] - s * odom[1]), pose[1] - (s * odom[0] + c * odom[1]), th0)

    def to_fleet(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """An odometry pose in the fleet frame: (x m, y m, heading rad in (-pi, pi])."""
        c, s = math.cos(self.th0), math.sin(self.th0)
        heading = self.th0 + yaw
        return self.x0 + c * x - s * y, self.y0 + s * x + c * y, math.atan2(math.sin(heading), math.cos(heading))


@dataclass(frozen=True)
class BridgeSettings:
    """One robot's bridge: names, placement, ``L`` (m), limits (m/s, rad/s) and timeouts (s)."""

    fleet: str
    robot: str
    frame: str
    placement: Placement
    L: float
    v_max: float
    w_max: float
    command_timeout_s: float = 0.5
    odom_timeout_s: float = 0.5
    loop_timeout_s: float | None = None
    """The oldest (s) the odometry a command was computed from may be while the robot drives it, on this bridge's
    clock (the command names it by ``pose_seq``): an older command is refused on arrival, and one the robot holds is
    cut to zero at the first odometry or tick after it grows that old. ``None``: not checked."""
    bound_m: float = MAX_COORD_M
    """Largest plausible |x|, |y| (m) of the robot's control point in the fleet frame."""
    point_speed_m_s: float | None = None
    """Fastest (m/s) the robot can move its control point; ``None``: odometry jumps are not checked."""
    odom_hz: float = 20.0
    """The robot's odometry rate (Hz)."""
    command_hz: float = 20.0
    """The fastest the agent legitimately commands (Hz)."""
    pose_timeout_s: float | None = None
    """With a map-frame pose source (:meth:`Tb3Bridge.on_pose`): the oldest (s) its last pose may be for the robot
    to drive; ``None``: odometry placed at the start pose alone."""

    def command_policy(self) -> TrackPolicy:
        return TrackPolicy(max_rate_hz=RATE_FACTOR * self.command_hz, bound=MAX_COMMAND_M_S)

    def odom_policy(self) -> TrackPolicy:
        return TrackPolicy(max_rate_hz=RATE_FACTOR * self.odom_hz, bound=self.bound_m, v_max_m_s=self.point_speed_m_s)


@dataclass(frozen=True)
class LatencySample:
    """One command's way through the bridge (``time.monotonic_ns``): its odometry sample arrived, the control point
    made of it was encoded and handed to the session, the agent's command arrived, cmd_vel was sent."""

    pose_seq: int
    odom_rx_ns: int
    pose_sent_ns: int
    command_rx_ns: int
    sent_ns: int

    @property
    def total_s(self) -> float:
        """Odometry in -> cmd_vel out (s)."""
        return (self.sent_ns - self.odom_rx_ns) / NS


@dataclass
class BridgeCounters:
    odom_received: int = 0
    """Valid odometry samples the link handed over (before they are judged)."""
    commands_malformed: int = 0
    cmd_sent: int = 0
    zero_sent: int = 0
    poses_sent: int = 0
    latencies_measured: int = 0
    """Commands whose latency was measured, over the bridge's life."""
    latencies: deque[LatencySample] = field(default_factory=lambda: deque(maxlen=LATENCY_SAMPLES))
    """The last :data:`LATENCY_SAMPLES` of them, oldest first."""
    operator_commands: int = 0
    operator_malformed: int = 0
    commands_held: int = 0
    """Accepted commands of the agent not sent to the robot because it is held at zero (stopped)."""
    commands_late: int = 0
    """Commands refused because the odometry they answer arrived more than ``loop_timeout_s`` before them (or is no
    longer remembered), or cut while the robot held them once their odometry grew that old: computed for where the
    robot was, not where it is."""
    poses_applied: int = 0
    """Map-frame poses that re-anchored the odometry (a pose source configured)."""


class Tb3Bridge:
    """The bridge's logic between a :class:`RobotLink` and the agent's keys (``send_pose`` publishes one pose).

    :meth:`on_odometry` runs on the link's thread, :meth:`on_command` on Zenoh's, :meth:`tick` on the timer;
    times are ``time.monotonic_ns()`` (arrival, staleness, latency) and ``time.time_ns()`` (stamps).
    """

    def __init__(
        self,
        settings: BridgeSettings,
        link: RobotLink,
        send_pose: Callable[[bytes], None],
        wall_ns: Callable[[], int],
        mono_ns: Callable[[], int],
        *,
        latched: bool = False,
        operator_seq: int = 0,
        stop_channel: bool = False,
    ) -> None:
        """``latched``/``operator_seq``: the operator's latch as this robot last knew it; ``stop_channel``: hold the
        robot at zero while :meth:`on_stop_channel` says the stop channel is not heard (until it first is, too)."""
        self.s = settings
        self.link = link
        self._send_pose = send_pose
        self._wall = wall_ns
        self._mono = mono_ns
        self._lock = threading.Lock()
        self._io = threading.Lock()
        self._closed = False
        self.counters = BridgeCounters()
        self.commands = PeerTrack(settings.command_policy())
        """The agent's commands as this bridge judges them (read under :meth:`snapshot`'s lock)."""
        self.odometry = PeerTrack(settings.odom_policy())
        """The robot's odometry as this bridge judges it."""
        self._heading: float | None = None
        self._odom_seq = 0
        self._pose_seq = 0
        self._pending: deque[tuple[int, int, int]] = deque(maxlen=PENDING_POSES)
        """(pose seq, odometry arrival, control point handed to the session; ns) of the last control points."""
        self._driving_rx: int | None = None
        """Arrival (ns) of the odometry behind the moving command the robot holds (``None``: it holds zero)."""
        self.state = BRIDGE_STARTING
        self._latched = latched
        self._operator_seq = operator_seq
        self._need_channel = stop_channel
        self._channel = False
        self._placement: Placement | None = settings.placement if settings.pose_timeout_s is None else None
        """Where the odometry frame sits in the fleet frame; with a pose source, unknown until its first pose."""
        self._odom_now: tuple[float, float, float] | None = None
        self._map_pose: tuple[float, float, float] | None = None
        self._pose_rx: int | None = None

    def on_operator(self, raw: bytes) -> bool:
        """The operator's stop or resume (CDR :class:`OperatorCommand`); ``True`` when the latch changed (to be
        persisted). A stop sends zero at once."""
        with self._io:
            try:
                m = codec.decode(raw, OperatorCommand)
            except CodecError:
                with self._lock:
                    self.counters.operator_malformed += 1
                return False
            with self._lock:
                self.counters.operator_commands += 1
                changed = self._latched != (m.action == OPS_STOP)
                self._latched = m.action == OPS_STOP
                self._operator_seq = m.seq
            if self._latched and not self._closed:
                self._hold()
            return changed

    def on_stop_channel(self, heard: bool) -> None:
        """The stop channel's liveliness token appeared (``heard``) or vanished; losing it (if required) stops."""
        with self._io:
            with self._lock:
                self._channel = heard
            if not self._closed and self.held:
                self._hold()

    @property
    def latched(self) -> tuple[bool, int]:
        """(the operator's stop holds, the seq of the operator command that set it)."""
        with self._lock:
            return self._latched, self._operator_seq

    @property
    def held(self) -> bool:
        """The robot is held at zero: stopped by the operator, or (required) the stop channel not heard."""
        with self._lock:
            return self._held()

    def _held(self) -> bool:
        return self._latched or (self._need_channel and not self._channel)

    def _hold(self) -> int:
        """Send zero; the state says why (caller holds ``_io``, not ``_lock``)."""
        self._send(0.0, 0.0, zero=True)
        with self._lock:
            self.state = self._refused_or(BRIDGE_STOPPED if self._latched else BRIDGE_NO_STOP_CHANNEL)
            return self.state

    def _refused_or(self, state: int) -> int:
        return BRIDGE_CMD_VEL_REFUSED if self.link.stats.cmd_vel_refusal is not None else state

    def on_odometry(self, o: OdometrySample) -> None:
        """New odometry: remember the heading, send the control point to the agent (outside ``_io``: an agent
        beside this bridge may compute its command in this thread and hand it to :meth:`on_command`)."""
        with self._io:
            raw = None
            if not self._closed:
                self._expire(self._mono())
                raw = self._on_odometry(o)
        if raw is not None:
            self._send_pose(raw)

    def on_pose(self, p: PoseSample) -> None:
        """A map-frame pose (the fleet frame): re-anchor the odometry frame on it, at the latest odometry sample's
        pose (an odometry period's motion, at most, apart)."""
        with self._io, self._lock:
            if self._closed:
                return
            self._map_pose = (p.x, p.y, p.yaw)
            self._pose_rx = p.received_ns
            if self._odom_now is not None:
                self._placement = Placement.anchored(self._odom_now, self._map_pose)
                self.counters.poses_applied += 1

    def _pose_fresh(self, now: int) -> bool:
        """No pose source, or its last pose is at most ``pose_timeout_s`` old."""
        timeout = self.s.pose_timeout_s
        return timeout is None or (self._pose_rx is not None and (now - self._pose_rx) / NS <= timeout)

    def _on_odometry(self, o: OdometrySample) -> bytes | None:
        """The control point to send for ``o`` (``None``: none)."""
        with self._lock:
            self._odom_now = (o.x, o.y, o.yaw)
            if self._placement is None and self._map_pose is not None:
                self._placement = Placement.anchored(self._odom_now, self._map_pose)
                self.counters.poses_applied += 1
            placement = self._placement
        if placement is None:  # a pose source configured and no pose yet: the robot is nowhere
            with self._lock:
                self.counters.odom_received += 1
            return None
        x, y, heading = placement.to_fleet(o.x, o.y, o.yaw)
        px, py = x + self.s.L * math.cos(heading), y + self.s.L * math.sin(heading)
        in_range = abs(o.linear_x) <= MAX_SPEED_M_S and abs(o.angular_z) <= MAX_TURN_RAD_S
        wall_rx = self._wall() - (self._mono() - o.received_ns)
        with self._lock:
            self.counters.odom_received += 1
            self._odom_seq = codec.wrap_seq(self._odom_seq + 1)
            track = self.odometry
            if track.offer(self._odom_seq, o.stamp_ns, wall_rx, o.received_ns, px, py, in_range=in_range) is not (
                Verdict.ACCEPTED
            ):
                return None
            self._heading = heading
            self._pose_seq = codec.wrap_seq(self._pose_seq + 1)
            seq = self._pose_seq
            self.counters.poses_sent += 1
        raw = codec.encode(ControlPoint(self.s.robot, self.s.frame, self._wall(), seq, px, py, heading))
        with self._lock:
            self._pending.append((seq, o.received_ns, self._mono()))
        return raw

    @staticmethod
    def _fresh(track: PeerTrack, timeout_s: float, now: int) -> bool:
        return track.age_s(now) <= timeout_s

    def on_command(self, raw: bytes, rx_ns: int) -> None:
        """The agent's ``u``: to cmd_vel at once if odometry is fresh (else the watchdog keeps sending zero)."""
        with self._io:
            if not self._closed:
                self._on_command(raw, rx_ns)

    def _on_command(self, raw: bytes, rx_ns: int) -> None:
        try:
            m = codec.decode(raw, ControlVelocity)
            if m.robot != self.s.robot or m.frame != self.s.frame:
                raise CodecError(f"command for {m.robot!r} in frame {m.frame!r}")
        except CodecError:
            with self._lock:
                self.counters.commands_malformed += 1
            return
        in_range = m.state == codec.STATE_RUNNING or m.ux == m.uy == 0.0
        wall_rx = self._wall() - (self._mono() - rx_ns)
        with self._lock:
            track = self.commands
            if track.offer(m.seq, m.stamp_ns, wall_rx, rx_ns, m.ux, m.uy, in_range=in_range) is not Verdict.ACCEPTED:
                return
            if not self._fresh(track, self.s.command_timeout_s, rx_ns):
                return  # delayed beyond the timeout on its way: as stale as no command
            # odometry judged now, not at the command's receipt: a zero the watchdog sent meanwhile stays the last word
            now = max(rx_ns, self._mono())
            if not self._fresh(self.odometry, self.s.odom_timeout_s, now) or self._heading is None:
                return
            if not self._pose_fresh(now):
                return
            if self._held():
                self.counters.commands_held += 1
                return
            heading = self._heading
            pose = next((q for q in reversed(self._pending) if q[0] == m.pose_seq), None) if m.pose_seq else None
            late = self._loop_late(m, pose, now)
            self.counters.commands_late += late
            if late:
                self.state = self._refused_or(BRIDGE_AGENT_STALE)
        if late:
            self._send(0.0, 0.0, zero=True)  # the robot keeps its last command: the one before this must not stand
            return
        v, w = saturated_command(m.ux, m.uy, math.cos(heading), math.sin(heading), self.s.L, self.s.v_max, self.s.w_max)
        with self._lock:
            self._driving_rx = None if pose is None else pose[1]
        self._send(v, w, zero=False)
        if pose is not None:
            sample = LatencySample(*pose, rx_ns, self._mono())
            with self._lock:
                self.counters.latencies_measured += 1
                self.counters.latencies.append(sample)

    def _loop_late(self, m: ControlVelocity, pose: tuple[int, int, int] | None, now: int) -> bool:
        """A moving command whose odometry arrived more than ``loop_timeout_s`` ago on this bridge's clock, or that
        names odometry no longer remembered (:data:`PENDING_POSES` samples ago) or none at all. Neither clock of
        the agent nor its stamps enter: a command cannot be fresher than the position it was computed for."""
        if m.ux == m.uy == 0.0:
            return False
        return self._loop_older(None if pose is None else pose[1], now)

    def _loop_older(self, odom_rx: int | None, now: int) -> bool:
        """With ``loop_timeout_s``: odometry that arrived at ``odom_rx`` (ns; ``None``: unknown) is older than it."""
        timeout = self.s.loop_timeout_s
        return timeout is not None and (odom_rx is None or (now - odom_rx) / NS > timeout)

    def _expire(self, now: int) -> bool:
        """Zero the robot if the moving command it holds answers odometry that arrived more than ``loop_timeout_s``
        before ``now``: no newer command came in time, and a TurtleBot3 would drive on it (caller holds ``_io``)."""
        with self._lock:
            rx = self._driving_rx
            if rx is None or not self._loop_older(rx, now):
                return False
            self.counters.commands_late += 1
        self._send(0.0, 0.0, zero=True)
        with self._lock:
            self.state = self._refused_or(BRIDGE_AGENT_STALE)
        return True

    def _send(self, v: float, w: float, *, zero: bool) -> None:
        self.link.send_velocity(VelocityCommand(v, w, self._wall(), f"{self.s.robot}/base_footprint"))
        with self._lock:
            if zero:
                self._driving_rx = None
            self.counters.cmd_sent += 1
            self.counters.zero_sent += zero
            if not zero:
                self.state = BRIDGE_DRIVING
            self.state = self._refused_or(self.state)

    def tick(self) -> int:
        """The watchdog: send zero velocity if the command or the odometry is stale; returns the state."""
        with self._io:
            return self.state if self._closed else self._tick()

    def _tick(self) -> int:
        if self.held:
            return self._hold()
        now = self._mono()
        if self._expire(now):
            return self.state
        with self._lock:
            odom_ok = self._fresh(self.odometry, self.s.odom_timeout_s, now) and self._pose_fresh(now)
            cmd_ok = self._fresh(self.commands, self.s.command_timeout_s, now)
            started = self.odometry.last is not None
        if odom_ok and cmd_ok:
            with self._lock:
                self.state = self._refused_or(self.state)
                return self.state
        state = BRIDGE_ODOM_STALE if (started and not odom_ok) else BRIDGE_AGENT_STALE
        if not started:
            state = BRIDGE_STARTING
        self._send(0.0, 0.0, zero=True)
        with self._lock:
            self.state = self._refused_or(state)
            return self.state

    def stop(self) -> None:
        """Send zero velocity a last time and send nothing after (on shutdown, so final counts are exact)."""
        with self._io:
            if not self._closed:
                self._closed = True
                self._send(0.0, 0.0, zero=True)

    def latency_samples(self) -> list[LatencySample]:
        """The last :data:`LATENCY_SAMPLES` measured, oldest first."""
        with self._lock:
            return list(self.counters.latencies)

    def latencies(self, recent: bool = False) -> list[float]:
        """Odometry-in -> cmd_vel-out latencies (s), oldest first: the last :data:`LATENCY_WINDOW` if ``recent``,
        else the last :data:`LATENCY_SAMPLES`."""
        data = [x.total_s for x in self.latency_samples()]
        return data[-LATENCY_WINDOW:] if recent else data

    def latency_quantiles(self, recent: bool = True) -> tuple[float, float]:
        """(p50, p99) of :meth:`latencies` (s); NaN when none was measured."""
        data = self.latencies(recent)
        if not data:
            return math.nan, math.nan
        q = np.quantile(np.array(data), [0.5, 0.99])
        return float(q[0]), float(q[1])

    def snapshot(self) -> tuple[BridgeCounters, TrackCounters, TrackCounters, float | None, float | None]:
        """Copies of the counters, the commands' and the odometry's, and their clock offsets (s), at one instant."""
        with self._lock:
            c = replace(self.counters, latencies=deque())
            cmd, odo = self.commands, self.odometry
            return c, replace(cmd.counters), replace(odo.counters), cmd.offset_s, odo.offset_s

    def status(self, published: int) -> BridgeStatus:
        p50, p99 = self.latency_quantiles()
        c, cmd, odo, cmd_offset, odo_offset = self.snapshot()
        st = self.link.stats.snapshot()
        return BridgeStatus(
            robot=self.s.robot,
            stamp_ns=self._wall(),
            state=self.state,
            odom_received=c.odom_received,
            odom_malformed=st["odom_malformed"],
            commands_received=cmd.accepted,
            commands_malformed=c.commands_malformed,
            cmd_sent=c.cmd_sent,
            zero_sent=c.zero_sent,
            published=published,
            latency_p50=0.0 if math.isnan(p50) else p50,
            latency_p99=0.0 if math.isnan(p99) else p99,
            commands_out_of_order=cmd.out_of_order,
            commands_stamp_refused=cmd.stamp_out_of_window,
            commands_implausible=cmd.out_of_bounds + cmd.rate_limited,
            odom_stamp_refused=odo.stamp_out_of_window,
            late=cmd.late + odo.late + c.commands_late,
            odom_implausible=odo.out_of_bounds + odo.implausible_motion + odo.rate_limited,
            agent_offset_s=cmd_offset or 0.0,
            robot_offset_s=odo_offset or 0.0,
            latched=self._latched,
            operator_seq=self._operator_seq,
            pose_received=st.get("pose_received", 0),
            frames_refused=st.get("odom_wrong_frame", 0) + st.get("pose_wrong_frame", 0),
        )
