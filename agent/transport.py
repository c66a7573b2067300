"""A Zenoh session as a context manager, with the small publish/subscribe interface every process uses.

An agent, a bridge or a simulated robot only ever calls :meth:`Transport.publisher`,
:meth:`Transport.subscribe` and the liveliness helpers with keys from :mod:`agent.keys`; whether the other
end is a simulated fleet or a real TurtleBot3 behind zenoh-bridge-ros2dds is invisible at this level.

Every publisher counts what it put, per key, so that a recording can be checked against the publishers'
own counts. Publications are reliable, *blocking* under congestion (a full queue waits instead of
silently dropping: nothing a process counts as published is lost on the way) and express (sent at
once, not batched: the messages are small and latency matters more than throughput).

Nodes of one process may share a session (:meth:`Transport.share`). A subscription declared with ``handoff`` (one
exact key) then takes what a node on the same session puts on that key straight from the putting thread: no
Zenoh delivery and no thread between them (the hops between a robot's agent and its bridge in ``triform robot``).
What other sessions put still comes through Zenoh, and the sample is still put on Zenoh for everyone else.
Plain subscriptions of one key expression by several nodes of a session are one Zenoh subscription (:class:`Fanout`):
a sample comes into Python once, on one thread, and is handed to each node's callback in turn.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any

from agent.errors import TriformError

if TYPE_CHECKING:
    import zenoh


@dataclass(frozen=True)
class Received:
    """One sample as delivered: its key, payload bytes and ``time.monotonic_ns()`` on arrival."""

    key: str
    payload: bytes
    received_ns: int


def _received(sample: Any) -> Received:
    """A Zenoh sample as delivered now."""
    return Received(str(sample.key_expr), sample.payload.to_bytes(), time.monotonic_ns())


class TransportError(TriformError):
    """The Zenoh session could not be opened (no router reachable in time)."""


class TransportStopped(Exception):  # noqa: N818 (a control-flow signal, not an error)
    """Opening was abandoned because the process was asked to stop while connecting."""


OPEN_ATTEMPT_S = 1.0

Callback = Callable[[Received], None]
LivelinessCallback = Callable[[str, bool], None]


class Handoff:
    """A session's subscriptions that take its own nodes' samples in the putting thread, by exact key."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_key: dict[str, tuple[Callable[[bytes], None], ...]] = {}

    def add(self, key: str, deliver: Callable[[bytes], None]) -> None:
        with self._lock:
            self._by_key[key] = (*self._by_key.get(key, ()), deliver)

    def remove(self, key: str, deliver: Callable[[bytes], None]) -> None:
        with self._lock:
            left = tuple(d for d in self._by_key.get(key, ()) if d is not deliver)
            if left:
                self._by_key[key] = left
            else:
                self._by_key.pop(key, None)

    def of(self, key: str) -> tuple[Callable[[bytes], None], ...]:
        """The subscriptions of ``key`` (a tuple replaced, never changed, so read without the lock)."""
        return self._by_key.get(key, ())


class _Shared:
    """One Zenoh subscription of a key expression and the callbacks of the session's subscribers of it (a tuple
    replaced, never changed, so the sample's thread reads it without a lock)."""

    __slots__ = ("key_expr", "members", "sub")

    def __init__(self, key_expr: str) -> None:
        self.key_expr = key_expr
        self.sub: Any = None
        self.members: tuple[_Member, ...] = ()

    def on_sample(self, sample: Any) -> None:
        rx = _received(sample)
        for member in self.members:
            if member.live:  # one removed while this sample was on its way gets nothing more
                member.take(rx)


class _Member:
    """One subscriber's place in a :class:`Fanout` entry (what :meth:`Transport.subscribe` returns for it)."""

    __slots__ = ("fanout", "live", "shared", "take")

    def __init__(self, fanout: Fanout, shared: _Shared, take: Callable[[Received], None]) -> None:
        self.fanout, self.shared, self.take = fanout, shared, take
        self.live = True

    def undeclare(self) -> None:
        self.fanout.remove(self)


