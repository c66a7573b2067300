"""The agent process: one robot's controller, knowing only its own control point and the messages it hears.

What an agent knows is its :class:`LocalView`, cut from the fleet file at start: its own name, the names
of its configured neighbours with each edge's ``k`` and ``alpha``, the triplets it belongs to (as seen
from it), ``delta``, rates and timeouts, its limits, and for the safety filter the names, speeds and
clearances of the fleet's other robots. It never holds other robots' start poses, the rest of the graph,
or anyone's labels; at run time it hears only its own bridge (``FLEET/ROBOT/pose``) and relative-position
messages (its neighbours', and with the safety filter on those of every robot of its fleet near it), and
says only its command (``FLEET/ROBOT/u``), its own relative position and velocity (``FLEET/ROBOT/rel/out``)
and its status.

As soon as its own control point arrives (``rates.agent_mode: arrival``, the default) the agent evaluates
:func:`agent.law.agent_velocity` (on Python floats: :func:`agent.law.agent_velocity_floats`, the same bits) on
``l_ij = p_i - p_j`` formed from the freshest messages as they stand, each
point predicted to the present (:func:`agent.predict.predicted_point`, by
its message's age as this agent measures it and the velocity the message carries; its own by its last
applied velocity), unless an input is missing or stale (older than its timeout): then it outputs zero until
fresh data returns; it then puts the command and its own relative position at once. A slow fallback tick
(:attr:`LocalView.tick_hz`) publishes the status and, when no control point came since the last tick, computes a
command anyway, so that a timeout is noticed and a zero said. With ``agent_mode: timer`` it computes every
``1 / rates.agent_hz`` s from whatever has arrived instead (the earlier design, kept for comparison). With the
safety filter on, the law's velocity then goes through
:func:`agent.safety.filter_agent` against every robot within ``safety.sensing_range_m`` (neighbours and
others), with the robot's box limits and each pair's clearance; the deadlock clocks are the core's state. A
robot last seen within sensing range whose data has gone stale stops the agent (``near_stale``: it cannot
tell where that robot is); one never heard is not in range. A filter that cannot meet every constraint stops
it too (``infeasible``). A message that does not decode, holds a non-finite number, names another
sender or frame than expected is counted as malformed and dropped; one from a sender that is no robot of the
fleet as an unknown sender (no track is made for it, so the tracks are at most the fleet's robots). Every other
message goes through its sender's :class:`agent.peers.PeerTrack` (the own control point has one, each other
robot heard one), which trusts
neither the sender's clock nor its claims: order by the sender's sequence number (a restart is recognised),
ages on this agent's monotonic clock with the sender's clock offset measured, stamps outside a window of
that offset refused, positions beyond the fleet's arena or moving faster than the sender's robot can
refused, and a rate limit per sender; each refusal is counted by kind (:class:`AgentCounters`).

Reshaping live (``triform fleet shape``): the formation carries a version, 0 for the fleet file's. An agent
computes in one version at a time and takes another only from the operator's key (``FLEET/_ops/shape``, also
asked of ``triform router --fleet`` once at start, so a late or restarted agent learns the current one), never
from a peer's claim: the shape must carry a higher version and pass the fleet file's own validation for the same
robots (:meth:`agent.fleetfile.Fleet.reshaped`, else counted as ``shape_refused``). It switches as soon as it
takes it: its neighbours, gains and triplets are the new formation's from the next step on, and every relative
position it sends carries its version. In a step, a neighbour whose last message carries another version is
treated as absent: no law evaluation uses it, the agent says zero (state ``stale``, the neighbour listed) and
counts the cycle as ``version_mismatch`` until that neighbour has switched too; every law evaluation is counted
under its version (``evaluations``). The safety filter keeps every robot near whatever version its message
carries: collision avoidance must not wait for agreement. Subscriptions follow the neighbours (with the filter off
they are added for a new shape's neighbours; with it on, one pattern hears every robot already).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from agent import codec, keys
from agent.clock import WallClock, wall_clock
from agent.codec import (
    STATE_INFEASIBLE,
    STATE_INVALID,
    STATE_NEAR_STALE,
    STATE_NO_POSE,
    STATE_RUNNING,
    STATE_STALE,
    STATE_STARTING,
    STATE_STOPPED,
    AgentStatus,
    ControlPoint,
    ControlVelocity,
    FormationShape,
    LeaderVelocity,
    RelativePosition,
)
from agent.defaults import MAX_COORD_M, MAX_SPEED_M_S, NS, PAPER_ROBOT
from agent.errors import CodecError, ConfigError
from agent.fleetfile import Fleet, formation_mapping
from agent.kinematics import driven_velocity_xy
from agent.latest import LatestSlot
from agent.law import agent_velocity_floats
from agent.peers import (
    MAX_COMMAND_M_S,
    PeerTrack,
    TrackCounters,
    TrackPolicy,
    Verdict,
    fleet_bound_m,
    point_speed_m_s,
)
from agent.predict import predicted_point
from agent.process import cpu_seconds
from agent.region import Cell, Region, RegionSpec, cell_of
from agent.runner import Periodic
from agent.safety import AgentFilterStep, SafetyParams, filter_agent
from agent.transport import Publisher, Received, Transport

HEADING_BOUND_RAD = math.pi + 1e-9
"""Largest |heading| (rad) of a plausible control point (the bridge sends it in (-pi, pi])."""
PEER_RATE_FACTOR = 5.0
"""A sender is rate limited at this many times the fastest it legitimately sends."""
TIMING_SLACK_M = 0.01
"""The agent keeps this much (m) beyond each clearance: agents step at different instants and a robot holds a
command for a period that stretches under load (a missed period at 0.22 m/s is 1 cm), which the filter's
discrete-time argument (every agent holding its velocity from one common instant) does not cover; a crossing pair
came 1.2 mm inside its clearance with no slack and at 2 mm it kept 0.9 mm, not enough under load."""
VELOCITY_SLACK_M_S = 0.05
"""A message's velocity may exceed its sender's fastest control-point speed by this much (m/s) and be plausible."""
LATCH_QUERY_S = 2.0
"""How long (s) a starting agent waits for ``triform router --fleet`` to tell it the current shape."""
TIMES_KEPT = 5000
"""Commands whose :class:`CommandTimes` an agent keeps for its report (the last ones; memory stays bounded)."""
INLINE_GAP_PERIODS = 0.25
"""A control point is stepped on in the thread that delivered it when that thread was idle at least this many
odometry periods before it (``1 / LocalView.peer_rate_hz``); a thread taking points back to back is draining a
backlog, and those points go to the computing thread's newest-only slot instead."""
NEAR_PUBLISHERS = 4
"""Cells' publishers an agent listening by region keeps declared (the ones it put on last): a robot on a cell's
edge goes back and forth between a few, and one crossing the arena does not pile them up."""

