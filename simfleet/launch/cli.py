"""``triform simfleet`` (simulated TurtleBot3s + network emulator, one process) and ``triform fleet up`` (the demo)."""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer

from agent.cli_options import FleetOption, ReportOption, SafetyOption
from agent.defaults import MAX_DURATION_S

Robots = Literal["sim", "ros2dds", "rmw_zenoh", "dds", "rclpy", "fleet"]

if TYPE_CHECKING:
    import threading
    from collections.abc import Callable

    from agent.fleetfile import Fleet
    from agent.formation import Formation
    from agent.reference import Reference
    from agent.transport import Transport
    from simfleet.launch.fleet import FleetRun, RunResult
    from simfleet.sim.engine import SimResult
    from simfleet.world.scenario import Scenario


def run_simfleet(
    fleet_name: str,
    connect: list[str] | None,
    report: Path | None,
    robot_routers: dict[str, str] | None = None,
    site_routers: dict[str, str] | None = None,
) -> None:
    """Every robot of the fleet at the ROS level, and the network emulator when ``network.emulated``.

    ``robot_routers`` (robot name -> endpoint): robots whose Zenoh side is a router of their own there, linked to
    the fleet's router or to their ``site_routers`` entry (:class:`simfleet.world.robots.SimFleetRobots`).
    """
    from agent.fleetfile import load_fleet
    from agent.process import run_node
    from agent.zconfig import node_config

    fleet = load_fleet(fleet_name)
    started = time.monotonic()
    cfg = node_config(fleet.spec.zenoh, connect, source=fleet.source)
    run_node("simfleet", cfg, lambda t: SimFleetNode(fleet, t, started, robot_routers, site_routers), report)


MAX_ODOM_SLOTS = 8
"""Instants per odometry period at which the simulated robots publish, in turn."""


class SimFleetNode:
    """The simulated robots (odometry at ``odom_hz``) and the network emulator (status at ``status_hz``)."""

    def __init__(
        self,
        fleet: Fleet,
        transport: Transport,
        started: float,
        robot_routers: dict[str, str] | None = None,
        site_routers: dict[str, str] | None = None,
    ) -> None:
        from agent import keys
        from agent.runner import Periodic
        from simfleet.world.network import NetworkEmulator
        from simfleet.world.robots import SimFleetRobots

        s = fleet.spec
        self.t, self.started = transport, started
        self.robots = SimFleetRobots(fleet, transport, robot_routers, site_routers)
        self.net = NetworkEmulator(fleet, transport) if s.network.emulated else None
        transport.token(keys.sim_alive(fleet.name))
        # Each robot's odometry at odom_hz, the robots spread over the period (as independent robots are) instead
        # of all at one instant: a burst of every robot's chain at once would queue on the cores.
        self.slots = min(len(fleet.robot_names), MAX_ODOM_SLOTS)
        self.status_every = self.slots * max(1, round(s.rates.odom_hz / s.rates.status_hz))
        self.loop = Periodic(s.rates.odom_hz * self.slots)

    def run(self, stop: threading.Event) -> None:
        """Tick until ``stop``; then deliver what the emulator still holds and publish its last status."""
        net = self.net

        def tick(n: int) -> None:
            self.robots.tick(n % self.slots, self.slots)
            if net is not None and n % self.status_every == 0:
                net.publish_status()

        self.loop.run(tick, stop)
        if net is not None:
            net.flush()
            net.publish_status()

    def report(self) -> dict[str, Any]:
        from agent.process import cpu_seconds

        t, net = self.t, self.net
        out: dict[str, Any] = {
            "role": "simfleet",
            "published": {**t.published(), **self.robots.published()},
            "received": {**t.received(), **self.robots.received()},
            "robots": self.robots.counters(),
            "loop": self.loop.stats.as_dict(),
            "cpu_s": cpu_seconds(),
            "wall_s": time.monotonic() - self.started,
        }
        if net is not None:
            out["network"] = {"totals": vars(net.totals()), "links": net.per_link(), "unknown": net.unknown_sender}
        return out

    def close(self) -> None:
        """Close the robots' own routers; the emulator's thread ended with its flush, the rest goes with the session."""
        self.robots.close()