class Fanout:
    """A session's plain subscriptions, one Zenoh subscription per key expression however many nodes of the session
    subscribe it.

    With a Zenoh subscription per node, each sample would come into Python once per node, each time on that
    subscription's own thread and through zenoh-python's native callback, which costs several times the node's own
    handling of a small message in a busy process (docs/runtime.md). Nodes packed in one process listen on many of
    the same keys (grid cells near them all, a neighbour they share); here a sample is decoded from Zenoh once and
    handed to every subscriber's callback in turn on one thread. A callback that raises is counted by its own
    transport and the others still get the sample.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_expr: dict[str, _Shared] = {}

    def add(self, session: Any, key_expr: str, take: Callable[[Received], None]) -> _Member:
        """Give ``take`` every sample of ``key_expr`` on ``session``, declaring its Zenoh subscription if it is the
        first."""
        with self._lock:
            shared = self._by_expr.get(key_expr)
            if shared is None:
                shared = _Shared(key_expr)
                shared.sub = session.declare_subscriber(key_expr, shared.on_sample)
                self._by_expr[key_expr] = shared
            member = _Member(self, shared, take)
            shared.members = (*shared.members, member)
            return member

    def remove(self, member: _Member) -> None:
        """Stop giving ``member`` samples; the last one of a key expression undeclares its Zenoh subscription."""
        shared = member.shared
        member.live = False
        with self._lock:
            shared.members = tuple(m for m in shared.members if m is not member)
            if shared.members or self._by_expr.get(shared.key_expr) is not shared:
                return
            del self._by_expr[shared.key_expr]
        # Outside the lock: undeclaring may wait for a sample's callbacks, and one of them may be subscribing.
        shared.sub.undeclare()

    def subscriptions(self) -> dict[str, int]:
        """How many subscribers each key expression's one Zenoh subscription serves."""
        with self._lock:
            return {k: len(s.members) for k, s in self._by_expr.items()}


class Publisher:
    """A declared publisher on one key that counts its puts (thread-safe)."""

    def __init__(self, pub: Any, key: str, handoff: Handoff | None = None) -> None:
        self._pub = pub
        self.key = key
        self._handoff = handoff or Handoff()
        self._lock = threading.Lock()
        self._count = 0

    @property
    def count(self) -> int:
        with self._lock:
            return self._count

    def matching(self) -> bool:
        """``True`` when Zenoh knows of at least one subscriber for this key (a route exists)."""
        return bool(self._pub.matching_status.matching)

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        """Publish ``payload`` (CDR bytes) and count it; the session's own ``handoff`` subscriptions of this key
        take it first, in this thread."""
        for deliver in self._handoff.of(self.key):
            deliver(payload)
        if attachment is None:
            self._pub.put(payload)
        else:
            self._pub.put(payload, attachment=attachment)
        with self._lock:
            self._count += 1