AgentMode = Literal["arrival", "timer"]


@dataclass(frozen=True)
class LocalView:
    """Everything one agent knows, taken from the fleet file (see the module docstring)."""

    fleet: str
    robot: str
    frame: str
    delta: float
    neighbours: tuple[str, ...]
    k: tuple[float, ...]
    alpha: tuple[float, ...]
    tri_j: tuple[str, ...]
    tri_k: tuple[str, ...]
    tri_gain: tuple[float, ...]
    tri_area: tuple[float, ...]
    rate_hz: float = 20.0
    """The control rate (Hz) in ``timer`` mode."""
    status_hz: float = 2.0
    mode: AgentMode = "arrival"
    """``arrival``: a command per own control point; ``timer``: a command every ``1 / rate_hz`` s."""
    neighbour_timeout_s: float = 0.5
    pose_timeout_s: float = 0.5
    clock_offset_s: float | None = None
    """Largest offset (s) between two robots' clocks (``timeouts.clock_offset_s``): another robot's message longer
    on its way than this counts as that much older against ``neighbour_timeout_s``; ``None``: no bound."""
    emulated: bool = True
    bound_m: float = MAX_COORD_M
    """Largest plausible |x|, |y| (m) of any control point (:func:`agent.peers.fleet_bound_m`)."""
    point_speed_m_s: float | None = None
    """Fastest (m/s) this robot's control point can move; ``None``: not checked."""
    peers: tuple[str, ...] = ()
    """Every other robot of the fleet (neighbours included): the only senders this agent keeps a track for."""
    peer_speed_m_s: tuple[float, ...] = ()
    """Fastest (m/s) each of ``peers``' control point can move (empty: not checked)."""
    peer_rate_hz: float = 20.0
    """Fastest (Hz) a sender legitimately sends (the odometry or the control rate)."""
    L: float = PAPER_ROBOT.L
    """Control point offset (m) ahead of the axle."""
    v_max: float | None = None
    """Forward speed limit (m/s): the tighter of the model's and the fleet's."""
    w_max: float | None = None
    """Turn rate limit (rad/s): the tighter of the model's and the fleet's."""
    safety: SafetyParams | None = None
    """The safety filter's settings; ``None``: off (the agent hears its neighbours only)."""
    clearance_m: tuple[float, ...] = ()
    """Clearance (m) this robot keeps from each of ``peers`` (:meth:`agent.fleetfile.Fleet.clearance`)."""
    latency_s: float = 0.0
    """Delay (s) of the others' messages allowed for beyond their measured age (``safety.latency_s``): each near
    robot's clearance grows by its speed times this."""
    region: RegionSpec | None = None
    """How it hears the robots near it by region (:mod:`agent.region`); ``None``: on one pattern (or not at all)."""

    @property
    def relative_keys(self) -> list[str]:
        """The keys this agent listens on for relative positions at all times (:func:`agent.keys.relative_sources`)."""
        return keys.relative_sources(
            self.fleet, self.robot, self.neighbours, self.emulated, self.safety is not None, self.region is not None
        )

    @classmethod
    def from_fleet(cls, fleet: Fleet, robot: str) -> LocalView:
        """The view of ``robot``: its edges and triplets, rotated so that it comes first."""
        f = fleet.formation
        names = fleet.robot_names
        i = fleet.index(robot)
        nbrs: list[str] = []
        ks: list[float] = []
        alphas: list[float] = []
        for (a, b), k, al in zip(f.edges.tolist(), f.edge_k.tolist(), f.edge_alpha.tolist(), strict=True):
            if i in (a, b):
                nbrs.append(names[b if a == i else a])
                ks.append(k)
                alphas.append(al)
        tj: list[str] = []
        tk: list[str] = []
        gains: list[float] = []
        areas: list[float] = []
        for t, z, g in zip(f.triplets.tolist(), f.tri_area.tolist(), f.tri_gain.tolist(), strict=True):
            if i in t:
                r = t.index(i)
                tj.append(names[t[(r + 1) % 3]])
                tk.append(names[t[(r + 2) % 3]])
                areas.append(z)
                gains.append(g)
        s = fleet.spec
        L = s.control.L
        peers = tuple(n for n in names if n != robot)
        v_max, w_max = fleet.limits(robot)
        return cls(
            fleet=fleet.name,
            robot=robot,
            frame=s.frame,
            delta=f.delta,
            neighbours=tuple(nbrs),
            k=tuple(ks),
            alpha=tuple(alphas),
            tri_j=tuple(tj),
            tri_k=tuple(tk),
            tri_gain=tuple(gains),
            tri_area=tuple(areas),
            rate_hz=s.rates.agent_hz,
            status_hz=s.rates.status_hz,
            mode=s.rates.agent_mode,
            neighbour_timeout_s=s.timeouts.neighbour_s,
            pose_timeout_s=s.timeouts.pose_s,
            clock_offset_s=s.timeouts.clock_offset_s,
            emulated=s.network.emulated,
            bound_m=fleet_bound_m(fleet),
            point_speed_m_s=point_speed_m_s(fleet.robot(robot).model, L),
            peers=peers,
            peer_speed_m_s=tuple(point_speed_m_s(fleet.robot(n).model, L) for n in peers),
            peer_rate_hz=max(s.rates.odom_hz, s.rates.agent_hz),
            L=L,
            v_max=v_max,
            w_max=w_max,
            safety=s.safety.params(fleet.formation.n_agents, unicycle=True) if s.safety.enabled else None,
            clearance_m=tuple(fleet.clearance(robot, n) for n in peers),
            latency_s=s.safety.latency_s,
            region=fleet.region(),
        )

    @property
    def tick_hz(self) -> float:
        """The fallback tick (Hz) in ``arrival`` mode: status at ``status_hz``, and at least twice per timeout so
        that a silent input is noticed within one and a half of its timeouts."""
        return max(self.status_hz, 2.0 / min(self.pose_timeout_s, self.neighbour_timeout_s))

    def policy(self, sender: str) -> TrackPolicy:
        """How this agent judges ``sender``'s messages (its own robot's control point, or another robot's)."""
        if sender == self.robot:
            speed, clock = self.point_speed_m_s, None
        else:
            speeds = dict(zip(self.peers, self.peer_speed_m_s, strict=False))
            speed, clock = speeds.get(sender), self.clock_offset_s
        return TrackPolicy(
            max_rate_hz=PEER_RATE_FACTOR * self.peer_rate_hz, bound=self.bound_m, v_max_m_s=speed, clock_bound_s=clock
        )