def fleet_from_scenario(name: str) -> Fleet:
    """The fleet of a ``triform sim`` scenario's unicycle version: robots ``tb3_0..``, TwistStamped, of the
    scenario's ``robot.turtlebot3`` model, else Burgers (the smaller TurtleBot3: the paper's starts, 0.4 m apart
    at the closest, are outside two Burgers' clearance, not two Waffle Pis').

    A holonomic scenario becomes unicycles with the paper's real-robot settings (L = 0.05 m, 0.2 m/s, 0.9 rad/s).
    """
    from agent.fleetfile import build_fleet
    from simfleet.world.scenario import load_scenario

    sc = load_scenario(name)
    rob = sc.robot
    unicycle = rob.model == "unicycle"
    name = "".join(ch if ch.isalnum() else "_" for ch in sc.name).strip("_") or "fleet"
    data: dict[str, Any] = {
        "name": name if name[0].isalpha() else f"f_{name}",
        "scenario": sc.name,
        "description": f"the fleet of scenario {sc.name} ({'as given' if unicycle else 'its unicycle version'})",
        "formation": sc.formation.to_spec(),
        "shapes": [] if sc.reshape_to is None else [sc.reshape_to.to_spec()],
        "control": {"L": rob.L, "v_max": rob.v_max if unicycle else 0.2, "w_max": rob.w_max if unicycle else 0.9},
        "robots": [
            {"name": f"tb3_{i}", "model": rob.turtlebot3 or "burger", "start": [float(x) for x in pose]}
            for i, pose in enumerate(sc.start_pose)
        ],
    }
    return build_fleet(data, f"{sc.source} (as a fleet)")


def resolve_fleet(name: str) -> Fleet:
    """The fleet of ``name``: a path to a fleet file or a scenario, or the name of one in ``configs/``.

    A file is a fleet file when it holds ``robots`` and a scenario otherwise; a name is looked for in
    ``configs/fleets`` first, then in ``configs/scenarios``.
    """
    return resolve_run(name)[0]


def resolve_run(name: str) -> tuple[Fleet, Scenario | None]:
    """:func:`resolve_fleet`, and the scenario ``name`` is, if it is one (``None`` for a fleet file)."""
    from agent.errors import ConfigError
    from agent.files import read_yaml_documents
    from agent.fleetfile import build_fleet, find_fleet_file, load_fleet
    from simfleet.world.scenario import load_scenario, resolve_config

    path = Path(name)
    if path.exists() and not path.is_dir():
        docs = read_yaml_documents(path, ConfigError)
        is_fleet = len(docs) == 1 and isinstance(docs[0], dict) and "robots" in docs[0]
        if is_fleet:
            return build_fleet(docs[0], str(path), path.parent), None
        return fleet_from_scenario(name), load_scenario(name)
    if find_fleet_file(name) is not None:
        return load_fleet(name), None
    try:
        scenario = resolve_config(name, "scenarios")
    except ConfigError:
        where = "neither a file, nor a fleet in configs/fleets, nor a scenario in configs/scenarios"
        raise ConfigError(name, [where]) from None
    return fleet_from_scenario(str(scenario)), load_scenario(str(scenario))


def with_faults(fleet: Fleet, loss: float | None, latency: float | None, jitter: float | None) -> Fleet:
    """``fleet`` with its default link faults replaced where given (validated like the file)."""
    from agent.fleetfile import build_fleet

    if loss is None and latency is None and jitter is None:
        return fleet
    data = fleet.as_data()
    d = data["network"]["default"]
    for key, v in (("loss", loss), ("latency_s", latency), ("jitter_s", jitter)):
        if v is not None:
            d[key] = v
    return build_fleet(data, fleet.source)


def with_backend(fleet: Fleet, backend: str) -> Fleet:
    """``fleet`` with every robot on ``backend`` (``fleet``: its own) and agents listening to each other directly
    (no emulator)."""
    from agent.fleetfile import build_fleet

    data = fleet.as_data()
    for r in data["robots"]:
        r["backend"] = r["backend"] if backend == "fleet" else backend
    data["network"]["emulated"] = False
    return build_fleet(data, fleet.source)


def sim_twin(fleet: Fleet, duration_s: float) -> SimResult:
    """``triform sim`` of the same fleet in one process: unicycles with the first robot's limits and the largest
    body among the robots' models, the fleet's safety settings, at 20 Hz."""
    from agent.defaults import ROBOT_MODELS
    from simfleet.sim.engine import run_scenario
    from simfleet.world.scenario import build_scenario

    v_max, w_max = fleet.limits(fleet.robot_names[0])
    body = max((r.model for r in fleet.spec.robots), key=lambda m: ROBOT_MODELS[m].footprint_m)
    pose = fleet.start_pose
    robot = {"model": "unicycle", "L": fleet.spec.control.L, "v_max": v_max, "w_max": w_max, "turtlebot3": body}
    sc = build_scenario(
        {
            "name": f"{fleet.name}-sim",
            "formation": fleet.formation.to_spec(),
            "robot": robot,
            "safety": fleet.spec.safety.model_dump(mode="json"),
            "start": {"positions": pose[:, :2].tolist(), "headings": pose[:, 2].tolist()},
            "duration": max(duration_s, 1.0),
            "dt": 0.05,
        },
        f"{fleet.source} (sim twin)",
    )
    return run_scenario(sc)


def message_check(res: RunResult) -> dict[str, Any]:
    """Published (processes' own counts) against received by the recorder and written to the bag, per key."""
    pub = res.published()
    return {
        "published": sum(pub.values()),
        "received": sum(res.received.values()),
        "recorded": sum(res.recorded.values()),
        "malformed_seen": sum(res.malformed.values()),
        "missing": res.missing(),
        "unreported": res.unreported,
        "complete": not res.missing() and not res.unreported,
        "keys": len(pub),
    }


