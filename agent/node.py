"""The agent process: one robot's controller, knowing only its own control point and its neighbours' messages.

What an agent knows is its :class:`LocalView`, cut from the fleet file at start: its own name, the names
of its configured neighbours with each edge's ``k`` and ``alpha``, the triplets it belongs to (as seen
from it), ``delta``, rates and timeouts. It never holds other robots' start poses, the rest of the graph,
or anyone's labels; at run time it hears only its own bridge (``FLEET/ROBOT/pose``) and its neighbours'
relative-position messages, and says only its command (``FLEET/ROBOT/u``), its own relative position
(``FLEET/ROBOT/rel/out``) and its status.

Every control period the agent evaluates :func:`agent.law.agent_velocity` on ``l_ij = p_i - p_j`` formed
from the freshest messages, unless an input is missing or stale (older than its timeout, by the sender's
stamp or by arrival, whichever is older): then it outputs zero until fresh data returns. A message that
does not decode, holds a non-finite number, names another sender or frame than expected is counted as
malformed and dropped; one not newer than the last from its sender (a duplicate or a reordered
straggler) is counted as out of order and dropped. A restarted sender is accepted at once: order is
judged by stamps, which keep increasing across restarts.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from agent import codec, keys
from agent.codec import (
    STATE_INVALID,
    STATE_NO_POSE,
    STATE_RUNNING,
    STATE_STALE,
    STATE_STARTING,
    STATE_STOPPED,
    AgentStatus,
    ControlPoint,
    ControlVelocity,
    RelativePosition,
)
from agent.errors import CodecError
from agent.fleetfile import Fleet
from agent.law import agent_velocity
from agent.process import cpu_seconds
from agent.runner import Periodic
from agent.transport import Callback, Received, Transport
from agent.types import FloatArray

NS = 1_000_000_000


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
    status_hz: float = 2.0
    neighbour_timeout_s: float = 0.5
    pose_timeout_s: float = 0.5
    emulated: bool = True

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
            neighbour_timeout_s=s.timeouts.neighbour_s,
            pose_timeout_s=s.timeouts.pose_s,
            emulated=s.network.emulated,
        )


@dataclass
class _Latest:
    x: float
    y: float
    stamp_ns: int
    received_ns: int
    seq: int


@dataclass
class AgentCounters:
    cycles: int = 0
    zero_cycles: int = 0
    received: int = 0
    malformed: int = 0
    out_of_order: int = 0
    state_cycles: dict[str, int] = field(default_factory=dict)


class AgentCore:
    """The agent's logic without I/O: take messages in, produce each period's command and outgoing message.

    Times are passed in (``mono_ns`` from ``time.monotonic_ns``, ``wall_ns`` from ``time.time_ns``) so the
    logic is testable. Thread-safe: messages arrive on Zenoh's threads while :meth:`step` runs on the timer.
    Every read and change of the inputs, counters, state and sequence numbers is under one lock; :meth:`step`
    takes its inputs in one hold and records its outcome in another, and evaluates the law (up to a
    millisecond) between them, on the immutable inputs it took, so that messages are not held up meanwhile.
    Read the counters with :meth:`snapshot` while others run; :attr:`counters`, :attr:`state` and
    :attr:`stale` are for a caller that is alone.
    """

    def __init__(self, view: LocalView) -> None:
        self.view = view
        self._lock = threading.Lock()
        self._pose: _Latest | None = None
        self._nbr: dict[str, _Latest | None] = dict.fromkeys(view.neighbours)
        self._index = {n: j for j, n in enumerate(view.neighbours)}
        self._k = np.array(view.k)
        self._alpha = np.array(view.alpha)
        self._tj = np.array([self._index[n] for n in view.tri_j], dtype=np.int64)
        self._tk = np.array([self._index[n] for n in view.tri_k], dtype=np.int64)
        self._gain = np.array(view.tri_gain)
        self._area = np.array(view.tri_area)
        self.counters = AgentCounters()
        self.state = STATE_STARTING
        self.stale: tuple[str, ...] = view.neighbours
        self._seq_u = 0
        self._seq_rel = 0
        self._last_rel_pose = -1

    def _accept(self, last: _Latest | None, stamp_ns: int) -> bool:
        if last is not None and stamp_ns <= last.stamp_ns:
            self.counters.out_of_order += 1
            return False
        return True

    def on_pose(self, raw: bytes, mono_ns: int) -> bool:
        """Take the own control point from the bridge; ``False`` if it was dropped."""
        with self._lock:
            try:
                m = codec.decode(raw, ControlPoint)
                if m.robot != self.view.robot or m.frame != self.view.frame:
                    raise CodecError(f"pose for {m.robot!r} in frame {m.frame!r}")
            except CodecError:
                self.counters.malformed += 1
                return False
            if not self._accept(self._pose, m.stamp_ns):
                return False
            self._pose = _Latest(m.x, m.y, m.stamp_ns, mono_ns, m.seq)
            self.counters.received += 1
            return True

    def on_neighbour(self, sender: str, raw: bytes, mono_ns: int) -> bool:
        """Take a relative position expected from ``sender`` (named by the key it came on)."""
        with self._lock:
            if sender not in self._nbr:
                self.counters.malformed += 1
                return False
            try:
                m = codec.decode(raw, RelativePosition)
                if m.sender != sender or m.reference != self.view.frame:
                    raise CodecError(f"message from {m.sender!r} in frame {m.reference!r} on {sender}'s key")
            except CodecError:
                self.counters.malformed += 1
                return False
            if not self._accept(self._nbr[sender], m.stamp_ns):
                return False
            self._nbr[sender] = _Latest(m.x, m.y, m.stamp_ns, mono_ns, m.seq)
            self.counters.received += 1
            return True

    @staticmethod
    def _age_s(d: _Latest, mono_ns: int, wall_ns: int) -> float:
        return max(mono_ns - d.received_ns, wall_ns - d.stamp_ns) / NS

    def step(self, mono_ns: int, wall_ns: int) -> tuple[ControlVelocity, RelativePosition | None]:
        """One control period: the command for the bridge, and the relative position for the neighbours.

        The relative position goes out only when the bridge has sent a new control point since the last one
        (its stamp is the measurement's, so a repeat would be a duplicate to the neighbours).
        """
        v = self.view
        with self._lock:
            pose = self._pose
            pose_fresh = pose is not None and self._age_s(pose, mono_ns, wall_ns) <= v.pose_timeout_s
            stale = tuple(
                n for n, d in self._nbr.items() if d is None or self._age_s(d, mono_ns, wall_ns) > v.neighbour_timeout_s
            )
            nbr = [self._nbr[n] for n in v.neighbours]
        ux = uy = 0.0
        if pose is None and all(d is None for d in nbr):
            state = STATE_STARTING
        elif not pose_fresh:
            state = STATE_NO_POSE
        elif stale:
            state = STATE_STALE
        else:
            assert pose is not None
            p_i = np.array([pose.x, pose.y])
            p_j = np.array([[d.x, d.y] for d in nbr if d is not None])
            u = self.law(p_i, p_j)
            if np.isfinite(u).all():
                state, ux, uy = STATE_RUNNING, float(u[0]), float(u[1])
            else:
                state = STATE_INVALID
        with self._lock:
            self.state, self.stale = state, stale
            c = self.counters
            c.cycles += 1
            c.zero_cycles += state != STATE_RUNNING
            name = codec.AGENT_STATES[state]
            c.state_cycles[name] = c.state_cycles.get(name, 0) + 1
            self._seq_u = codec.wrap_seq(self._seq_u + 1)
            seq_u = self._seq_u
            rel = None
            if pose is not None and pose_fresh and pose.seq != self._last_rel_pose:
                self._last_rel_pose = pose.seq
                self._seq_rel = codec.wrap_seq(self._seq_rel + 1)
                rel = RelativePosition(v.robot, v.frame, pose.stamp_ns, self._seq_rel, pose.x, pose.y)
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

    def law(self, p_i: FloatArray, p_j: FloatArray) -> FloatArray:
        """``u_i`` from the own control point ``p_i`` and the neighbours' ``p_j`` (rows in neighbour order)."""
        l_nbr = p_i[None, :] - p_j
        return agent_velocity(
            l_nbr, self._k, self._alpha, self.view.delta, l_nbr[self._tj], l_nbr[self._tk], self._gain, self._area
        )

    def stop_command(self, wall_ns: int) -> ControlVelocity:
        """The zero command sent once when the agent shuts down."""
        with self._lock:
            self._seq_u = codec.wrap_seq(self._seq_u + 1)
            seq = self._seq_u
        return ControlVelocity(self.view.robot, self.view.frame, wall_ns, seq, 0, STATE_STOPPED, 0.0, 0.0)

    def snapshot(self) -> tuple[AgentCounters, int, tuple[str, ...]]:
        """A consistent copy of the counters, the state and the stale neighbours, taken at one instant."""
        with self._lock:
            c = self.counters
            return replace(c, state_cycles=dict(c.state_cycles)), self.state, self.stale

    def status(self, wall_ns: int, published: int) -> AgentStatus:
        c, state, stale = self.snapshot()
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
        )


