"""Starting and stopping OS processes as a group, and ending every one of them whatever happens.

:class:`ProcessFleet` starts each process as ``python -m triform ...`` in its own session (so its process
group can be signalled as a whole), logs its output to a file, notices when one dies, and on exit (normal,
exception or Ctrl-C) stops them group by group in reverse start order: SIGTERM, then (after a grace period)
every thread's stack in the log and SIGKILL.

With a :class:`RestartPolicy`, :meth:`ProcessFleet.supervise` restarts a process that died unasked, as systemd's
``Restart=on-failure`` with ``StartLimitIntervalSec``/``StartLimitBurst`` does (the units in ``deploy/systemd``
have the same numbers): at most ``max_restarts`` restarts within ``interval_s``; one more death in that window
ends the run, as a unit that hit its start limit stays failed.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

from simfleet.errors import FleetError

REPO_ROOT = Path(__file__).resolve().parents[2]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (bind port 0, read it back, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def free_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct TCP ports free on ``host`` right now: all bound at once, then released (one :func:`free_port`
    after another may hand out the same port twice)."""
    with contextlib.ExitStack() as held:
        out = []
        for _ in range(n):
            s = held.enter_context(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
            s.bind((host, 0))
            out.append(int(s.getsockname()[1]))
        return out


def wait_port(host: str, port: int, timeout_s: float) -> bool:
    """``True`` once something accepts TCP connections on ``host:port`` (polls until ``timeout_s``)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with contextlib.suppress(OSError), socket.create_connection((host, port), timeout=0.5):
            return True
        time.sleep(0.05)
    return False


def child_env() -> dict[str, str]:
    """The environment of every child: this one, with the repository importable and output unbuffered."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH", "")) if p)
    env["PYTHONUNBUFFERED"] = "1"
    env["TRIFORM_EXIT_WITH_PARENT"] = str(os.getpid())
    return env


@dataclass(frozen=True)
class RestartPolicy:
    """Restart a process that died unasked with a non-zero code or a signal, at most ``max_restarts`` times
    within any ``interval_s`` (s), ``delay_s`` (s) after its death."""

    max_restarts: int = 5
    interval_s: float = 60.0
    delay_s: float = 0.0


@dataclass
class Proc:
    """One managed process: ``triform ARGS``, in ``group`` (router, sim, bridge, agent), logging to ``log``."""

    name: str
    group: str
    args: list[str]
    log: Path
    popen: subprocess.Popen[bytes] | None = None
    stopping: bool = False
    starts: int = 0
    restarts: int = 0
    """Restarts by :meth:`ProcessFleet.supervise` (a test's own :meth:`ProcessFleet.start` again is not one)."""
    restart_times: list[float] = field(default_factory=list)
    died_at: float | None = None
    python: str | None = None
    """The interpreter, where not this one (an rclpy robot's bridge runs in a ROS 2 environment's Python)."""
    _log_file: IO[bytes] | None = field(default=None, repr=False)

    @property
    def pid(self) -> int | None:
        return None if self.popen is None else self.popen.pid

    @property
    def running(self) -> bool:
        return self.popen is not None and self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return None if self.popen is None else self.popen.poll()


