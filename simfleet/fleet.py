"""Starting and stopping a whole fleet of OS processes, and ending every one of them whatever happens.

:class:`ProcessFleet` starts each process as ``python -m triform ...`` in its own session (so its process
group can be signalled as a whole), logs its output to a file, notices when one dies, and on exit (normal,
exception or Ctrl-C) stops them group by group in reverse start order: SIGTERM, then SIGKILL after a grace
period. :class:`FleetRun` builds a running simulated fleet on top of it: router, robots, bridges, agents, and
in this process a recorder and a monitor.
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
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any

from agent.errors import CodecError
from agent.law import FloatArray
from agent.transport import Received, Transport
from simfleet.errors import FleetError
from simfleet.monitor import Monitor
from simfleet.recorder import Recorder

if TYPE_CHECKING:
    from agent.fleetfile import Fleet

REPO_ROOT = Path(__file__).resolve().parents[1]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (bind port 0, read it back, release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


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

    def __init__(self, log_dir: Path, grace_s: float = 10.0) -> None:
        self.log_dir = log_dir
        self.grace_s = grace_s
        self.procs: dict[str, Proc] = {}
        self._order: list[str] = []

    def __enter__(self) -> ProcessFleet:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop_all()

    def start(self, name: str, group: str, args: list[str]) -> Proc:
        """Start ``python -m triform ARGS`` as ``name`` (a new process, or a restart of a stopped one)."""
        p = self.procs.get(name)
        if p is not None and p.running:
            raise FleetError(f"{name} is already running (pid {p.pid})")
        if p is None:
            p = self.procs[name] = Proc(name, group, list(args), self.log_dir / f"{name}.log")
            self._order.append(name)
        p.starts += 1
        p.stopping = False
        if p._log_file is not None:
            p._log_file.close()
        p._log_file = open(p.log, "ab")  # noqa: SIM115 (closed when the process is reaped)
        p._log_file.write(f"--- start {p.starts}: triform {' '.join(p.args)}\n".encode())
        p._log_file.flush()
        p.popen = subprocess.Popen(
            [sys.executable, "-m", "triform", *p.args],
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
            tail = ""
            with contextlib.suppress(OSError):
                lines = p.log.read_text(errors="replace").strip().splitlines()
                tail = " | ".join(lines[-3:])
            raise FleetError(f"{p.name} (pid {p.pid}) exited with code {p.returncode}; log {p.log}: {tail}")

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


@dataclass
class RunOptions:
    """How a :class:`FleetRun` is set up: the router endpoint (default: a free loopback port), recording."""

    router: str | None = None
    robots: str = "sim"
    """``sim``: start the simulated fleet; a backend name: start none and drive whatever answers on its topics."""
    record: bool = True
    sample_hz: float = 10.0
    start_timeout_s: float = 90.0
    settle_s: float = 0.5


@dataclass
class RunResult:
    """What a finished run leaves: the observed trajectory, each process's final report, message counts."""

    t: FloatArray
    pose: FloatArray
    points: FloatArray
    reports: dict[str, dict[str, Any]]
    received: dict[str, int]
    recorded: dict[str, int]
    malformed: dict[str, int]
    bag: Path | None
    unreported: list[str] = field(default_factory=list)
    """Processes that were started with a report but left none (killed before they could write it)."""

    def published(self) -> dict[str, int]:
        """Messages per key, summed over the processes' own counts."""
        out: dict[str, int] = {}
        for rep in self.reports.values():
            for k, n in rep.get("published", {}).items():
                out[k] = out.get(k, 0) + int(n)
        return out

    def missing(self) -> dict[str, int]:
        """Per key, published minus written to the bag, where they differ (empty: nothing was lost)."""
        pub, rec = self.published(), self.recorded
        return {k: pub.get(k, 0) - rec.get(k, 0) for k in sorted(set(pub) | set(rec)) if pub.get(k, 0) != rec.get(k, 0)}


def clear_run_folder(out: Path) -> None:
    """Remove what an earlier run left in ``out`` (bag, reports, logs), so nothing of it is counted again."""
    import shutil

    if (out / "bag").exists():
        shutil.rmtree(out / "bag")
    for pattern in ("reports/*.json", "logs/*.log", "logs/pids.json"):
        for f in out.glob(pattern):
            f.unlink()


def write_fleet_file(fleet: Fleet, path: Path, router: str) -> None:
    """The fleet file every process of a run reads: the formation inline, the router endpoint filled in."""
    import yaml

    data = fleet.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = fleet.formation.to_spec()
    data["zenoh"]["router"] = [router]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