def network_counts(res: RunResult) -> dict[str, Any]:
    sim = res.reports.get("simfleet", {})
    net = sim.get("network")
    return {"emulated": net is not None, **(net or {})}


def fleet_safety(fleet: Fleet, res: RunResult) -> dict[str, Any]:
    """The summary's clearance fields of a run (every pair's own clearance and bodies, from the observed
    odometry), and what the agents' filters did."""
    import numpy as np

    from agent.defaults import ROBOT_MODELS
    from simfleet.sim.summary import clearance_metrics

    names = fleet.robot_names
    iu, ju = np.triu_indices(len(names), 1)
    radius = [ROBOT_MODELS[fleet.robot(n).model].footprint_m for n in names]
    clearance = np.array([fleet.clearance(names[i], names[j]) for i, j in zip(iu, ju, strict=True)])
    bodies = np.array([radius[i] + radius[j] for i, j in zip(iu, ju, strict=True)])
    out = clearance_metrics(res.points, clearance, res.pose[..., :2], bodies)
    agents = [r["counters"] for k, r in res.reports.items() if k.startswith("agent-") and "counters" in r]
    for field, key in (("filter_active", "safety_active_steps"), ("filter_infeasible", "safety_infeasible_steps"),
                       ("escapes", "deadlock_escapes")):  # fmt: skip
        out[key] = sum(int(c.get(field, 0)) for c in agents)
    return out


def live_table(run: FleetRun, started: float, timeout_s: float) -> Any:
    from rich.table import Table

    m = run.monitor
    err = m.last_error()
    tab = Table(title=f"fleet {run.fleet.name}: {len(run.fleet.robot_names)} robots", show_header=False)
    tab.add_row("time (s)", f"{time.monotonic() - started:6.1f} / {timeout_s:g}")
    tab.add_row(
        "shape error (m)", "waiting for odometry" if err is None else f"{err:.4f} (tolerance {m.tolerance:.4f})"
    )
    tab.add_row("held (s)", f"{m.held_for():.1f} / {run.fleet.spec.run.hold_s:g}")
    tab.add_row("messages seen", str(m.messages))
    states = [st.state for st in m.agent_status.values()]
    from agent.codec import AGENT_STATES

    tab.add_row("agents", ", ".join(f"{AGENT_STATES[s]}: {states.count(s)}" for s in sorted(set(states))) or "-")
    ns = m.network_status
    if ns is not None:
        tab.add_row(
            "network", f"passed {ns.passed}, dropped {ns.dropped}, delayed {ns.delayed}, duplicated {ns.duplicated}"
        )
    tab.add_row("restarts", restarts_line(run))
    return tab


def restarts_line(run: FleetRun) -> str:
    """``NAME xN`` for each process restarted so far, and how long ago the last restart was (``-``: none)."""
    restarted = {n: k for n, k in run.procs.restarts().items() if k}
    if not restarted:
        return "-"
    last_t, last = run.restart_events[-1] if run.restart_events else (time.monotonic(), "")
    names = ", ".join(f"{n} x{k}" for n, k in sorted(restarted.items()))
    return f"{sum(restarted.values())}: {names} (last {last}, {time.monotonic() - last_t:.0f} s ago)"


def check_output_folder(out: Path) -> None:
    """Make ``out`` (and its parents) or find it there and writable; :class:`ConfigError` saying why not."""
    import os

    from agent.errors import ConfigError

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", [f"{out}: cannot make this folder: {exc.strerror or exc}"]) from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError("--out", [f"{out}: this folder is not writable"])


def check_router_endpoint(router: str) -> None:
    """``--router`` as a Zenoh endpoint (``tcp/HOST:PORT``); :class:`ConfigError` naming the problem."""
    from agent.errors import ConfigError
    from agent.zconfig import check_endpoint

    try:
        check_endpoint(router)
    except ValueError as exc:
        raise ConfigError("--router", [str(exc)]) from None