class ProcessFleet:
    """The processes of one fleet run (a context manager that ends them all on the way out)."""

    def __init__(self, log_dir: Path, grace_s: float = 10.0, restart: RestartPolicy | None = None) -> None:
        self.log_dir = log_dir
        self.grace_s = grace_s
        self.restart = restart
        self.procs: dict[str, Proc] = {}
        self._order: list[str] = []

    def __enter__(self) -> ProcessFleet:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop_all()

    def start(self, name: str, group: str, args: list[str], python: str | None = None) -> Proc:
        """Start ``python -m triform ARGS`` as ``name`` (a new process, or a restart of a stopped one, in the
        interpreter it had); ``python``: the interpreter (default: this one)."""
        p = self.procs.get(name)
        if p is not None and p.running:
            raise FleetError(f"{name} is already running (pid {p.pid})")
        if p is None:
            p = self.procs[name] = Proc(name, group, list(args), self.log_dir / f"{name}.log", python=python)
            self._order.append(name)
        p.starts += 1
        p.stopping = False
        if p._log_file is not None:
            p._log_file.close()
        p._log_file = open(p.log, "ab")  # noqa: SIM115 (closed when the process is reaped)
        p._log_file.write(f"--- start {p.starts}: triform {' '.join(p.args)}\n".encode())
        p._log_file.flush()
        p.popen = subprocess.Popen(
            [p.python or sys.executable, "-m", "triform", *p.args],
            stdout=p._log_file,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            cwd=REPO_ROOT,
            env=child_env(),
            start_new_session=True,
        )
        self._write_pids()
        return p

    def _write_pids(self) -> None:
        pids = {n: p.pid for n, p in self.procs.items()}
        (self.log_dir / "pids.json").write_text(json.dumps(pids, indent=1) + "\n")

    def signal(self, name: str, sig: int) -> None:
        """Send ``sig`` to ``name``'s whole process group (a no-op if it has ended)."""
        p = self.procs[name]
        if p.popen is not None and p.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.popen.pid, sig)

    def kill(self, name: str) -> None:
        """``kill -9`` the process group of ``name`` (it is then expected to be dead) and reap it."""
        p = self.procs[name]
        p.stopping = True
        self.signal(name, signal.SIGKILL)
        if p.popen is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.popen.wait(timeout=self.grace_s)

    def dead(self) -> list[Proc]:
        """Processes that ended without being asked to."""
        return [p for p in self.procs.values() if not p.stopping and p.popen is not None and p.popen.poll() is not None]

    def check_alive(self) -> None:
        """:class:`FleetError` naming the first process that died unasked, with the tail of its log."""
        for p in self.dead():
            raise FleetError(self._death(p))

    @staticmethod
    def _death(p: Proc) -> str:
        tail = ""
        with contextlib.suppress(OSError):
            lines = p.log.read_text(errors="replace").strip().splitlines()
            tail = " | ".join(lines[-3:])
        return f"{p.name} (pid {p.pid}) exited with code {p.returncode}; log {p.log}: {tail}"

    def supervise(self, now: float | None = None) -> list[str]:
        """Restart what died unasked, per the :class:`RestartPolicy`; the names restarted now.

        Without a policy, or for a process that exited with code 0 or hit its start limit, this is
        :meth:`check_alive`: a :class:`FleetError` naming it.
        """
        policy = self.restart
        if policy is None:
            self.check_alive()
            return []
        now = time.monotonic() if now is None else now
        restarted = []
        for p in self.dead():
            if p.returncode == 0:
                raise FleetError(self._death(p) + " (it was not asked to stop)")
            if p.died_at is None:
                p.died_at = now
            recent = [t for t in p.restart_times if now - t < policy.interval_s]
            if len(recent) >= policy.max_restarts:
                raise FleetError(
                    f"{self._death(p)}; not restarted: it was restarted {len(recent)} times within "
                    f"{policy.interval_s:g} s (the start limit)"
                )
            if now - p.died_at < policy.delay_s:
                continue
            if p._log_file is not None:
                p._log_file.write(f"--- exited with code {p.returncode}: restart {p.restarts + 1}\n".encode())
                p._log_file.flush()
            self.start(p.name, p.group, p.args)
            p.restarts += 1
            p.restart_times = [*recent, now]
            p.died_at = None
            restarted.append(p.name)
        return restarted

    def restarts(self) -> dict[str, int]:
        """Restarts by :meth:`supervise` per process, every process listed."""
        return {n: p.restarts for n, p in self.procs.items()}

    def stop(self, names: list[str], timeout_s: float | None = None) -> None:
        """SIGTERM ``names`` together, wait up to ``timeout_s`` (default: the grace period), SIGKILL the rest."""
        timeout_s = self.grace_s if timeout_s is None else timeout_s
        for n in names:
            self.procs[n].stopping = True
            self.signal(n, signal.SIGTERM)
        end = time.monotonic() + timeout_s
        for n in names:
            p = self.procs[n]
            if p.popen is None:
                continue
            try:
                p.popen.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                self._dump_stacks(p, timeout_s)
                self.signal(n, signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.popen.wait(timeout=2.0)
            if p._log_file is not None:
                p._log_file.close()
                p._log_file = None

    def _dump_stacks(self, p: Proc, waited_s: float) -> None:
        """Before a SIGKILL: note it in ``p``'s log and ask for every thread's stack there (SIGUSR1), to show why."""
        if p._log_file is not None:
            p._log_file.write(f"--- still running {waited_s:g} s after SIGTERM: stacks, then SIGKILL\n".encode())
            p._log_file.flush()
        self.signal(p.name, signal.SIGUSR1)
        with contextlib.suppress(subprocess.TimeoutExpired):
            if p.popen is not None:
                p.popen.wait(timeout=0.5)

    def stop_group(self, group: str, timeout_s: float | None = None) -> None:
        self.stop([n for n in self._order if self.procs[n].group == group], timeout_s)

    def stop_all(self) -> None:
        """Stop every group, last started first; every process is gone when this returns."""
        groups: list[str] = []
        for n in self._order:
            g = self.procs[n].group
            if g in groups:
                groups.remove(g)
            groups.append(g)
        for g in reversed(groups):
            self.stop_group(g)