class Transport:
    """One Zenoh session and everything declared on it; leaving the context undeclares and closes all.

    ``config`` comes from :mod:`agent.zconfig` (the only place one is built). ``name`` labels messages
    about failing callbacks on stderr.
    """

    def __init__(
        self,
        config: zenoh.Config,
        name: str = "triform",
        *,
        stop: threading.Event | None = None,
        connect_timeout_s: float | None = None,
    ) -> None:
        self._config = config
        self.name = name
        self._stop = stop
        self._connect_timeout_s = connect_timeout_s
        self._session: Any = None
        self._publishers: dict[str, Publisher] = {}
        self._declared: list[Any] = []
        self._lock = threading.Lock()
        self._received: dict[str, int] = {}
        self._released: dict[str, int] = {}
        self._shared = False
        self._zid: str | None = None
        self._handoff = Handoff()
        self._fanout = Fanout()
        self._handed: dict[int, tuple[str, Callable[[bytes], None]]] = {}
        """This transport's handoff subscriptions: id of the Zenoh subscription -> (key, what the handoff calls)."""
        self.callback_errors = 0

    def share(self, name: str) -> Transport:
        """A transport of its own (publishers, subscriptions, tokens, counts) on this one's open session: several
        nodes of one process talk through one session, so the router sends a sample they all want once. Leaving
        it undeclares what it declared; the session stays open until this transport closes."""
        child = Transport(self._config, name, stop=self._stop)
        child._session, child._shared = self.session, True
        child._handoff, child._fanout = self._handoff, self._fanout
        return child

    def __enter__(self) -> Transport:
        """Open the session, retrying while no router answers (each attempt waits up to 1 s).

        Gives up with :class:`TransportError` after ``connect_timeout_s`` (``None``: never), or with
        :class:`TransportStopped` as soon as ``stop`` is set, so a process stays stoppable while it connects.
        A transport from :meth:`share` is open already.
        """
        import zenoh

        if self._shared:
            return self

        end = None if self._connect_timeout_s is None else time.monotonic() + self._connect_timeout_s
        while True:
            try:
                self._session = zenoh.open(self._config)
                return self
            except zenoh.ZError as exc:
                if self._stop is not None and self._stop.is_set():
                    raise TransportStopped from None
                if end is not None and time.monotonic() >= end:
                    raise TransportError(f"{self.name}: no Zenoh router reachable ({exc})") from None
                if self._stop is not None:
                    self._stop.wait(0.1)
                else:
                    time.sleep(0.1)

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        session, self._session = self._session, None
        if session is None:
            return
        if self._zid is None:  # for the report, read after closing
            with contextlib.suppress(Exception):
                self._zid = str(session.zid())
        for key, deliver in self._handed.values():
            self._handoff.remove(key, deliver)
        self._handed.clear()
        for entity in reversed(self._declared):
            with contextlib.suppress(Exception):  # the session may already be half gone at exit
                entity.undeclare()
        self._declared.clear()
        for pub in self._publishers.values():
            with contextlib.suppress(Exception):
                pub._pub.undeclare()
        if not self._shared:
            session.close()

    @property
    def zid(self) -> str:
        """The Zenoh id of the session (shares of one session have the same); kept once the session has closed,
        since a node's report is read after. Empty if it never opened."""
        if self._zid is None and self._session is not None:
            self._zid = str(self._session.zid())
        return self._zid or ""

    @property
    def session(self) -> zenoh.Session:
        """The open Zenoh session (for robot links that need Zenoh features beyond this interface)."""
        if self._session is None:
            raise RuntimeError("the transport is not open")
        return self._session  # type: ignore[no-any-return]

    def publisher(self, key: str) -> Publisher:
        """The (one, shared) counting publisher of ``key``; CDR encoding, reliable, blocking, express."""
        import zenoh

        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                raw = self.session.declare_publisher(
                    key,
                    encoding=zenoh.Encoding.APPLICATION_CDR,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                    express=True,
                )
                pub = self._publishers[key] = Publisher(raw, key, self._handoff)
            return pub

    def published(self) -> dict[str, int]:
        """Messages put so far, per key (released publishers' too)."""
        with self._lock:
            pubs = list(self._publishers.values())
            out = dict(self._released)
        for p in pubs:
            if p.count:
                out[p.key] = out.get(p.key, 0) + p.count
        return out

    def received(self) -> dict[str, int]:
        """Samples delivered to callbacks so far, per key expression subscribed."""
        with self._lock:
            return dict(self._received)

    def fanout(self) -> dict[str, int]:
        """The session's plain subscriptions (every share's): key expression -> how many subscribers its one Zenoh
        subscription serves (:class:`Fanout`)."""
        return self._fanout.subscriptions()

    def _guard(self, what: str, fn: Callable[..., None]) -> Callable[..., None]:
        def run(*args: Any) -> None:
            try:
                fn(*args)
            except Exception as exc:
                self.callback_errors += 1
                if self.callback_errors <= 5:
                    print(f"{self.name}: callback for {what} failed: {exc!r}", file=sys.stderr, flush=True)

        return run

    def subscribe(
        self, key_expr: str, callback: Callback, *, direct: bool = False, newest: bool = False, handoff: bool = False
    ) -> object:
        """Call ``callback`` with every sample matching ``key_expr`` (keep it short); returns the subscription, for
        :meth:`unsubscribe`.

        ``handoff``: ``key_expr`` is one exact key, and what a node on this same session puts on it is handed to
        ``callback`` in the putting thread, before the put goes to Zenoh (the subscription takes only other
        sessions' samples from Zenoh, so none comes twice). Then the putting thread waits for ``callback``: for a
        callback as short as a message's judging, between nodes of one robot (its agent and its bridge).

        ``newest``: only the newest sample waits for the callback (a ring of one at the Zenoh layer, drained by a
        thread of this subscription's own): a callback that falls behind gets the latest sample next, not a backlog
        of older ones (otherwise every sample waits its turn, however late that makes it). For a key whose samples
        supersede each other (one sender's latest state), never for a pattern over several senders.

        zenoh-python runs each Zenoh subscription's callback on a Python thread of its own, fed from the network thread;
        the nodes of a session that subscribe the same ``key_expr`` share one (:class:`Fanout`), their callbacks called
        in turn on its thread. ``direct`` runs a callback on the network thread itself instead: no thread per
        subscription. Only for callbacks that never call Zenoh (a put from the network thread could wait on the queue
        that thread drains), and not in a busy process: the network thread then waits for the interpreter before every
        sample, and every subscription of the session waits with it. On this 2-core machine, 24 robots with the agents'
        own point, neighbours and leader and the fleet monitor direct gave a command latency of 21.6 / 201 ms (p50 /
        p99) against 15.5 / 102 ms with a thread each (``bench_runtime.py --sizes 24 --modes arrival``); and the agents'
        grid cells direct (``network.proximity: cells``, six robots to a process) delayed relative positions by seconds,
        until a formed 24-robot grid left its formation (docs/runtime.md). The runtime does not use it.
        """
        import zenoh

        def take(rx: Received) -> None:
            with self._lock:
                self._received[key_expr] = self._received.get(key_expr, 0) + 1
            callback(rx)

        def on_sample(sample: Any) -> None:
            take(_received(sample))

        run = self._guard(key_expr, on_sample)
        sub: object
        if handoff:
            if newest or direct or any(c in key_expr for c in "*$"):
                raise ValueError(f"a handoff subscription is of one exact key, as it comes: {key_expr!r}")

            deliver = self._guard(key_expr, lambda payload: take(Received(key_expr, payload, time.monotonic_ns())))
            sub = self.session.declare_subscriber(key_expr, run, allowed_origin=zenoh.Locality.REMOTE)
            with self._lock:
                self._handed[id(sub)] = (key_expr, deliver)
            self._handoff.add(key_expr, deliver)
        elif newest:
            ring = self.session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(1))

            def drain() -> None:
                for sample in ring:  # ends once the subscription is undeclared
                    run(sample)

            threading.Thread(target=drain, name=f"{self.name}: {key_expr}", daemon=True).start()
            sub = ring
        elif direct:
            sub = self.session.declare_subscriber(key_expr, zenoh.handlers.Callback(run, indirect=False))
        else:
            sub = self._fanout.add(self.session, key_expr, self._guard(key_expr, take))
        with self._lock:
            self._declared.append(sub)
        return sub

    def unsubscribe(self, subscription: object) -> None:
        """Undeclare a subscription :meth:`subscribe` returned (its callback is not called again)."""
        with self._lock:
            if subscription not in self._declared:
                return
            self._declared.remove(subscription)
            handed = self._handed.pop(id(subscription), None)
        if handed is not None:
            self._handoff.remove(*handed)
        subscription.undeclare()  # type: ignore[attr-defined]

    def release(self, publisher: Publisher) -> None:
        """Undeclare a publisher :meth:`publisher` returned (its count stays in :meth:`published`)."""
        with self._lock:
            if self._publishers.get(publisher.key) is not publisher:
                return
            self._released[publisher.key] = self._released.get(publisher.key, 0) + publisher.count
            del self._publishers[publisher.key]
        publisher._pub.undeclare()

    def token(self, key: str) -> None:
        """Declare a liveliness token on ``key``: present while this session lives (gone on exit or crash)."""
        self._declared.append(self.session.liveliness().declare_token(key))

    def watch_liveliness(self, key_expr: str, callback: LivelinessCallback) -> None:
        """``callback(key, alive)`` for each token matching ``key_expr``: those present now, then every change."""
        import zenoh

        def on_sample(sample: Any) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._declared.append(
            self.session.liveliness().declare_subscriber(key_expr, self._guard(key_expr, on_sample), history=True)
        )

    def liveliness_present(self, key: str, timeout_s: float) -> bool | None:
        """Whether a token on ``key`` is present now, by asking the network (what the routers hold at this moment,
        not what a subscription was told); ``None`` when no answer came within ``timeout_s`` (a router finishes the
        query at once when it holds no such token, so silence until the timeout is no answer, not absence)."""
        t0 = time.monotonic()
        if any(reply.ok is not None for reply in self.session.liveliness().get(key, timeout=timeout_s)):
            return True
        return None if time.monotonic() - t0 >= 0.9 * timeout_s else False

    def query(self, key_expr: str, timeout_s: float) -> list[Received]:
        """Every reply (its key and payload) of the queryables matching ``key_expr``, waiting up to ``timeout_s``;
        an error reply is left out."""
        out: list[Received] = []
        for reply in self.session.get(key_expr, timeout=timeout_s):
            ok = reply.ok
            if ok is not None:
                out.append(_received(ok))
        return out

    def queryable(self, key_expr: str, answer: Callable[[], list[tuple[str, bytes]]]) -> None:
        """Answer every query on ``key_expr`` with ``answer()``'s (key, payload) replies (from Zenoh's threads)."""

        def on_query(query: Any) -> None:
            for key, payload in answer():
                query.reply(key, payload)

        self._declared.append(self.session.declare_queryable(key_expr, self._guard(key_expr, on_query)))
