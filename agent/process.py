"""What every long-running triform process (``triform agent``, ``bridge``, ``simfleet``, ``router``) shares.

:func:`run_node` is the life of a node process: the stop event (:func:`stop_on_signals`), the Zenoh session
opened as a context manager (still stoppable while it waits for a router), the node built on it and run
until the stop event, its report written (:func:`write_report`) while the session is still open, then the
node closed and the session with it. :func:`run_nodes` hosts several nodes in one process (the agents, bridges
or guards of several robots), each with that life on a session of its own or on its share of one session
(:meth:`agent.transport.Transport.share`).

Nothing waits between a node's last put and the session's close. A put returns once the message is in the
session's transmission queue (publications are reliable and block rather than drop when the queue is full,
:mod:`agent.transport`), and closing a session writes what is still queued onto the link, ahead of the close
message, before the link goes. So the last zero command, status or odometry a node sends reaches the router
whatever follows; ``tests/agent/test_process.py`` checks it with a real agent process.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import resource
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from agent.files import write_json

if TYPE_CHECKING:
    import zenoh

    from agent.transport import Transport

EXIT_GRACE_S = 5.0
"""A process asked to stop that is still running this long after prints every thread's stack and exits (code 1)."""
PARENT_ENV = "TRIFORM_EXIT_WITH_PARENT"
"""Set by a launcher (``simfleet.launch.processes``) to its pid: the process also stops when that parent is gone."""
PARENT_POLL_S = 0.5
"""How often (s) a process started with :data:`PARENT_ENV` checks that its parent is still there."""


def stop_on_signals() -> threading.Event:
    """An event set by SIGTERM or SIGINT, and (when ``$TRIFORM_EXIT_WITH_PARENT`` names a pid) when the parent dies.

    A launcher that is itself killed with SIGKILL cannot stop its children; this way they notice within
    :data:`PARENT_POLL_S` and end on their own instead of running on as orphans. Once asked to stop, a
    process that hangs in its shutdown (a native call that never returns) leaves its stacks in its log and
    exits after :data:`EXIT_GRACE_S`, rather than waiting for a SIGKILL that tells nobody why.
    """
    faulthandler.register(signal.SIGUSR1)  # `kill -USR1 PID` prints every thread's stack to the log
    stop = threading.Event()

    def stopping() -> None:
        if not stop.is_set():
            stop.set()
            faulthandler.dump_traceback_later(EXIT_GRACE_S, exit=True)

    def handler(signum: int, frame: object) -> None:
        stopping()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    parent = os.environ.get(PARENT_ENV, "")
    if parent.isdigit():

        def watch() -> None:
            while not stop.wait(PARENT_POLL_S):
                if os.getppid() != int(parent):
                    stopping()
                    return

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()
    return stop


def cpu_seconds() -> float:
    """User + system CPU time (s) this process has used."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def write_report(path: Path, report: dict[str, Any]) -> None:
    """Write a process's final counters as JSON (atomically: a reader never sees half a file)."""
    write_json(path, report)


class Node(Protocol):
    """A process's work on its Zenoh session: the agent, the bridge, the simulated fleet."""

    def run(self, stop: threading.Event) -> None:
        """Work until ``stop`` is set, then send what a stopping node sends (a zero command, a last status)."""

    def report(self) -> dict[str, Any]:
        """The final counters (JSON-serializable), taken after :meth:`run` returned."""

    def close(self) -> None:
        """Release what the node opened beside the session (a robot link); called after the report."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of a process: its session's label and configuration, how to build it, where its report goes."""

    name: str
    config: zenoh.Config
    start: Callable[[Transport], Node]
    report: Path | None = None
    share: str | None = None
    """Nodes of one process with the same ``share`` (their endpoints) run on one session (:meth:`Transport.share`);
    ``None``: a session of its own."""


def run_node(name: str, config: zenoh.Config, start: Callable[[Transport], Node], report: Path | None) -> None:
    """Open a session labelled ``name`` on ``config``, ``start`` the node on it, run it until SIGTERM/SIGINT.

    Writes ``report`` (when given) before the node and then the session close, since closing can be slow
    and a launcher reads the report once the process has gone. Returns quietly when asked to stop while
    still connecting. The one-node case of :func:`run_nodes`.
    """
    run_nodes([NodeSpec(name, config, start, report)])


def run_nodes(specs: Sequence[NodeSpec]) -> None:
    """Host every node of ``specs`` in this process until SIGTERM/SIGINT, each on a session of its own or, nodes
    with the same :attr:`NodeSpec.share`, on one session (each its own share of it, :meth:`Transport.share`).

    Each node lives in a thread of its own (named after it) with its own keys, liveliness tokens and state; they
    share the process, its stop event and perhaps a session only. A node whose thread raises stops every other node
    (each sends what a stopping node sends and writes its report) and the first exception is raised here once
    all have ended, so the process exits non-zero and its supervisor restarts the whole of it: no node runs on
    beside a dead sibling unnoticed. Should the others then not end within :data:`EXIT_GRACE_S`, every thread's
    stack is printed and the process exits (code 1), as when a signal asked it to stop.
    """
    from agent.transport import Transport, TransportStopped

    stop = stop_on_signals()
    failures: list[tuple[str, BaseException]] = []
    lock = threading.Lock()
    groups: dict[str, list[NodeSpec]] = {}
    for spec in specs:
        if spec.share is not None:
            groups.setdefault(spec.share, []).append(spec)
    sessions: dict[str, Transport] = {}
    with contextlib.ExitStack() as stack:
        try:
            for key, group in groups.items():
                if len(group) > 1:
                    t = Transport(group[0].config, f"{len(group)} nodes on {key}", stop=stop)
                    sessions[key] = stack.enter_context(t)
        except TransportStopped:
            return
        _run_threads(specs, stop, failures, lock, sessions)
    if failures:
        for name, exc in failures[1:]:
            print(f"{name} failed as well:", file=sys.stderr)
            traceback.print_exception(exc, file=sys.stderr)
        if len(specs) > 1:
            print(f"{failures[0][0]} failed; every node of this process stopped", file=sys.stderr, flush=True)
        raise failures[0][1]


def _run_threads(
    specs: Sequence[NodeSpec],
    stop: threading.Event,
    failures: list[tuple[str, BaseException]],
    lock: threading.Lock,
    sessions: Mapping[str, Transport],
) -> None:
    """Each node of ``specs`` in a thread of its own (on its group's session of ``sessions``, if any) until all
    have ended; the first to fail stops the others."""

    def life(spec: NodeSpec) -> None:
        try:
            run_one(spec, stop, sessions.get(spec.share) if spec.share is not None else None)
        except BaseException as exc:
            with lock:
                failures.append((spec.name, exc))
            if not stop.is_set():
                stop.set()
                faulthandler.dump_traceback_later(EXIT_GRACE_S, exit=True)

    threads = [threading.Thread(target=life, args=(spec,), name=spec.name) for spec in specs]
    for th in threads:
        th.start()
    for th in threads:
        th.join()


def run_one(spec: NodeSpec, stop: threading.Event, session: Transport | None = None) -> None:
    """One node's life on its own session (or on its share of ``session``): built, run until ``stop``, its report
    written, then closed."""
    from agent.transport import Transport, TransportStopped

    with (
        contextlib.suppress(TransportStopped),
        Transport(spec.config, spec.name, stop=stop) if session is None else session.share(spec.name) as t,
        contextlib.closing(spec.start(t)) as node,
    ):
        node.run(stop)
        if spec.report is not None:
            write_report(spec.report, node.report())