@dataclass
class AgentCounters:
    """What an agent did: commands computed, and every message taken in or dropped, by why."""

    cycles: int = 0
    zero_cycles: int = 0
    received: int = 0
    malformed: int = 0
    out_of_order: int = 0
    stamp_refused: int = 0
    late: int = 0
    out_of_bounds: int = 0
    implausible_motion: int = 0
    rate_limited: int = 0
    restarts: int = 0
    clock_jumps: int = 0
    backlog_holds: int = 0
    unknown_senders: int = 0
    filter_active: int = 0
    filter_infeasible: int = 0
    escapes: int = 0
    version_mismatch: int = 0
    """Cycles without a law evaluation because a neighbour's data was of another formation version."""
    reshapes: int = 0
    shape_refused: int = 0
    state_cycles: dict[str, int] = field(default_factory=dict)
    evaluations: dict[str, int] = field(default_factory=dict)
    """Law evaluations per formation version (every input of each of the one version)."""

    def add_track(self, t: TrackCounters) -> None:
        self.received += t.accepted
        self.out_of_order += t.out_of_order
        self.stamp_refused += t.stamp_out_of_window
        self.late += t.late
        self.out_of_bounds += t.out_of_bounds
        self.implausible_motion += t.implausible_motion
        self.rate_limited += t.rate_limited
        self.restarts += t.restarts
        self.clock_jumps += t.clock_jumps
        self.backlog_holds += t.backlog_holds


@dataclass(frozen=True)
class Arrival:
    """What one own control point led to: the command, the relative position for the others (``None`` when no
    new one), and ``time.monotonic_ns`` when the point had been decoded and judged (the step's instant) and when
    the law (and the filter) were done."""

    command: ControlVelocity
    rel: RelativePosition | None
    decoded_ns: int
    computed_ns: int


@dataclass(frozen=True)
class _Seen:
    """One other robot at a step's start: its last accepted message, that message's age (s), its velocity."""

    name: str
    x: float
    y: float
    vx: float
    vy: float
    age_s: float
    stale_age_s: float
    """The age held against the timeout (:meth:`agent.peers.PeerTrack.stale_age_s`)."""


@dataclass(frozen=True)
class _Shape:
    """The formation an agent computes in: its version and view, its triplets as indices into its neighbours, and
    each other robot's clearance (m)."""

    version: int
    view: LocalView
    tj: tuple[int, ...]
    tk: tuple[int, ...]
    clearance: dict[str, float]

    @classmethod
    def of(cls, version: int, view: LocalView) -> _Shape:
        index = {n: j for j, n in enumerate(view.neighbours)}
        return cls(
            version=version,
            view=view,
            tj=tuple(index[n] for n in view.tri_j),
            tk=tuple(index[n] for n in view.tri_k),
            clearance=dict(zip(view.peers, view.clearance_m, strict=False)),
        )


Reshape = Callable[[dict[str, Any]], LocalView]
"""Validate a formation (a formation file's mapping) for this agent's fleet and cut the robot's view of it;
:class:`agent.errors.ConfigError` when it is not one the fleet may take."""