class FleetRun:
    """A simulated fleet running as separate processes: router, ``simfleet``, a bridge and an agent per robot.

    This process only observes (a :class:`~simfleet.recorder.Recorder` and a :class:`~simfleet.monitor.Monitor`
    on its own Zenoh session). Use as a context manager: every process ends on the way out.
    """

    def __init__(self, fleet: Fleet, out: Path, options: RunOptions | None = None) -> None:
        self.opt = options or RunOptions()
        self.out = out
        self.router = self.opt.router or f"tcp/127.0.0.1:{free_port()}"
        clear_run_folder(out)
        self.fleet_file = out / "fleet.yaml"
        write_fleet_file(fleet, self.fleet_file, self.router)
        from agent.fleetfile import load_fleet

        self.fleet = load_fleet(str(self.fleet_file))
        self.reports_dir = out / "reports"
        self.procs = ProcessFleet(out / "logs")
        self.monitor = Monitor(self.fleet, "odom" if self.opt.robots in ("sim", "ros2dds") else "bridge")
        self.transport: Transport | None = None
        self.recorder: Recorder | None = None
        self._result: RunResult | None = None

    def __enter__(self) -> FleetRun:
        self.procs.__enter__()
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _args(self, role: str, robot: str | None = None) -> list[str]:
        name = role if robot is None else f"{role}-{robot}"
        args = [role, "--fleet", str(self.fleet_file), "--report", str(self.reports_dir / f"{name}.json")]
        return args + (["--robot", robot] if robot is not None else [])

    def _observe_odometry(self, rx: Received) -> None:
        from agent import codec

        with contextlib.suppress(CodecError):
            self.monitor.on_message(rx.key, codec.ODOMETRY, codec.deserialize(rx.payload, codec.ODOMETRY))

    def _observe_pose(self, rx: Received) -> None:
        from agent import codec

        with contextlib.suppress(CodecError):
            msg = codec.decode(rx.payload, codec.ControlPoint)
            self.monitor.on_message(rx.key, codec.ControlPoint.TYPENAME, msg)

    def start_router(self) -> None:
        self.procs.start("router", "router", ["router", "--listen", self.router, "--fleet", str(self.fleet_file)])
        host, port = self.router.split("/", 1)[1].rsplit(":", 1)
        if not wait_port(host, int(port), self.opt.start_timeout_s):
            self.procs.check_alive()
            raise FleetError(f"the router did not listen on {self.router} within {self.opt.start_timeout_s:g} s")

    def start(self) -> None:
        """Router, then this process's recorder and monitor, then the simulated robots, bridges and agents."""
        from agent import keys
        from agent.zconfig import node_config

        self.start_router()
        self.transport = Transport(
            node_config(self.fleet.spec.zenoh, source=self.fleet.source),
            "fleet monitor",
            connect_timeout_s=self.opt.start_timeout_s,
        )
        self.transport.__enter__()
        if self.opt.record:
            self.recorder = Recorder(self.out / "bag", self.fleet, self.transport)
            self.recorder.add_listener(self.monitor.on_message)
        else:
            for r in self.fleet.robot_names:
                self.transport.subscribe(keys.odom(r), self._observe_odometry)
                self.transport.subscribe(keys.pose(self.fleet.name, r), self._observe_pose)
        self.transport.watch_liveliness(keys.all_alive(self.fleet.name), self.monitor.on_alive)
        if self.opt.robots == "sim":
            self.procs.start("simfleet", "sim", self._args("simfleet"))
            self.wait_until(
                lambda: self.monitor.alive_count("/alive/sim") == 1, self.opt.start_timeout_s, "simfleet", sample=False
            )
        for r in self.fleet.robot_names:
            self.procs.start(f"bridge-{r}", "bridge", self._args("bridge", r))
        for r in self.fleet.robot_names:
            self.procs.start(f"agent-{r}", "agent", self._args("agent", r))
        n = len(self.fleet.robot_names)
        self.wait_until(
            lambda: self.monitor.alive_count("/alive/agent") == n and self.monitor.alive_count("/alive/bridge") == n,
            self.opt.start_timeout_s,
            "every agent and bridge",
            sample=False,
        )

    def wait_until(
        self,
        cond: Callable[[], bool],
        timeout_s: float,
        what: str = "",
        tick: Callable[[], None] | None = None,
        sample: bool = True,
    ) -> bool:
        """Sample the monitor (if ``sample``) at ``sample_hz`` until ``cond()`` or ``timeout_s``; raise if one dies.

        With ``what`` given, a timeout is a :class:`FleetError`; otherwise it returns ``False``.
        """
        period = 1.0 / self.opt.sample_hz
        end = time.monotonic() + timeout_s
        while True:
            self.procs.check_alive()
            if sample:
                self.monitor.sample()
            if tick is not None:
                tick()
            if cond():
                return True
            if time.monotonic() >= end:
                if what:
                    raise FleetError(f"{what} did not come up within {timeout_s:g} s (logs in {self.procs.log_dir})")
                return False
            time.sleep(period)

    def formed(self) -> bool:
        """The formation has held (shape error below tolerance) for the fleet file's ``run.hold_s``."""
        return self.monitor.held_for() >= self.fleet.spec.run.hold_s and bool(self.monitor.t)

    def kill(self, name: str) -> None:
        self.procs.kill(name)

    def restart(self, name: str) -> None:
        p = self.procs.procs[name]
        self.procs.start(name, p.group, p.args)

    def finish(self) -> RunResult:
        """Stop agents, then bridges, then the robots; close the bag; stop the router; gather the reports."""
        if self._result is not None:
            return self._result
        for group in ("agent", "bridge", "sim"):
            self.procs.stop_group(group)
        time.sleep(self.opt.settle_s)
        if self.recorder is not None:
            self.recorder.close()
        t, pose, points = self.monitor.trajectory()
        rec = self.recorder
        received = rec.received() if rec else {}
        recorded = rec.recorded() if rec else {}
        malformed = rec.malformed() if rec else {}
        if self.transport is not None:
            self.transport.close()
        self.procs.stop_all()
        reports = {}
        for f in sorted(self.reports_dir.glob("*.json")):
            with contextlib.suppress(OSError, ValueError):
                reports[f.stem] = json.loads(f.read_text())
        expected = [n for n, p in self.procs.procs.items() if "--report" in p.args]
        unreported = sorted(n for n in expected if n not in reports)
        self._result = RunResult(
            t, pose, points, reports, received, recorded, malformed, rec.path if rec else None, unreported
        )
        return self._result

    def close(self) -> None:
        """End everything (idempotent): used on errors and Ctrl-C; :meth:`finish` is the orderly way."""
        try:
            if self._result is None:
                self.finish()
        finally:
            self.procs.stop_all()
            if self.recorder is not None:
                self.recorder.close()
            if self.transport is not None:
                self.transport.close()