PROCESS_MB = 120.0
"""Memory (MB) one process of a fleet run takes: a Python interpreter with Zenoh and NumPy. Measured resident
while fleets of ``exp1-square-line`` ran: 100-155 MB for an agent, a bridge or a guard, 105-150 MB for the
router, 170 MB for the simulated fleet."""
PROCESSES_PER_ROBOT = 3
"""An agent, a bridge and a guard (each hosting several robots when packed)."""
NODE_MB = 3.0
"""Memory (MB) each further robot adds to a process that hosts several: its Zenoh session and its state. Measured
resident: an agent process 108 MB with one robot and 107 MB with four, a bridge 107 and 112 MB."""
CORES_PER_ROBOT = {True: 0.035, False: 0.023}
"""Cores (fraction of one) each robot takes at 20 Hz, with simulated robots (``True``) or real ones: agent 0.8%,
bridge 1.3%, guard 0.2% of a core, the simulated fleet 1.1% and the router 0.2% per robot, measured at 48 robots
packed six per process (``bench/bench_runtime.py --sizes 48 --pack 6``, docs/runtime.md) on a machine that gave
them less than they asked for: a floor, not an estimate."""
PACK_ABOVE = 24
"""``fleet up`` runs a process per robot and role up to this many robots, and packs them above it."""
PROCESSES_PER_CORE = 10
"""``fleet up`` runs a process per robot and role while the fleet's agents, bridges and guards are at most this
many processes per core: the figure 3 hexagon's 18 on 2 cores kept every pair at its clearance, ten robots' 30 did
not, their agents starved (docs/safety.md, "Ten robots through the runtime")."""
PACKED_HOSTS = 8
"""Above :data:`PACK_ABOVE` robots, at most this many agent (and bridge, and guard) processes: on a machine of a
few cores, hundreds of interpreters spend the CPU on themselves rather than on the robots."""


def available_memory_mb() -> float | None:
    """``MemAvailable`` of ``/proc/meminfo`` (MB), ``None`` where there is none (not Linux)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def rclpy_python(ros_python: str | None) -> str:
    """The Python (``ros_python``, default this one) the ``rclpy`` robots' bridges run in, once it imports rclpy
    and triform; :class:`FleetError` (how to get rclpy) otherwise."""
    import subprocess
    import sys

    from bridge.rclpy_link import INSTALL_HINT
    from simfleet.errors import FleetError
    from simfleet.launch.processes import child_env

    python = ros_python or sys.executable
    try:
        done = subprocess.run(
            [python, "-c", "import rclpy, geometry_msgs.msg, nav_msgs.msg, triform.cli"],
            env=child_env(), capture_output=True, timeout=60, check=False,
        )  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise FleetError(f"--ros-python {python}: {exc}") from None
    if done.returncode != 0:
        why = (done.stderr.decode(errors="replace").strip().splitlines() or ["?"])[-1]
        raise FleetError(f"{python} cannot run an rclpy bridge ({why}); {INSTALL_HINT}, or give --ros-python")
    return python


def fleet_memory_mb(n_robots: int, simulated: bool, pack: int = 1) -> tuple[int, float]:
    """Processes and memory (MB) of ``fleet up`` for ``n_robots`` robots, ``pack`` robots per agent, bridge and
    guard process: the router, the simulated fleet (if ``simulated``), and those processes."""
    hosts = -(-n_robots // pack)
    n_procs = PROCESSES_PER_ROBOT * hosts + (2 if simulated else 1)
    return n_procs, n_procs * PROCESS_MB + PROCESSES_PER_ROBOT * (n_robots - hosts) * NODE_MB


def machine_cores(cores: int | None = None) -> int:
    """``cores`` if given, else this machine's (``os.cpu_count()``, at least 1)."""
    import os

    return (os.cpu_count() or 1) if cores is None else cores


def check_fleet_fits(
    n_robots: int, simulated: bool, available_mb: float | None = None, pack: int = 1, cores: int | None = None
) -> None:
    """:class:`FleetError` when ``fleet up``'s processes for ``n_robots`` robots would not fit in memory, or would
    need more cores than this machine has (:data:`CORES_PER_ROBOT`): a starved fleet is a fleet whose messages are
    late, and late messages are what the safety filter can least afford.

    ``available_mb`` (MB): default :func:`available_memory_mb`; unknown means no check. ``pack``: robots per
    agent, bridge and guard process. ``cores``: default ``os.cpu_count()``.
    """

    from simfleet.errors import FleetError

    n_procs, need = fleet_memory_mb(n_robots, simulated, pack)
    have = available_memory_mb() if available_mb is None else available_mb
    if have is not None and need > have:
        per = "" if pack == 1 else f" ({pack} robots per agent, bridge or guard process)"
        raise FleetError(
            f"{n_robots} robots need {n_procs} processes of about {PROCESS_MB:g} MB each{per}, {need / 1024:.1f} GB, "
            f"and this machine has {have / 1024:.1f} GB available: run fewer robots, or the fleet on its robots "
            "(triform deploy render)"
        )

    have_cores = machine_cores(cores)
    need_cores = n_robots * CORES_PER_ROBOT[simulated]
    if need_cores > have_cores:
        raise FleetError(
            f"{n_robots} robots need at least {need_cores:.1f} cores ({CORES_PER_ROBOT[simulated] * 100:g}% of a core "
            f"each, measured) and this machine has {have_cores}: run fewer robots, or the fleet on its robots "
            "(triform deploy render)"
        )


