"""The network emulator: relays agents' relative-position messages to their neighbours and to robots near, with faults.

It subscribes to every ``FLEET/ROBOT/rel/out`` and, for each neighbour ``R`` of the sender ``S`` in the
formation graph, forwards the bytes untouched to ``FLEET/R/rel/in/S`` (see :mod:`agent.keys`). With the safety
filter on it also forwards them to every other robot ``R`` within the hearing range
(:meth:`agent.fleetfile.Fleet.hearing_range_m`) of ``S``, judged on the last position each robot's own message
gave (a robot not heard yet is nowhere, and gets nothing but its neighbours'). That range is the filter's
``sensing_range_m`` plus how far two robots can move within a staleness timeout, so the last message a receiver
gets from a robot leaving its range places that robot outside the sensing range (a receiver stops for a robot that
goes silent inside it). Each directed link ``S -> R``, neighbour
or not, has its own faults (the fleet file's ``network.default``, or a ``network.links`` entry):

- ``loss``: the probability a message is dropped;
- ``latency_s`` and ``jitter_s``: the delay, ``latency + uniform(-jitter, +jitter)``, at least zero;
- ``duplicate``: the probability a second copy follows (up to 20 ms later);
- ``reorder``: the probability a message is held back by :data:`REORDER_HOLD_S` more, so the next overtakes it.

Every link draws from its own generator seeded by ``(network.seed, sender index, receiver index)``, and draws
the same five numbers per message offered to it whatever happens to it, so the k-th message on a link meets the
same fate in every run (a link between robots that are not neighbours is offered the messages sent while they are
in range). The emulator counts, per link, what was offered, passed (copies included), dropped, delayed
(delivered later than it arrived), duplicated and reordered.
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agent import codec, keys
from agent.codec import NetworkStatus, RelativePosition
from agent.errors import CodecError
from agent.fleetfile import Fleet, LinkFault
from agent.transport import Publisher, Received, Transport

REORDER_HOLD_S = 0.1
DUPLICATE_SPREAD_S = 0.02


@dataclass
class LinkCounters:
    offered: int = 0
    passed: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0

    def add(self, other: LinkCounters) -> None:
        for k, v in vars(other).items():
            setattr(self, k, getattr(self, k) + v)


@dataclass
class _Link:
    sender: str
    receiver: str
    fault: LinkFault
    rng: np.random.Generator
    pub: Publisher
    neighbours: bool = True
    """The formation graph joins the two (always relayed); otherwise relayed while they are in range."""
    counters: LinkCounters = field(default_factory=LinkCounters)


@dataclass(frozen=True)
class Fate:
    """What happens to one message on one link: dropped, or delivered after ``delays`` seconds (one per copy)."""

    dropped: bool
    delays: tuple[float, ...]
    reordered: bool


def decide(fault: LinkFault, rng: np.random.Generator) -> Fate:
    """The fate of the next message on a link with ``fault`` (always five draws from ``rng``)."""
    r_loss, r_jit, r_reo, r_dup, r_dup_delay = rng.random(5)
    if r_loss < fault.loss:
        return Fate(True, (), False)
    delay = max(0.0, fault.latency_s + (2.0 * r_jit - 1.0) * fault.jitter_s)
    reordered = bool(r_reo < fault.reorder)
    if reordered:
        delay += REORDER_HOLD_S
    delays = [delay]
    if r_dup < fault.duplicate:
        delays.append(delay + DUPLICATE_SPREAD_S * float(r_dup_delay))
    return Fate(False, tuple(delays), reordered)


class NetworkEmulator:
    """The relay on one Zenoh session; delayed copies wait on a heap served by one thread."""

    def __init__(self, fleet: Fleet, transport: Transport, clock: Callable[[], float] = time.monotonic) -> None:
        net = fleet.spec.network
        self.fleet = fleet.name
        self._clock = clock
        self._links: dict[str, list[_Link]] = {}
        self.unknown_sender = 0
        overrides = {(o.from_, o.to): o for o in net.links}
        names = fleet.robot_names
        near = fleet.spec.safety.enabled
        self.relay_range_m = fleet.hearing_range_m() if near else 0.0
        """How near (m) a robot must be to be relayed another's messages: the range agents listening by region hear."""
        self._where: dict[str, tuple[float, float]] = {}
        """Each robot's control point (m) as its last decodable message of its own gave it."""
        for i, s in enumerate(names):
            out = []
            nbrs = set(fleet.neighbours_in_any_shape(s))  # a live reshape gives an agent these
            for j, r in enumerate(names):
                if r == s or not (near or r in nbrs):
                    continue
                given = overrides.get((s, r), net.default)
                rng = np.random.default_rng([net.seed, i, j])
                fault = LinkFault(**given.model_dump(include=set(LinkFault.model_fields)))
                pub = transport.publisher(keys.rel_in(fleet.name, r, s))
                out.append(_Link(s, r, fault, rng, pub, neighbours=r in nbrs))
            self._links[s] = out
        self._heap: list[tuple[float, int, _Link, bytes]] = []
        self._order = itertools.count()
        self._cv = threading.Condition()
        self._stop = False
        self._io = threading.Lock()
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="network-emulator", daemon=True)
        self._thread.start()
        self._status = transport.publisher(keys.network_status(fleet.name))
        transport.subscribe(keys.all_rel_out(fleet.name), self._on_message)

    def routed(self) -> bool:
        """Every neighbour link's output has a subscriber Zenoh knows of (so nothing passed is dropped for want of a
        route; a link between robots that are not neighbours has one too when its receiver filters)."""
        return all(link.pub.matching() for links in self._links.values() for link in links if link.neighbours)

    def _on_message(self, rx: Received) -> None:
        sender = keys.sender_of_rel_out(rx.key)
        links = self._links.get(sender or "")
        if links is None:
            with self._cv:
                self.unknown_sender += 1
            return
        assert sender is not None
        with self._io:
            if not self._closed:
                self._relay(sender, links, rx)

    def _in_range(self, sender: str, receiver: str) -> bool:
        a, b = self._where.get(sender), self._where.get(receiver)
        return a is not None and b is not None and math.hypot(a[0] - b[0], a[1] - b[1]) <= self.relay_range_m

    def _relay(self, sender: str, links: list[_Link], rx: Received) -> None:
        now = self._clock()
        at_once: list[_Link] = []
        try:
            m = codec.decode(rx.payload, RelativePosition)
        except CodecError:
            m = None  # the neighbours get it as it is, and count it
        with self._cv:
            if m is not None and m.sender == sender:
                self._where[sender] = (m.x, m.y)
            for link in links:
                if not link.neighbours and not self._in_range(sender, link.receiver):
                    continue
                fate = decide(link.fault, link.rng)
                c = link.counters
                c.offered += 1
                if fate.dropped:
                    c.dropped += 1
                    continue
                c.reordered += fate.reordered
                c.duplicated += len(fate.delays) - 1
                for d in fate.delays:
                    if d <= 0.0:
                        c.passed += 1
                        at_once.append(link)
                    else:
                        c.delayed += 1
                        heapq.heappush(self._heap, (now + d, next(self._order), link, rx.payload))
            self._cv.notify()
        for link in at_once:
            link.pub.put(rx.payload)

    def _serve(self) -> None:
        while True:
            with self._cv:
                while not self._stop and (not self._heap or self._heap[0][0] > self._clock()):
                    timeout = None if not self._heap else max(0.0, self._heap[0][0] - self._clock())
                    self._cv.wait(timeout)
                if self._stop:
                    return
                _, _, link, payload = heapq.heappop(self._heap)
                link.counters.passed += 1
            link.pub.put(payload)

    def flush(self, timeout_s: float = 2.0) -> None:
        """Relay nothing new, deliver what is still held (up to ``timeout_s``), then stop the delivery thread."""
        with self._io:
            self._closed = True
        end = self._clock() + timeout_s
        while self._clock() < end:
            with self._cv:
                if not self._heap:
                    break
            time.sleep(0.01)
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=1.0)

    def totals(self) -> LinkCounters:
        out = LinkCounters()
        with self._cv:
            for links in self._links.values():
                for link in links:
                    out.add(link.counters)
        return out

    def per_link(self) -> dict[str, dict[str, int]]:
        with self._cv:
            return {f"{ln.sender}->{ln.receiver}": vars(ln.counters).copy() for v in self._links.values() for ln in v}

    def publish_status(self) -> None:
        t = self.totals()
        self._status.put(
            codec.encode(
                NetworkStatus(time.time_ns(), t.offered, t.passed, t.dropped, t.delayed, t.duplicated, t.reordered)
            )
        )