class AgentCore:
    """The agent's logic without I/O: take messages in, produce each period's command and outgoing message.

    Times are passed in (``mono_ns`` from ``time.monotonic_ns``, ``wall_ns`` from the process's
    :func:`agent.clock.wall_clock`, both read on a message's receipt) so the logic is testable. Thread-safe:
    messages arrive on Zenoh's threads while :meth:`step` runs on another. Decoding is done outside the lock;
    every read and change of the tracks, counters, state and sequence numbers is under it; :meth:`step` takes
    its inputs in one hold and records its outcome in another, and evaluates the law and the filter (up to a
    millisecond) between them, on the immutable inputs it took, so that messages are not held up meanwhile.
    Read the counters with :meth:`snapshot` while others run.
    """

    def __init__(self, view: LocalView, reshape: Reshape | None = None) -> None:
        self.view = view
        """The view of the formation this agent computes in (:attr:`version`); the robot's own part stays."""
        self._reshape = reshape
        self._lock = threading.Lock()
        self._pose = PeerTrack(view.policy(view.robot))
        self._nbr = {n: PeerTrack(view.policy(n)) for n in view.neighbours}
        near = () if view.safety is None else tuple(n for n in view.peers if n not in self._nbr)
        self._peer = {**self._nbr, **{n: PeerTrack(view.policy(n)) for n in near}}
        """Every sender this agent keeps a track for: its neighbours (of every version it took), and with the
        filter on every other robot."""
        self._known = frozenset(view.peers) | frozenset(view.neighbours)
        lead_max = min(view.point_speed_m_s or MAX_SPEED_M_S, MAX_SPEED_M_S)
        self._leader = PeerTrack(replace(view.policy(keys.OPS), bound=lead_max, v_max_m_s=None))
        """The virtual leader's velocity (m/s, as the track's x and y) a moving formation follows."""
        self._shape = _Shape.of(0, view)
        self._vel: dict[str, tuple[object, float, float]] = {}
        self._ver: dict[str, tuple[object, int]] = {}
        """Each sender's last accepted message and the formation version it carried."""
        self._counters = AgentCounters()
        self.state = STATE_STARTING
        self.stale: tuple[str, ...] = view.neighbours
        self.near: tuple[str, ...] = ()
        self._seq_u = 0
        self._seq_rel = 0
        self._last_rel: object = None
        self._heading: float | None = None
        self._applied = (0.0, 0.0)
        """The control point's velocity (m/s) the last command makes the robot drive (after its bridge's clipping)."""
        self._stall_s = 0.0
        self._escape_left_s = 0.0
        self._last_step_ns: int | None = None

    @property
    def counters(self) -> AgentCounters:
        """:meth:`snapshot`'s counters."""
        return self.snapshot()[0]

    @property
    def version(self) -> int:
        """The formation version this agent computes in (0: the fleet file's formation)."""
        with self._lock:
            return self._shape.version

    def on_shape(self, raw: bytes) -> bool:
        """Take the operator's formation (:class:`~agent.codec.FormationShape`); ``True`` if this agent now computes
        in it. A version not above the current one is a repeat (ignored); one that does not decode is malformed;
        one whose formation is no valid shape of this fleet (:data:`Reshape`) is refused and counted."""
        try:
            m = codec.decode(raw, FormationShape)
        except CodecError:
            with self._lock:
                self._counters.malformed += 1
            return False
        with self._lock:
            if m.version <= self._shape.version:
                return False
        try:
            if self._reshape is None:
                raise ConfigError("operator shape", ["not a formation this agent can take"])
            view = self._reshape(formation_mapping(m.formation))
        except (ValueError, ConfigError):
            with self._lock:
                self._counters.shape_refused += 1
            return False
        with self._lock:
            if m.version <= self._shape.version:  # a newer one came meanwhile
                return False
            for n in view.neighbours:
                if n not in self._peer:
                    self._peer[n] = PeerTrack(view.policy(n))
            self._nbr = {n: self._peer[n] for n in view.neighbours}
            self._shape = _Shape.of(m.version, view)
            self.view = view
            self._counters.reshapes += 1
        return True

    def on_pose(self, raw: bytes, mono_ns: int, wall_ns: int) -> bool:
        """Take the own control point from the bridge, received at ``mono_ns``/``wall_ns``; ``False`` if dropped."""
        try:
            m = codec.decode(raw, ControlPoint)
            if m.robot != self.view.robot or m.frame != self.view.frame:
                raise CodecError(f"pose for {m.robot!r} in frame {m.frame!r}")
        except CodecError:
            with self._lock:
                self._counters.malformed += 1
            return False
        in_range = abs(m.heading) <= HEADING_BOUND_RAD
        with self._lock:
            verdict = self._pose.offer(m.seq, m.stamp_ns, wall_ns, mono_ns, m.x, m.y, in_range=in_range)
            if verdict is Verdict.ACCEPTED:
                self._heading = m.heading
        return verdict is Verdict.ACCEPTED

    def on_arrival(self, raw: bytes, mono_ns: int, wall_ns: int, clock: Callable[[], int]) -> Arrival | None:
        """The own control point received at ``mono_ns``/``wall_ns`` and, if accepted, the step it makes at once:
        ``None`` if dropped. ``clock`` (``time.monotonic_ns``) dates the step after the decoding, and its end."""
        if not self.on_pose(raw, mono_ns, wall_ns):
            return None
        now = clock()
        cmd, rel = self.step(now, wall_ns + (now - mono_ns))
        return Arrival(cmd, rel, now, clock())

    def on_neighbour(self, sender: str, raw: bytes, mono_ns: int, wall_ns: int) -> bool:
        """Take a relative position from ``sender`` (named by the key it came on): a neighbour, or with the
        safety filter on any robot of the fleet. Its own, heard back on a pattern, is ignored uncounted."""
        if sender == self.view.robot:
            return False
        track = self._peer.get(sender)
        if track is None and sender not in self._known:
            with self._lock:
                self._counters.unknown_senders += 1
            return False
        try:
            if track is None:
                raise CodecError(f"{sender} is not a neighbour")
            m = codec.decode(raw, RelativePosition)
            if m.sender != sender or m.reference != self.view.frame:
                raise CodecError(f"message from {m.sender!r} in frame {m.reference!r} on {sender}'s key")
        except CodecError:
            with self._lock:
                self._counters.malformed += 1
            return False
        speed = track.policy.v_max_m_s
        in_range = speed is None or math.hypot(m.vx, m.vy) <= speed + VELOCITY_SLACK_M_S
        with self._lock:
            verdict = track.offer(
                m.seq, m.stamp_ns, wall_ns, mono_ns, m.x, m.y, in_range=in_range,
                others_late=lambda: any(t is not track and t.refusing_late(mono_ns) for t in self._peer.values()),
            )  # fmt: skip
            if verdict is Verdict.ACCEPTED:
                self._vel[sender] = (track.last, m.vx, m.vy)
                self._ver[sender] = (track.last, m.version)
        return verdict is Verdict.ACCEPTED

    def on_leader(self, raw: bytes, mono_ns: int, wall_ns: int) -> bool:
        """Take the virtual leader's velocity (``triform fleet move``); ``False`` if dropped. A velocity faster than
        this robot's control point can move is out of bounds."""
        try:
            m = codec.decode(raw, LeaderVelocity)
            if m.frame != self.view.frame:
                raise CodecError(f"leader velocity in frame {m.frame!r}")
        except CodecError:
            with self._lock:
                self._counters.malformed += 1
            return False
        with self._lock:
            verdict = self._leader.offer(m.seq, m.stamp_ns, wall_ns, mono_ns, m.vx, m.vy)
        return verdict is Verdict.ACCEPTED

    def _leader_velocity(self, mono_ns: int) -> tuple[float, float]:
        """The leader's velocity (m/s) to add at ``mono_ns``: its last, while fresh; else nothing (the formation
        stops moving but keeps forming). Called under the lock."""
        last = self._leader.last
        if last is None or self._leader.age_s(mono_ns) > self.view.neighbour_timeout_s:
            return 0.0, 0.0
        return last.x, last.y

    def _seen(self, name: str, track: PeerTrack, mono_ns: int) -> _Seen | None:
        last = track.last
        if last is None:
            return None
        vel = self._vel.get(name)
        vx, vy = (vel[1], vel[2]) if vel is not None and vel[0] is last else (0.0, 0.0)
        return _Seen(name, last.x, last.y, vx, vy, track.age_s(mono_ns), track.stale_age_s(mono_ns))

    def step(self, mono_ns: int, wall_ns: int) -> tuple[ControlVelocity, RelativePosition | None]:
        """One command for the bridge, and the relative position for the others.

        The relative position goes out only when a new control point has been accepted since the last one (a
        repeat would tell the others nothing new). It is that point predicted to this step by the velocity the
        robot has been driving, stamped with this step's time: so the time between the measurement and the step,
        which this agent measures on its own clock, is not left for the receivers to mistake for clock offset.
        """
        with self._lock:
            shape = self._shape
            v = shape.view
            timeout = v.neighbour_timeout_s
            pose = self._pose.last
            pose_age = self._pose.age_s(mono_ns)
            pose_fresh = pose is not None and pose_age <= v.pose_timeout_s
            stale = tuple(n for n, t in self._nbr.items() if t.stale_age_s(mono_ns) > timeout)
            seen = {n: self._seen(n, t, mono_ns) for n, t in self._peer.items()}
            other = tuple(n for n, t in self._nbr.items() if n not in stale and self._version_of(n, t) != shape.version)
            heading, applied = self._heading, self._applied
            lead = self._leader_velocity(mono_ns)
            clocks = (self._stall_s, self._escape_left_s)
            h = 1.0 / v.rate_hz if self._last_step_ns is None else (mono_ns - self._last_step_ns) / NS
        h = min(max(h, 0.0), 1.0)
        here = None if pose is None else predicted_point(pose.x, pose.y, *applied, pose_age, v.pose_timeout_s)
        ux = uy = 0.0
        near: tuple[str, ...] = ()
        outcome = None
        evaluated = False
        nbr = [seen[n] for n in v.neighbours]
        if pose is None and all(d is None for d in nbr):
            state = STATE_STARTING
        elif not pose_fresh:
            state = STATE_NO_POSE
        elif stale or other:  # a neighbour of another version is absent until it computes in this one
            state, stale = STATE_STALE, stale + other
        else:
            assert here is not None
            pts = {n: predicted_point(d.x, d.y, d.vx, d.vy, d.age_s, timeout) for n, d in seen.items() if d}
            u = self.law(here, [pts[n] for n in v.neighbours], shape)
            u = (u[0] + lead[0], u[1] + lead[1])
            evaluated = True
            if not (math.isfinite(u[0]) and math.isfinite(u[1]) and max(abs(u[0]), abs(u[1])) <= MAX_COMMAND_M_S):
                state = STATE_INVALID
            elif v.safety is None:
                state, (ux, uy) = STATE_RUNNING, u
            else:
                r2 = v.safety.sensing_range_m**2
                hx, hy = here
                near = tuple(n for n, (qx, qy) in pts.items() if (hx - qx) ** 2 + (hy - qy) ** 2 <= r2)
                silent = tuple(n for n in near if (d := seen[n]) is not None and d.stale_age_s > timeout)
                if silent:
                    state, stale = STATE_NEAR_STALE, silent
                else:
                    speeds = [math.hypot(d.vx, d.vy) if (d := seen[n]) is not None else 0.0 for n in near]
                    late = [max(0.0, d.stale_age_s - d.age_s) if (d := seen[n]) is not None else 0.0 for n in near]
                    outcome = self._filter(
                        u, here, [pts[n] for n in near], near, speeds, late, heading, clocks, h, shape
                    )
                    state = STATE_INFEASIBLE if outcome.status.infeasible else STATE_RUNNING
                    if state == STATE_RUNNING:
                        ux, uy = (float(x) for x in outcome.u) if outcome.blocked else u
        vel = self._applied_velocity(ux, uy, heading)
        with self._lock:
            self.state, self.stale, self.near = state, stale, near
            self._last_step_ns = mono_ns
            self._applied = vel
            c = self._counters
            c.cycles += 1
            c.zero_cycles += state != STATE_RUNNING
            name = codec.AGENT_STATES[state]
            c.state_cycles[name] = c.state_cycles.get(name, 0) + 1
            c.version_mismatch += bool(other) and state == STATE_STALE
            if evaluated:
                c.evaluations[str(shape.version)] = c.evaluations.get(str(shape.version), 0) + 1
            if outcome is None:
                self._stall_s = self._escape_left_s = 0.0
            else:
                self._stall_s, self._escape_left_s = outcome.stall_s, outcome.escape_left_s
                c.filter_active += outcome.blocked
                c.filter_infeasible += outcome.status.infeasible
                c.escapes += outcome.started
            self._seq_u = codec.wrap_seq(self._seq_u + 1)
            seq_u = self._seq_u
            rel = None
            if here is not None and pose_fresh and pose is not self._last_rel:
                self._last_rel = pose
                self._seq_rel = codec.wrap_seq(self._seq_rel + 1)
                rel = RelativePosition(v.robot, v.frame, wall_ns, self._seq_rel, *here, *vel, shape.version)
        cmd = ControlVelocity(
            robot=v.robot,
            frame=v.frame,
            stamp_ns=wall_ns,
            seq=seq_u,
            pose_seq=pose.seq if pose is not None and pose_fresh else 0,
            state=state,
            ux=ux,
            uy=uy,
        )
        return cmd, rel

    def _filter(
        self,
        u: tuple[float, float],
        p_i: tuple[float, float],
        p_near: list[tuple[float, float]],
        near: tuple[str, ...],
        speeds: list[float],
        late_s: list[float],
        heading: float | None,
        clocks: tuple[float, float],
        h: float,
        shape: _Shape,
    ) -> AgentFilterStep:
        """The safety filter on the law's ``u`` against the robots ``near`` at ``p_near``, whatever version their
        data carries (collision avoidance must not wait for agreement), moving at ``speeds`` (m/s, as they last
        said): a delay that no clock shows (``latency_s``) leaves each where it was that much earlier, and so does
        the delay beyond the fleet's clock bound that its last message shows (``late_s``, s: what the prediction by
        receipt leaves out), so its clearance grows by the distance it covers in that time."""
        v = shape.view
        assert v.safety is not None
        rel = [(p_i[0] - qx, p_i[1] - qy) for qx, qy in p_near]
        clearance = [
            shape.clearance[n] + TIMING_SLACK_M + (v.latency_s + d) * s
            for n, s, d in zip(near, speeds, late_s, strict=True)
        ]
        lateral = None if v.w_max is None else v.L * v.w_max
        u_nom = self._driven(*u, heading)  # the velocity the robot will drive: the law's, clipped by the bridge
        return filter_agent(
            u_nom, rel, clearance, v.safety, *clocks, h, heading=heading, v_max=v.v_max,
            lateral_max=lateral,
        )  # fmt: skip

    def _driven(self, ux: float, uy: float, heading: float | None) -> tuple[float, float]:
        """The control point's velocity (m/s) the command ``(ux, uy)`` drives: the bridge's clipping (eq. 4) and
        the unicycle's motion (eq. 3) on Python floats."""
        if heading is None:
            return ux, uy
        v = self.view
        v_max, w_max = math.inf if v.v_max is None else v.v_max, math.inf if v.w_max is None else v.w_max
        return driven_velocity_xy(ux, uy, math.cos(heading), math.sin(heading), v.L, v_max, w_max)

    def _applied_velocity(self, ux: float, uy: float, heading: float | None) -> tuple[float, float]:
        """The control point's velocity (m/s) the command ``(ux, uy)`` drives, the bridge's clipping included."""
        if heading is None or ux == uy == 0.0:
            return ux, uy
        return self._driven(ux, uy, heading)

    def law(
        self, p_i: tuple[float, float], p_j: Sequence[tuple[float, float]], shape: _Shape | None = None
    ) -> tuple[float, float]:
        """``u_i`` (m/s) from the own control point ``p_i`` and the neighbours' ``p_j`` (in neighbour order) in
        ``shape`` (default: the current one): :func:`agent.law.agent_velocity_floats`, its bits."""
        s = self._shape if shape is None else shape
        w = s.view
        x, y = p_i
        l_nbr = [(x - qx, y - qy) for qx, qy in p_j]
        return agent_velocity_floats(l_nbr, w.k, w.alpha, w.delta, s.tj, s.tk, w.tri_gain, w.tri_area)

    def _version_of(self, name: str, track: PeerTrack) -> int | None:
        """The version ``name``'s last accepted message carried (``None``: none yet). Called under the lock."""
        ver = self._ver.get(name)
        return ver[1] if ver is not None and ver[0] is track.last else None

    def stop_command(self, wall_ns: int) -> ControlVelocity:
        """The zero command sent once when the agent shuts down."""
        with self._lock:
            self._seq_u = codec.wrap_seq(self._seq_u + 1)
            seq = self._seq_u
        return ControlVelocity(self.view.robot, self.view.frame, wall_ns, seq, 0, STATE_STOPPED, 0.0, 0.0)

    def _tracks(self) -> dict[str, PeerTrack]:
        return {self.view.robot: self._pose, **self._peer}

    def snapshot(self) -> tuple[AgentCounters, int, tuple[str, ...]]:
        """A consistent copy of the counters, the state and the stale neighbours, taken at one instant."""
        with self._lock:
            c = replace(
                self._counters,
                state_cycles=dict(self._counters.state_cycles),
                evaluations=dict(self._counters.evaluations),
            )
            for t in (*self._tracks().values(), self._leader):
                c.add_track(t.counters)
            return c, self.state, self.stale

    def peers(self) -> dict[str, dict[str, Any]]:
        """Per sender (this robot's bridge under the robot's own name, then each other robot with a track): its
        counters and measured clock offset (s, ``None`` before its first message)."""
        with self._lock:
            return {n: {**vars(t.counters), "offset_s": t.offset_s} for n, t in self._tracks().items()}

    def status(self, wall_ns: int, published: int) -> AgentStatus:
        c, state, stale = self.snapshot()
        with self._lock:
            near = self.near
        offsets = {n: p["offset_s"] for n, p in self.peers().items() if p["offset_s"] is not None}
        return AgentStatus(
            robot=self.view.robot,
            stamp_ns=wall_ns,
            state=state,
            stale_neighbours=stale,
            cycles=c.cycles,
            zero_cycles=c.zero_cycles,
            received=c.received,
            malformed=c.malformed,
            out_of_order=c.out_of_order,
            published=published,
            stamp_refused=c.stamp_refused,
            late=c.late,
            out_of_bounds=c.out_of_bounds,
            implausible_motion=c.implausible_motion,
            rate_limited=c.rate_limited,
            restarts=c.restarts,
            clock_jumps=c.clock_jumps,
            offset_peers=tuple(offsets),
            offset_s=tuple(offsets.values()),
            filter_active=c.filter_active,
            filter_infeasible=c.filter_infeasible,
            escapes=c.escapes,
            unknown_senders=c.unknown_senders,
            near=near,
            version=self.version,
            version_mismatch=c.version_mismatch,
            shape_refused=c.shape_refused,
        )