def choose_pack(n_robots: int, simulated: bool, available_mb: float | None = None, cores: int | None = None) -> int:
    """Robots per agent, bridge and guard process for ``fleet up``. Up to :data:`PACK_ABOVE` robots: 1 while that
    keeps :data:`PROCESSES_PER_CORE` of the fleet's processes per core or fewer (``cores``: default
    ``os.cpu_count()``), else as many as put one process per role on each core. Above: the fewest that keep
    :data:`PACKED_HOSTS` processes per role or fewer and fit in memory (``available_mb``, MB: default
    :func:`available_memory_mb`)."""
    if n_robots <= PACK_ABOVE:
        have_cores = machine_cores(cores)
        if n_robots * PROCESSES_PER_ROBOT <= PROCESSES_PER_CORE * have_cores:
            return 1
        return -(-n_robots // have_cores)
    have = available_memory_mb() if available_mb is None else available_mb
    pack = -(-n_robots // PACKED_HOSTS)
    while pack < n_robots and have is not None and fleet_memory_mb(n_robots, simulated, pack)[1] > have:
        pack += 1
    return pack


def choose_placement(
    n_robots: int, simulated: bool, pack: int | None = None, together: bool | None = None, cores: int | None = None
) -> tuple[int, bool]:
    """``fleet up``'s robots per process and whether each robot's agent and bridge share one: ``pack`` as given or
    :func:`choose_pack`; ``together`` as given, else together exactly where :func:`choose_pack` packs a fleet of up
    to :data:`PACK_ABOVE` robots onto the cores (the placement that kept ten robots' clearance on 2 cores,
    docs/safety.md)."""
    if pack is None:
        pack = choose_pack(n_robots, simulated, cores=cores)
        if together is None:
            together = pack > 1 and n_robots <= PACK_ABOVE
    return pack, bool(together)


def fleet_up(
    name: str,
    out: Path,
    *,
    loss: float | None = None,
    latency: float | None = None,
    jitter: float | None = None,
    timeout_s: float | None = None,
    router: str | None = None,
    progress: bool = True,
    robots: str = "sim",
    safety: bool = True,
    foxglove: int | None = None,
    ros_python: str | None = None,
    pack: int | None = None,
    interrupted: threading.Event | None = None,
    routers: int = 1,
    router_links: Literal["chain", "mesh"] = "chain",
    together: bool | None = None,
) -> dict[str, Any]:
    """The demo: run the fleet as processes until the formation holds or the timeout; write the outputs.

    ``robots``: ``sim`` starts the simulated fleet; ``ros2dds``, ``rmw_zenoh``, ``dds`` or ``rclpy`` starts no robots
    and drives whatever answers on those topics (real TurtleBot3s, or ``triform dds-robots``) through that backend;
    ``fleet`` likewise, each robot through the backend its fleet file gives it.
    ``safety=False`` runs every agent without the safety filter (the fleet file every process reads says so).
    ``foxglove``: serve the Foxglove view (``triform watch``) on this port while the fleet runs.
    ``ros_python``: with ``robots="rclpy"``, the Python of a ROS 2 environment the bridges and guards run in
    (default: this one); :func:`rclpy_python` checks it has rclpy before anything starts.
    ``pack``: robots per agent, bridge and guard process (``None``: :func:`choose_pack`).
    ``interrupted``: an event a signal handler sets; the run ends (:class:`KeyboardInterrupt`) at its next wait.
    ``routers``: fleet routers linked as ``router_links`` says, the robots split among them
    (:attr:`simfleet.launch.fleet.RunOptions.routers`).
    ``together``: each robot's agent and bridge in one process (``triform robot``, :attr:`RunOptions.together`);
    ``None``: together where :func:`choose_pack` packs a fleet of up to :data:`PACK_ABOVE` robots onto the cores.
    """
    from rich.console import Console
    from rich.live import Live

    from simfleet.launch.fleet import FleetRun, RestartPolicy, RunOptions
    from simfleet.sim.summary import summarize, write_run_outputs

    check_output_folder(out)
    if router is not None:
        check_router_endpoint(router)
    fleet, scenario = resolve_run(name)
    fleet = with_faults(fleet, loss, latency, jitter)
    move = None if scenario is None or scenario.move is None else scenario.move
    reshape_to = None if scenario is None else scenario.reshape_to
    if move is not None and reshape_to is not None:
        from agent.errors import ConfigError

        raise ConfigError(fleet.source, ["give move or reshape, not both (fleet up runs one of them)"])
    if robots != "sim":
        fleet = with_backend(fleet, robots)
    if not safety:
        fleet = fleet.with_safety(False)
    n = len(fleet.robot_names)
    pack, together = choose_placement(n, robots == "sim", pack, together)
    check_fleet_fits(n, robots == "sim", pack=pack)
    uses_rclpy = robots != "sim" and any(fleet.robot(r).backend == "rclpy" for r in fleet.robot_names)
    link_python = rclpy_python(ros_python) if uses_rclpy else None
    timeout = timeout_s if timeout_s is not None else fleet.spec.run.timeout_s
    console = Console(stderr=True)
    formed = False
    with (
        FleetRun(
            fleet,
            out,
            RunOptions(
                router=router,
                robots=robots,
                restart=RestartPolicy(),
                link_python=link_python,
                pack=pack,
                interrupted=interrupted,
                routers=routers,
                router_links=router_links,
                together=together,
            ),
        ) as run,
        contextlib.ExitStack() as views,  # the view ends before the run's transport does
    ):
        if foxglove is not None and run.transport is not None:
            from bridge.watch import serve

            view = serve(run.fleet, run.transport, port=foxglove)
            views.callback(view.close)
            console.print(f"Foxglove view on {view.url}")
        started = time.monotonic()  # every process is up
        led = None
        shaped: dict[str, Any] | None = None
        with contextlib.ExitStack() as shown:
            tick: Callable[[], None] | None = None
            if progress:
                live = shown.enter_context(
                    Live(live_table(run, started, timeout), console=console, refresh_per_second=4)
                )
                tick = lambda: live.update(live_table(run, started, timeout))  # noqa: E731

            if reshape_to is not None:
                assert scenario is not None and scenario.reshape_at_s is not None
                shaped = reshape_formation(run, reshape_to, started + scenario.reshape_at_s, timeout, tick)
                left = max(0.0, started + timeout - time.monotonic())
                formed = "error" not in shaped and run.wait_until(run.formed, left, tick=tick)
            else:
                formed = run.wait_until(run.formed, timeout, tick=tick)
            if formed and move is not None:
                led = lead_formation(run, move.reference(timeout), tick)
        res = run.finish()
    if res.t.size == 0:
        from simfleet.errors import FleetError

        raise FleetError(f"no odometry was observed from every robot; logs in {out / 'logs'}")
    from agent.metrics import shape_error

    final = fleet.formation if reshape_to is None or shaped is None or "error" in shaped else reshape_to
    twin_summary = None
    if final is fleet.formation:  # the twin runs one formation from the start; a reshaped run has none to match
        twin = sim_twin(fleet, float(res.t[-1]))
        twin_summary = {
            "final_shape_error": float(shape_error(twin.points[-1], fleet.formation.targets)),
            "shape_error_vs_fleet": float(shape_error(res.points[-1], twin.points[-1])),
        }
    extra: dict[str, Any] = {}
    if shaped is not None:
        extra["reshape"] = shaped
        if "at_s" in shaped:
            phases = [(0, fleet.formation, 0.0), (shaped["version"], final, shaped["at_s"])]
            from simfleet.sim.summary import version_summary

            extra["versions"] = version_summary(res.t, res.points, phases, fleet.spec.run.shape_tolerance)
    s = summarize(
        scenario=fleet.spec.scenario or fleet.name,
        method="proposed",
        robot_model="unicycle",
        formation=final,
        t=res.t,
        points=res.points,
        tolerance=run.monitor.tolerance,
        fleet=fleet.name,
        stopped_because="formation held" if formed else "timeout",
        network=network_counts(res),
        messages=message_check(res),
        latency_s=latency_summary(res, started),
        processes={k: {"cpu_s": v.get("cpu_s"), "wall_s": v.get("wall_s")} for k, v in res.reports.items()},
        restarts=res.restarts,
        placement={"robots_per_process": pack, "agent_and_bridge": "together" if together else "apart"},
        sim_twin=twin_summary,
        reference=None if led is None else led[0],
        leader=None if led is None else led[1],
        **fleet_safety(fleet, res),
        **extra,
    )
    write_run_outputs(
        out,
        s,
        final,
        res.t,
        res.points,
        res.pose,
        title=f"{fleet.name}: {n} {placement_words(pack, together)} over Zenoh, {s.outcome}",
    )
    return s.model_dump()


def placement_words(pack: int, together: bool) -> str:
    """How a run's robots were placed in processes, for its figure's title (after the number of robots)."""
    if together:
        return "agent-and-bridge processes" if pack == 1 else f"agents and bridges, {pack} robots per process"
    return "agent + bridge process pairs" if pack == 1 else f"agents + bridges, {pack} per process"


def reshape_formation(
    run: FleetRun, formation: Formation, at_mono_s: float, timeout_s: float, tick: Callable[[], None] | None = None
) -> dict[str, Any]:
    """At ``time.monotonic()`` ``at_mono_s`` once the first formation has held (or ``timeout_s`` later whatever it
    does), take the running fleet of ``run`` to ``formation`` as ``triform fleet shape`` does (the monitor samples
    meanwhile); from then on the monitor measures against it. Returns the reshape's report: its version, when (s,
    the monitor's time) it was first put, when every agent took it."""
    import threading as th

    from bridge.shape import reshape, summary

    transport = run.transport
    if transport is None:
        return {"error": "no transport"}
    run.wait_until(
        lambda: time.monotonic() >= at_mono_s and run.formed(),
        max(0.0, at_mono_s - time.monotonic()) + timeout_s,
        tick=tick,
    )
    out: dict[str, Any] = {"formation": formation.name}

    def put() -> None:
        try:
            res = reshape(run.fleet, formation, transport, None, timeout_s=min(timeout_s, 30.0), wait_s=10.0)
            out.update(summary(res), sent_mono_s=res.sent_mono_ns / 1e9)
        except Exception as exc:  # reported in the summary; the run's outputs are still written
            out["error"] = str(exc)

    worker = th.Thread(target=put, name="reshape", daemon=True)
    worker.start()
    run.wait_until(lambda: not worker.is_alive(), 60.0, tick=tick)
    if "sent_mono_s" in out:
        out["at_s"] = run.monitor.time_of(out.pop("sent_mono_s"))
        run.monitor.set_formation(formation)
    return out


def lead_formation(
    run: FleetRun, ref: Reference, tick: Callable[[], None] | None = None
) -> tuple[Reference, dict[str, Any]] | None:
    """Lead the formed fleet of ``run`` along ``ref`` (a scenario's ``move``) as ``triform fleet move`` does, from
    now on (the scenario's ``start_s`` is for ``sim``, where nothing says when the shape has formed); the
    monitor samples meanwhile. Returns the leader as the summary measures it (started at the monitor's time) and
    the leader's report."""
    import dataclasses
    import threading as th

    from bridge.move import SETTLE_S, run_move

    transport = run.transport
    if transport is None:
        return None
    ref = dataclasses.replace(ref, start_s=0.0)
    out: dict[str, Any] = {}

    def lead() -> None:
        try:
            out.update(run_move(run.fleet, ref, transport, run.fleet.spec.rates.agent_hz))
        except Exception as exc:  # reported in the summary; the run's outputs are still written
            out["error"] = str(exc)

    started = run.monitor.t[-1] if run.monitor.t else 0.0
    worker = th.Thread(target=lead, name="leader", daemon=True)
    worker.start()
    run.wait_until(lambda: not worker.is_alive(), ref.duration_s + SETTLE_S + 30.0, tick=tick)
    return dataclasses.replace(ref, start_s=started), out


STARTUP_S = 2.0
"""Seconds after every process is up whose latencies the summary leaves out: the first commands come while the
processes still warm up (first law evaluations, Zenoh routes) and compete with each other for the CPU."""


def latency_summary(res: RunResult, up_s: float | None = None) -> dict[str, float | int | None]:
    """p50, p99 (s) and count of every bridge's odometry-in -> cmd_vel-out latencies, leaving out those whose
    odometry arrived before ``up_s + STARTUP_S`` (``up_s``: ``time.monotonic()`` when every process was up; one
    machine's processes share that clock). ``up_s=None`` keeps them all."""
    import numpy as np

    after = -np.inf if up_s is None else up_s + STARTUP_S
    lat: list[float] = []
    at: list[float] = []
    for k, r in res.reports.items():
        if k.startswith("bridge-"):
            lat += r["latency_s"]["samples"]
            at += r["latency_s"].get("at_s", [np.inf] * len(r["latency_s"]["samples"]))
    kept = np.array(lat)[np.array(at) >= after] if lat else np.zeros(0)
    out: dict[str, float | int | None] = {"startup_s": STARTUP_S, "startup_left_out": len(lat) - int(kept.size)}
    if not kept.size:
        return {"p50": None, "p99": None, "n": 0, **out}
    q = np.quantile(kept, [0.5, 0.99])
    return {"p50": float(q[0]), "p99": float(q[1]), "n": int(kept.size), **out}


def register(app: typer.Typer) -> None:
    @app.command("simfleet")
    def simfleet(
        fleet: FleetOption,
        connect: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint (default: the fleet's router)")] = None,
        report: ReportOption = None,
        robot_router: Annotated[
            list[str] | None,
            typer.Option(
                help="NAME=ENDPOINT: robot NAME's Zenoh side is a router of its own listening there, linked to the "
                "fleet's router (zenoh-bridge-ros2dds in router mode on a robot)"
            ),
        ] = None,
        site_router: Annotated[
            list[str] | None,
            typer.Option(
                help="NAME=ENDPOINT: robot NAME's own router links to this router instead of the fleet's (a fleet "
                "across several routers)"
            ),
        ] = None,
    ) -> None:
        """Simulate FLEET's TurtleBot3s (cmd_vel in, odom out, like turtlebot3_node) and its faulty network."""
        from agent.cli_options import parse_robot_routers

        routers = parse_robot_routers(robot_router, "triform simfleet")
        sites = parse_robot_routers(site_router, "triform simfleet", "--site-router")
        run_simfleet(fleet, connect, report, routers, sites)

    from bridge.fleet_cli import fleet_group

    fleet_app = fleet_group(app)  # beside the operator's stop, resume and status
    from bridge.move_cli import register as register_move

    register_move(fleet_app)

    @fleet_app.command("up")
    def up(
        scenario: Annotated[
            str, typer.Argument(help="a fleet file or a scenario: a path, or a name in configs/fleets or /scenarios")
        ],
        loss: Annotated[float | None, typer.Option(min=0.0, max=1.0, help="loss probability per link")] = None,
        latency: Annotated[float | None, typer.Option(min=0.0, help="latency per link (s)")] = None,
        jitter: Annotated[float | None, typer.Option(min=0.0, help="latency spread per link (s)")] = None,
        out: Annotated[Path | None, typer.Option(help="output folder (default runs/fleet-<name>)")] = None,
        timeout: Annotated[
            float | None, typer.Option(min=0.0, max=MAX_DURATION_S, help="give up after this many seconds")
        ] = None,
        router: Annotated[str | None, typer.Option(help="router endpoint (default: a free loopback port)")] = None,
        progress: Annotated[bool, typer.Option(help="show live progress")] = True,
        robots: Annotated[
            Robots,
            typer.Option(
                help="sim: simulated robots; a backend (fleet: each robot's own): no simulation, drive what answers "
                "on its topics"
            ),
        ] = "sim",
        safety: SafetyOption = True,
        foxglove: Annotated[
            int | None,
            typer.Option(min=0, max=65535, help="serve the Foxglove view (triform watch) on this port while it runs"),
        ] = None,
        ros_python: Annotated[
            str | None,
            typer.Option(
                envvar="TRIFORM_ROS_PYTHON",
                help="rclpy robots: the Python of a ROS 2 environment (with rclpy) their bridges run in",
            ),
        ] = None,
        pack: Annotated[
            int | None,
            typer.Option(
                min=1,
                help=f"robots per agent, bridge and guard process (default: 1 up to {PACK_ABOVE} robots while that "
                f"puts at most {PROCESSES_PER_CORE} processes on a core, else one process per role and core, agent "
                f"and bridge together; above {PACK_ABOVE}, as many as keep {PACKED_HOSTS} processes per role and fit "
                "in memory)",
            ),
        ] = None,
        routers: Annotated[
            int,
            typer.Option(
                min=1,
                help="fleet routers linked to each other (one per machine of a fleet spread over "
                "several), the robots split among them in order",
            ),
        ] = 1,
        router_links: Annotated[
            str, typer.Option(help="chain (each router to the one before) | mesh (each to every one before)")
        ] = "chain",
        together: Annotated[
            bool | None,
            typer.Option(
                "--together/--apart",
                help="each robot's agent and bridge in one process (triform robot) on one Zenoh session: its control "
                "point and command do not cross the router (about half a millisecond less per command); --apart: a "
                "process each (default: together where fleet up packs a fleet onto the cores, else apart)",
                show_default=False,
            ),
        ] = None,
    ) -> None:
        """Start router, simulated fleet, and an agent and a bridge per robot; stop when the formation holds.

        Writes OUT/summary.json, OUT/trajectory.png and OUT/bag/ (rosbag2 MCAP of every message).
        """
        import math
        import signal

        for opt, value in (("--timeout", timeout), ("--latency", latency), ("--jitter", jitter), ("--loss", loss)):
            if value is not None and not math.isfinite(value):
                raise typer.BadParameter(f"{value} is not a finite number", param_hint=opt)

        if router_links not in ("chain", "mesh"):
            raise typer.BadParameter(f"{router_links!r} is not chain or mesh", param_hint="--router-links")
        links: Literal["chain", "mesh"] = "mesh" if router_links == "mesh" else "chain"
        interrupted = threading.Event()

        def on_signal(signum: int, frame: object) -> None:
            # The event ends the run at its next wait even if this exception is swallowed where it lands; a second
            # signal must not abort the cleanup the first one started.
            if not interrupted.is_set():
                interrupted.set()
                raise KeyboardInterrupt

        for sig in (signal.SIGINT, signal.SIGTERM):  # SIGTERM ends the fleet's processes as Ctrl-C does
            signal.signal(sig, on_signal)
        dest = out or Path("runs") / f"fleet-{Path(scenario).stem}"
        s = fleet_up(
            scenario,
            dest,
            loss=loss,
            latency=latency,
            jitter=jitter,
            timeout_s=timeout,
            router=router,
            progress=progress,
            robots=robots,
            safety=safety,
            foxglove=foxglove,
            ros_python=ros_python,
            pack=pack,
            interrupted=interrupted,
            routers=routers,
            router_links=links,
            together=together,
        )
        msgs = s["messages"]
        typer.echo(
            f"{s['scenario']}: {s['outcome']}, shape error {s['final_shape_error']:.4f} m "
            f"(tolerance {s['shape_tolerance_m']:.4f}), converged at "
            f"{'never' if s['convergence_time_s'] is None else format(s['convergence_time_s'], '.1f') + ' s'}; "
            f"messages published {msgs['published']}, recorded {msgs['recorded']}, "
            f"missing {sum(msgs['missing'].values())}"
        )
        typer.echo(f"wrote {dest}/summary.json, trajectory.png, bag/")
        if not s["converged"]:
            raise typer.Exit(1)
