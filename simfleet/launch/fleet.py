"""A running simulated fleet: router, robots, bridges, guards and agents as OS processes, plus a recorder and a monitor.

:class:`FleetRun` starts them on :class:`simfleet.launch.processes.ProcessFleet` (which ends every process whatever
happens, and restarts one that dies when given a :class:`~simfleet.launch.processes.RestartPolicy`), waits for the
formation, and gathers each process's report and the bag's counts into a :class:`RunResult`.

With simulated robots the topology is the deployment's ``runs: robot`` one: each simulated robot has a Zenoh
router of its own (zenoh-bridge-ros2dds in router mode, played inside the ``simfleet`` process), its bridge, guard
and agent connect to that router, and the robot routers link to the fleet's router, which carries what goes
between robots (neighbour messages, the emulator's relays) and to this process's recorder and monitor. So the
fleet's router dying leaves every robot a way to get its zero.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal

from agent.errors import CodecError
from agent.transport import Received, Transport
from agent.types import FloatArray
from simfleet.errors import FleetError
from simfleet.launch.monitor import Monitor
from simfleet.launch.processes import REPO_ROOT, ProcessFleet, RestartPolicy, free_ports, wait_port
from simfleet.world.recorder import Recorder
from simfleet.world.tcplink import TcpLink

if TYPE_CHECKING:
    from agent.fleetfile import Fleet

__all__ = ["REPO_ROOT", "FleetRun", "RestartPolicy", "RunOptions", "RunResult", "clear_run_folder", "write_fleet_file"]


@dataclass
class RunOptions:
    """How a :class:`FleetRun` is set up: the router endpoint (default: a free loopback port), recording."""

    router: str | None = None
    robots: str = "sim"
    """``sim``: start the simulated fleet; a backend name, or ``fleet`` (each robot's own backend): start none and
    drive whatever answers on their topics."""
    record: bool = True
    sample_hz: float = 10.0
    start_timeout_s: float = 90.0
    settle_s: float = 0.5
    robot_routers: bool = True
    """With simulated robots: give each robot a router of its own (see the module docstring)."""
    guards: bool = True
    """Start a ``triform guard`` per robot beside its bridge."""
    restart: RestartPolicy | None = None
    """Restart processes that die unasked (``None``: a death ends the run with a :class:`FleetError`)."""
    link_python: str | None = None
    """The Python the processes that open ``rclpy`` robots' links (their bridges and guards) run in, when not this
    one: a ROS 2 environment's."""
    pack: int = 1
    """Robots per agent, bridge and guard process: 1 is a process per robot and role (``agent-ROBOT``); more puts
    the next ``pack`` robots' agents in one process ``agents-K`` (bridges ``bridges-K``, guards ``guards-K``),
    each robot with its own keys and state on the process's session (its own share of it), its report still
    ``agent-ROBOT``."""
    together: bool = False
    """Each robot's agent and bridge in one process (``triform robot``, ``robot-ROBOT`` or packed ``robots-K``) on one
    Zenoh session, so that its control point and command do not cross a router; their reports stay ``agent-ROBOT``
    and ``bridge-ROBOT``. Its guard still runs apart."""
    routers: int = 1
    """Fleet routers, linked to each other as the routers of several machines are (:attr:`router_links`): the robots
    are split among them in order, each robot's bridge, guard and agent (and, simulated, its own router) on its
    site's router. The first is :attr:`router`, where this process's recorder and monitor and the simulated fleet's
    network emulator are."""
    router_links: Literal["chain", "mesh"] = "chain"
    """``chain``: router k links to router k-1; ``mesh``: to every router before it."""
    cuttable_links: bool = False
    """Each link between routers through a :class:`simfleet.world.tcplink.TcpLink` (``FleetRun.links``) that a
    test can cut and restore."""
    interrupted: threading.Event | None = None
    """Set by a signal handler (Ctrl-C, SIGTERM): every wait of the run raises :class:`KeyboardInterrupt` at its next
    turn, so the run ends even when the signal's own exception was raised where it is swallowed (inside a callback
    that Zenoh calls on this thread, or a finalizer)."""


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
    """Reports (``agent-ROBOT``, ``simfleet``, ...) of processes started with one that left none (killed before they
    could write it)."""
    restarts: dict[str, int] = field(default_factory=dict)
    """Restarts of each process after it died unasked (a restarted process reports its last life only)."""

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
    """Remove what an earlier run left in ``out`` (bag, reports, logs, the bridges' latches), so nothing of it is
    counted again."""
    import shutil

    if (out / "bag").exists():
        shutil.rmtree(out / "bag")
    for pattern in ("reports/*.json", "logs/*.log", "logs/pids.json", "state/*.json"):
        for f in out.glob(pattern):
            f.unlink()


def write_fleet_file(fleet: Fleet, path: Path, router: str) -> None:
    """The fleet file every process of a run reads: the formation inline, the router endpoint filled in."""
    import yaml

    data = fleet.as_data()
    data["zenoh"]["router"] = [router]
    data["ops"]["stop_channel"] = True  # the run's router (`triform router --fleet`) holds the stop channel
    if data["timeouts"].get("clock_offset_s") is None and not rehearsed_clock_offsets():
        data["timeouts"]["clock_offset_s"] = 0.0  # every process of the run reads this machine's one clock
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def rehearsed_clock_offsets() -> bool:
    """Whether this run's robots rehearse clocks set apart (``$TRIFORM_CLOCK_OFFSET_S``): then no clock bound holds."""
    import os

    from agent.clock import CLOCK_OFFSET_ENV, parse_offsets

    return any(v != 0.0 for v in parse_offsets(os.environ.get(CLOCK_OFFSET_ENV, "")).values())


def router_listening(log: Path) -> bool:
    """The router's log says it listens (``triform router`` prints ``router ZID listening`` once it does)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return False
    return any(line.startswith("router ") and line.endswith(" listening") for line in text.splitlines())


class FleetRun:
    """A simulated fleet running as separate processes: router, ``simfleet``, a bridge and an agent per robot.

    This process only observes (a :class:`~simfleet.world.recorder.Recorder` and a
    :class:`~simfleet.launch.monitor.Monitor`
    on its own Zenoh session). Use as a context manager: every process ends on the way out.
    """

    def __init__(self, fleet: Fleet, out: Path, options: RunOptions | None = None) -> None:
        self.opt = options or RunOptions()
        self.out = out
        if self.opt.routers < 1:
            raise FleetError(f"routers: {self.opt.routers}; at least 1")
        own = self.opt.robots == "sim" and self.opt.robot_routers
        ports = iter(free_ports((self.opt.routers - (self.opt.router is not None)) + own * len(fleet.robot_names)))
        self.routers = [self.opt.router or f"tcp/127.0.0.1:{next(ports)}"]
        self.routers += [f"tcp/127.0.0.1:{next(ports)}" for _ in range(self.opt.routers - 1)]
        """The fleet routers' endpoints; robots of site k are on ``routers[k]``."""
        self.router = self.routers[0]
        self.links: dict[tuple[int, int], TcpLink] = {}
        """(k, j): the cable router k connects to router j through (with :attr:`RunOptions.cuttable_links`)."""
        clear_run_folder(out)
        self.fleet_file = out / "fleet.yaml"
        write_fleet_file(fleet, self.fleet_file, self.router)
        from agent.fleetfile import load_fleet

        self.fleet = load_fleet(str(self.fleet_file))
        self.reports_dir = out / "reports"
        self.procs = ProcessFleet(out / "logs", restart=self.opt.restart)
        self.robot_routers = {r: f"tcp/127.0.0.1:{next(ports)}" for r in self.fleet.robot_names} if own else {}
        """Each simulated robot's own router endpoint (empty: every process on the fleet's router)."""
        if self.opt.pack < 1:
            raise FleetError(f"pack: {self.opt.pack} robots per process; at least 1")
        names = self.fleet.robot_names
        if self.opt.routers > len(names):
            raise FleetError(f"routers: {self.opt.routers} for {len(names)} robots; at most one router per robot")
        self.site = {r: i * self.opt.routers // len(names) for i, r in enumerate(names)}
        """Each robot's router (index into :attr:`routers`): consecutive robots share one."""
        self.hosts = [names[i : i + self.opt.pack] for i in range(0, len(names), self.opt.pack)]
        """The robots of each agent, bridge and guard process (one each unless packed)."""
        self.restart_events: list[tuple[float, str]] = []
        """(time.monotonic() s, process) of each restart by the supervision."""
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

    def host(self, role: str, robot: str) -> str:
        """The name of the process running ``robot``'s ``role`` (``agent``, ``bridge``, ``guard``, or ``robot``: the
        agent and bridge together, which ``agent`` and ``bridge`` name too with :attr:`RunOptions.together`)."""
        if self.opt.together and role in ("agent", "bridge"):
            role = "robot"
        if self.opt.pack == 1:
            return f"{role}-{robot}"
        k = next(i for i, rs in enumerate(self.hosts) if robot in rs)
        return f"{role}s-{k}"

    def router_of(self, robot: str) -> str | None:
        """Where ``robot``'s bridge, guard and agent connect, when not to the fleet file's router."""
        if robot in self.robot_routers:
            return self.robot_routers[robot]
        return self.routers[self.site[robot]] if self.site[robot] else None

    def _args(self, role: str, robots: list[str] | None = None) -> list[str]:
        args = [role, "--fleet", str(self.fleet_file)]
        if robots is None:
            args += ["--report", str(self.reports_dir / f"{role}.json")]
            args += [a for r, ep in self.robot_routers.items() for a in ("--robot-router", f"{r}={ep}")]
            sites = [(r, self.routers[self.site[r]]) for r in self.robot_routers if self.site[r]]
            return args + [a for r, ep in sites for a in ("--site-router", f"{r}={ep}")]
        if self.opt.pack == 1 and role != "robot":
            (robot,) = robots
            args += ["--report", str(self.reports_dir / f"{role}-{robot}.json"), "--robot", robot]
        else:
            args += ["--report-dir", str(self.reports_dir)] + [a for r in robots for a in ("--robot", r)]
        if role in ("bridge", "robot"):
            args += ["--state-dir", str(self.out / "state")]
        if self.opt.pack == 1:
            ep = self.router_of(robots[0])
            return args + (["--connect", ep] if ep is not None else [])
        return args + [a for r in robots if (ep := self.router_of(r)) for a in ("--robot-router", f"{r}={ep}")]

    def expected_reports(self) -> list[str]:
        """The report of every process started with one: ``simfleet``, and ``ROLE-ROBOT`` for each robot hosted."""
        out = []
        for name, p in self.procs.procs.items():
            if "--report" in p.args:
                out.append(name)
            elif "--report-dir" in p.args:
                roles = ("agent", "bridge") if p.group == "robot" else (p.group,)
                hosted = [a for flag, a in zip(p.args, p.args[1:], strict=False) if flag == "--robot"]
                out += [f"{role}-{a}" for a in hosted for role in roles]
        return out

    def _observe_odometry(self, rx: Received) -> None:
        from agent import codec

        with contextlib.suppress(CodecError):
            self.monitor.on_odometry(rx.key, codec.decode_odometry(rx.payload))

    def _observe_map_pose(self, rx: Received) -> None:
        from agent import codec

        source = self.fleet.pose(self.fleet.robot_names[self.monitor.map_keys[rx.key]])
        if source.ros_type is not None:
            with contextlib.suppress(CodecError):
                self.monitor.on_message(rx.key, source.ros_type, codec.deserialize(rx.payload, source.ros_type))

    def _observe_pose(self, rx: Received) -> None:
        from agent import codec, keys

        with contextlib.suppress(CodecError):
            msg = codec.decode(rx.payload, codec.ControlPoint)
            if rx.key == keys.pose(self.fleet.name, msg.robot):  # a robot speaks for itself only
                self.monitor.on_message(rx.key, codec.ControlPoint.TYPENAME, msg)

    def router_name(self, k: int) -> str:
        """The process name of fleet router ``k``: ``router``, then ``router-1``, ``router-2``, ..."""
        return "router" if k == 0 else f"router-{k}"

    def linked_to(self, k: int) -> list[int]:
        """The routers router ``k`` connects to (:attr:`RunOptions.router_links`)."""
        if k == 0:
            return []
        return list(range(k)) if self.opt.router_links == "mesh" else [k - 1]

    def start_router(self) -> None:
        """Start the routers, each after those it links to, and wait for each one's own word that it listens, or its
        death (a bind failure ends it at once).

        Its log line, not a TCP connect: a connect to an address that is not this machine's may be answered by
        whatever lies on the way, and a router that cannot bind exits within a second.
        """
        for k, ep in enumerate(self.routers):
            args = ["router", "--listen", ep, "--fleet", str(self.fleet_file)]
            for j in self.linked_to(k):
                target = self.routers[j]
                if self.opt.cuttable_links:
                    host, port = target.split("/", 1)[1].rsplit(":", 1)
                    link = self.links[(k, j)] = TcpLink((host, int(port))).__enter__()
                    target = link.endpoint
                args += ["--connect", target]
            p = self.procs.start(self.router_name(k), "router", args)
            end = time.monotonic() + self.opt.start_timeout_s
            while not router_listening(p.log):
                self.check_interrupted()
                if not p.running:
                    self.procs.check_alive()
                if time.monotonic() >= end:
                    raise FleetError(f"the router did not listen on {ep} within {self.opt.start_timeout_s:g} s")
                time.sleep(0.05)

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
            self.recorder = Recorder(self.out / "bag", self.fleet, self.transport, scene=True)
            self.recorder.add_listener(self.monitor.on_message)
        else:
            # one subscription for every robot (zenoh-python gives each its own thread), only to the monitor's source
            if self.monitor.pose_source == "odom":
                self.transport.subscribe(keys.odom("*"), self._observe_odometry)
            else:
                self.transport.subscribe(keys.pose(self.fleet.name, "*"), self._observe_pose)
            for key in self.monitor.map_keys:
                self.transport.subscribe(key, self._observe_map_pose)
        self.transport.watch_liveliness(keys.all_alive(self.fleet.name), self.monitor.on_alive)
        if self.opt.robots == "sim":
            self.procs.start("simfleet", "sim", self._args("simfleet"))
            self.wait_until(
                lambda: self.monitor.alive_count("/alive/sim") == 1, self.opt.start_timeout_s, "simfleet", sample=False
            )
            for r, ep in self.robot_routers.items():
                host, port = ep.split("/", 1)[1].rsplit(":", 1)
                if not wait_port(host, int(port), self.opt.start_timeout_s):
                    raise FleetError(f"the router of {r} did not listen on {ep} within {self.opt.start_timeout_s:g} s")
        roles = ["bridge", *(["guard"] if self.opt.guards else []), "agent"]
        started = ["robot", *roles[1:-1]] if self.opt.together else roles
        for role in started:
            for robots in self.hosts:
                rclpy = role != "agent" and any(self.fleet.robot(r).backend == "rclpy" for r in robots)
                python = self.opt.link_python if rclpy else None
                self.procs.start(self.host(role, robots[0]), role, self._args(role, robots), python)
        n = len(self.fleet.robot_names)
        self.wait_until(
            lambda: all(self.monitor.alive_count(f"/alive/{role}") == n for role in roles),
            self.opt.start_timeout_s,
            f"every {', '.join(roles)}",
            sample=False,
        )

    def check_interrupted(self) -> None:
        """Raise :class:`KeyboardInterrupt` once :attr:`RunOptions.interrupted` is set."""
        if self.opt.interrupted is not None and self.opt.interrupted.is_set():
            raise KeyboardInterrupt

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
            self.check_interrupted()
            for name in self.procs.supervise():
                self.restart_events.append((time.monotonic(), name))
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
        """Stop agents, guards, then bridges (each sends zero as it exits), then the robots; close the bag; stop the
        router; gather the reports."""
        if self._result is not None:
            return self._result
        for group in ("agent", "guard", "robot", "bridge", "sim"):
            self.procs.stop_group(group)
        time.sleep(self.opt.settle_s)
        if self.recorder is not None:
            self.recorder.close()
        t, pose, points = self.monitor.trajectory()
        rec = self.recorder
        received = rec.received() if rec else {}
        recorded = rec.recorded() if rec else {}
        malformed = rec.malformed() if rec else {}
        own = self.transport.published() if self.transport is not None else {}
        if self.transport is not None:
            self.transport.close()
        self.procs.stop_all()
        # what this process put itself (the leader of a moving scenario) is counted like every other process's
        reports: dict[str, Any] = {"launcher": {"published": own}} if own else {}
        for f in sorted(self.reports_dir.glob("*.json")):
            with contextlib.suppress(OSError, ValueError):
                reports[f.stem] = json.loads(f.read_text())
        unreported = sorted(n for n in self.expected_reports() if n not in reports)
        self._result = RunResult(
            t, pose, points, reports, received, recorded, malformed, rec.path if rec else None, unreported,
            self.procs.restarts(),
        )  # fmt: skip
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
            for link in self.links.values():
                link.close()