@dataclass(frozen=True)
class CommandTimes:
    """When (``time.monotonic_ns``) one command went through the agent, for the time of each stage.

    ``received_ns``: the control point it answers reached the session's callback; ``decode_start_ns`` and
    ``decoded_ns``: its decoding and judging (in the session's callback);
    ``step_ns``: the step began (as soon as the computing thread takes it on arrival, at the next tick in timer
    mode); ``computed_ns``: the law
    and the filter were done; ``encoded_ns``; ``sent_ns``: the command was put on the session.
    """

    pose_seq: int
    received_ns: int
    decode_start_ns: int
    decoded_ns: int
    step_ns: int
    computed_ns: int
    encoded_ns: int
    sent_ns: int


_Times = tuple[int, int, int, int, int]
"""A command's ``received_ns`` to ``computed_ns`` (:class:`CommandTimes`)."""


class AgentNode:
    """The agent process around an :class:`AgentCore`: subscriptions, commands, status, liveliness.

    In ``arrival`` mode the thread that delivers the own control point takes it in (decoded and judged there, so
    every message is counted, however fast they come) and, if it was accepted, steps and puts the command, then
    the relative position, at once in that thread: the session's callback, or with the bridge beside it on one
    session the bridge's own odometry thread (a handoff, :meth:`Transport.subscribe`), so that from odometry to
    cmd_vel no thread waits for another. A thread that took its previous point less than
    :data:`INLINE_GAP_PERIODS` periods before is draining a backlog: it leaves the point's times in a
    :class:`LatestSlot` (newest only: a step for a point already superseded would only add age), which the
    thread that runs :meth:`run` takes and steps on. That thread also waits the fallback tick
    (:attr:`LocalView.tick_hz`), publishes the status and steps when no control point came since the last tick.
    One lock holds each step with its puts, so commands leave in the order of their sequence numbers and none
    after the last zero. In ``timer`` mode the callback takes the control point in and a step runs every
    ``1 / rate_hz`` s.
    """

    def __init__(
        self,
        view: LocalView,
        transport: Transport,
        wall_ns: WallClock | None = None,
        reshape: Reshape | None = None,
        latch_timeout_s: float = LATCH_QUERY_S,
    ) -> None:
        self.view = view
        self.core = AgentCore(view, reshape)
        self.t = transport
        self.wall_ns = wall_clock(view.robot) if wall_ns is None else wall_ns
        v = view
        self._pub_u = transport.publisher(keys.command(v.fleet, v.robot))
        self._pub_rel = transport.publisher(keys.rel_out(v.fleet, v.robot))
        self._pub_status = transport.publisher(keys.agent_status(v.fleet, v.robot))
        self._slot: LatestSlot[tuple[int, int, int, int]] = LatestSlot()
        """Arrival mode: (received_ns, decode start, decoded, wall_ns at receipt) of the newest accepted point."""
        self._last_pose: tuple[int, int, int] | None = None
        """Timer mode: (received_ns, decode start, decoded) of the last control point taken in."""
        self._times: deque[CommandTimes] = deque(maxlen=TIMES_KEPT)
        self._times_lock = threading.Lock()
        self.on_arrival = self.on_tick = self.inline = 0
        """Commands computed on a control point's arrival (``inline`` of them in the thread that delivered it), and
        by the fallback tick (or the timer)."""
        self._step_lock = threading.Lock()
        self._running = False
        """Set when :meth:`run` starts: no step before (the node may still be asking for the current shape)."""
        self._pose_done_ns = 0
        """When (monotonic ns) the last control point's delivery ended."""
        self._inline_gap_ns = round(INLINE_GAP_PERIODS * NS / v.peer_rate_hz)
        transport.subscribe(keys.pose(v.fleet, v.robot), self._on_pose, handoff=True)  # from a bridge beside it
        transport.subscribe(keys.leader(v.fleet), self._on_leader)
        self._sources: set[str] = set()
        self._sources_lock = threading.Lock()
        self._follow_sources(v)
        self._region = None if v.region is None else Region(v.region)
        self._near_subs: dict[Cell, object] = {}
        self._near_pubs: dict[Cell, Publisher] = {}
        """The cells' publishers this agent put on last, the most recent last (at most :data:`NEAR_PUBLISHERS`)."""
        self.region_moves = 0
        transport.subscribe(keys.shape(v.fleet), self._on_shape)
        for rx in transport.query(keys.shape(v.fleet), latch_timeout_s):  # the current shape, if one was set
            self._on_shape(rx)
        transport.token(keys.agent_alive(v.fleet, v.robot))
        self.loop = Periodic(v.rate_hz if v.mode == "timer" else v.tick_hz)
        self.started = time.monotonic()

    def _on_pose(self, rx: Received) -> None:
        start = time.monotonic_ns()
        try:
            wall = self.wall_ns()
            if not self.core.on_pose(rx.payload, rx.received_ns, wall):
                return
            decoded = time.monotonic_ns()
            if self.view.mode != "arrival":
                self._last_pose = (rx.received_ns, start, decoded)
            elif (
                self._running
                and start - self._pose_done_ns >= self._inline_gap_ns
                and self._step_lock.acquire(blocking=False)
            ):
                try:
                    if not self._slot.closed:
                        self._arrive_locked((rx.received_ns, start, decoded, wall))
                        self.inline += 1
                finally:
                    self._step_lock.release()
            else:
                self._slot.put((rx.received_ns, start, decoded, wall))
        finally:
            self._pose_done_ns = time.monotonic_ns()

    def _follow_sources(self, view: LocalView) -> None:
        """Listen for the relative positions ``view`` needs (kept from earlier shapes too: a subscription more is
        harmless, one missing would leave a neighbour stale)."""
        wanted = view.relative_keys
        with self._sources_lock:
            new = [k for k in wanted if k not in self._sources]
            self._sources.update(new)
        for key in new:
            self.t.subscribe(key, self._on_relative)

    def _on_shape(self, rx: Received) -> None:
        if self.core.on_shape(rx.payload):
            self._follow_sources(self.core.view)

    def _on_leader(self, rx: Received) -> None:
        self.core.on_leader(rx.payload, rx.received_ns, self.wall_ns())

    def _on_relative(self, rx: Received) -> None:
        sender = keys.sender_of_relative(rx.key) or ""
        self.core.on_neighbour(sender, rx.payload, rx.received_ns, self.wall_ns())

    def _on_near(self, rx: Received) -> None:
        sender = keys.sender_of_relative(rx.key) or ""
        if sender in self.core.view.neighbours:
            return  # heard on its own key already (the same message)
        self.core.on_neighbour(sender, rx.payload, rx.received_ns, self.wall_ns())

    def _put_near(self, x: float, y: float, raw: bytes) -> None:
        """Put the relative position under its cell too, and follow the cells near this robot (by region)."""
        assert self._region is not None
        v, spec = self.view, self._region.spec
        cell = cell_of(x, y, spec.cell_m)
        pub = self._near_pubs.pop(cell, None) or self.t.publisher(keys.rel_near(v.fleet, v.robot, cell))
        self._near_pubs[cell] = pub
        if len(self._near_pubs) > NEAR_PUBLISHERS:
            self.t.release(self._near_pubs.pop(next(iter(self._near_pubs))))
        pub.put(raw)
        changed = self._region.follow(x, y)
        if changed is None:
            return
        added, dropped = changed
        self.region_moves += 1
        for c in sorted(added):
            self._near_subs[c] = self.t.subscribe(keys.near_cell(v.fleet, c), self._on_near)
        for c in dropped:
            self.t.unsubscribe(self._near_subs.pop(c))

    def published_total(self) -> int:
        return sum(self.t.published().values())

    def _put(
        self, cmd: ControlVelocity, rel: RelativePosition | None, times: tuple[int, int, int, int, int] | None
    ) -> None:
        """Put the command (first: it is what the latency is about) and the relative position; note the times
        (``received_ns`` to ``computed_ns``) of a command that answers the control point they are of."""
        raw = codec.encode(cmd)
        encoded = time.monotonic_ns()
        self._pub_u.put(raw)
        sent = time.monotonic_ns()
        if rel is not None:
            raw_rel = codec.encode(rel)
            self._pub_rel.put(raw_rel)
            if self._region is not None:
                self._put_near(rel.x, rel.y, raw_rel)
        if times is not None and cmd.pose_seq:
            with self._times_lock:
                self._times.append(CommandTimes(cmd.pose_seq, *times, encoded, sent))

    def _arrive(self, item: tuple[int, int, int, int]) -> None:
        with self._step_lock:
            if not self._slot.closed:
                self._arrive_locked(item)

    def _arrive_locked(self, item: tuple[int, int, int, int]) -> None:
        received, start, decoded, wall_rx = item
        now = time.monotonic_ns()
        cmd, rel = self.core.step(now, wall_rx + (now - received))
        self.on_arrival += 1
        self._put(cmd, rel, (received, start, decoded, now, time.monotonic_ns()))

    def _wait_arriving(self, stop: threading.Event) -> Callable[[float], None]:
        """The fallback tick's wait: compute on every control point that arrives meanwhile."""

        def wait(s: float) -> None:
            end = time.monotonic() + s
            while not stop.is_set() and (left := end - time.monotonic()) > 0.0:
                item = self._slot.take(left)
                if item is not None:
                    self._arrive(item)

        return wait

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Run until ``stop`` is set (or ``duration_s`` passes); a zero command last."""
        v = self.view
        timer = v.mode == "timer"
        status_every = max(1, round((v.rate_hz if timer else v.tick_hz) / v.status_hz))
        last = [0]
        self._running = True

        def tick(n: int) -> None:
            with self._step_lock:
                if timer or self.on_arrival == last[0]:
                    step = time.monotonic_ns()
                    cmd, rel = self.core.step(step, self.wall_ns())
                    self.on_tick += 1
                    pose, times = self._last_pose, None
                    if timer and pose is not None:
                        times = (*pose, step, time.monotonic_ns())
                    self._put(cmd, rel, times)
                last[0] = self.on_arrival
            if n % status_every == 0:
                self._pub_status.put(codec.encode(self.core.status(self.wall_ns(), self.published_total() + 1)))

        self.loop.run(tick, stop, duration_s, wait=None if timer else self._wait_arriving(stop))
        with self._step_lock:
            self._slot.close()
            self._pub_u.put(codec.encode(self.core.stop_command(self.wall_ns())))

    def close(self) -> None:
        """Nothing to release: what the agent declared goes with its session."""

    def command_times(self) -> list[CommandTimes]:
        """The last :data:`TIMES_KEPT` commands' :class:`CommandTimes`, oldest first."""
        with self._times_lock:
            return list(self._times)

    def report(self) -> dict[str, Any]:
        c, _, _ = self.core.snapshot()
        times = self.command_times()
        return {
            "role": "agent",
            "robot": self.view.robot,
            "session": self.t.zid,
            "mode": self.view.mode,
            "version": self.core.version,
            "published": self.t.published(),
            "received": self.t.received(),
            "counters": {**vars(c), "callback_errors": self.t.callback_errors},
            "commands": {
                "on_arrival": self.on_arrival,
                "inline": self.inline,
                "on_tick": self.on_tick,
                "superseded": self._slot.superseded,
            },
            "times_ns": {f: [getattr(x, f) for x in times] for f in CommandTimes.__dataclass_fields__},
            "peers": self.core.peers(),
            "loop": self.loop.stats.as_dict(),
            "region": None if self._region is None else {"cells": len(self._region.cells), "moves": self.region_moves},
            "cpu_s": cpu_seconds(),
            "wall_s": time.monotonic() - self.started,
        }