class AgentNode:
    """The agent process around an :class:`AgentCore`: subscriptions, the control timer, status, liveliness."""

    def __init__(self, view: LocalView, transport: Transport) -> None:
        self.view = view
        self.core = AgentCore(view)
        self.t = transport
        v = view
        self._pub_u = transport.publisher(keys.command(v.fleet, v.robot))
        self._pub_rel = transport.publisher(keys.rel_out(v.fleet, v.robot))
        self._pub_status = transport.publisher(keys.agent_status(v.fleet, v.robot))
        transport.subscribe(keys.pose(v.fleet, v.robot), self._on_pose)
        for n in v.neighbours:
            transport.subscribe(keys.neighbour_source(v.fleet, v.robot, n, v.emulated), self._on_nbr(n))
        transport.token(keys.agent_alive(v.fleet, v.robot))
        self.loop = Periodic(v.rate_hz)
        self.started = time.monotonic()

    def _on_pose(self, rx: Received) -> None:
        self.core.on_pose(rx.payload, rx.received_ns)

    def _on_nbr(self, sender: str) -> Callback:
        def cb(rx: Received) -> None:
            self.core.on_neighbour(sender, rx.payload, rx.received_ns)

        return cb

    def published_total(self) -> int:
        return sum(self.t.published().values())

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Run the control loop at ``rate_hz`` until ``stop`` is set (or ``duration_s`` passes); a zero command last."""
        status_every = max(1, round(self.view.rate_hz / self.view.status_hz))

        def tick(n: int) -> None:
            cmd, rel = self.core.step(time.monotonic_ns(), time.time_ns())
            if rel is not None:
                self._pub_rel.put(codec.encode(rel))
            self._pub_u.put(codec.encode(cmd))
            if n % status_every == 0:
                self._pub_status.put(codec.encode(self.core.status(time.time_ns(), self.published_total() + 1)))

        self.loop.run(tick, stop, duration_s)
        self._pub_u.put(codec.encode(self.core.stop_command(time.time_ns())))

    def close(self) -> None:
        """Nothing to release: what the agent declared goes with its session."""

    def report(self) -> dict[str, Any]:
        c, _, _ = self.core.snapshot()
        return {
            "role": "agent",
            "robot": self.view.robot,
            "published": self.t.published(),
            "received": self.t.received(),
            "counters": {
                "cycles": c.cycles,
                "zero_cycles": c.zero_cycles,
                "received": c.received,
                "malformed": c.malformed,
                "out_of_order": c.out_of_order,
                "state_cycles": c.state_cycles,
                "callback_errors": self.t.callback_errors,
            },
            "loop": self.loop.stats.as_dict(),
            "cpu_s": cpu_seconds(),
            "wall_s": time.monotonic() - self.started,
        }
