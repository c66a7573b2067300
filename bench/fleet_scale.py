"""A large grid fleet through the whole runtime on this machine: does it come up, and does it form?

The benchmark fleet of ``bench_runtime.py`` (``N`` Waffle Pi on a grid, started 30% spread out), every process of
``fleet up`` (router, simulated robots, and per ``--pack`` robots an agent, a bridge and a guard process), until
the formation holds or ``--timeout``. ``--no-emulation`` lets the agents hear each other directly instead of
through the simulated fleet's network emulator (as deployed fleets do), ``--no-robot-routers`` puts every process
on the fleet's router instead of giving each simulated robot a router of its own: both take load off the one
simulated-fleet process; ``--together`` runs each robot's agent and bridge as one process (a pack of them with
``--pack``). Prints the shape error every 10 s and a JSON report (start-up time, formed or not and when, the last
shape error, the command latency after start-up, restarts, the largest resident memory and the CPU per role). With
``--hold S`` the fleet runs on for ``S`` seconds once formed, and the report says how the shape error stayed.

    .venv/bin/python bench/fleet_scale.py --robots 48 --pack 6 --no-emulation --no-robot-routers
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_runtime import bench_fleet

from agent.fleetfile import build_fleet
from agent.safetyspec import SafetySpec
from simfleet.launch.cli import latency_summary
from simfleet.launch.fleet import FleetRun, RunOptions

TICKS_S = os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """User + system CPU time (s) of process ``pid`` so far."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS_S


def cpu_by_role(cpu: dict[str, tuple[str, float]], wall_s: float) -> dict[str, dict[str, float]]:
    """Per role: its processes' CPU (% of one core over the run from the start) in all and per process."""
    roles: dict[str, list[float]] = {}
    for role, c in cpu.values():
        roles.setdefault(role, []).append(c)
    return {
        r: {"total": round(100 * sum(cs) / wall_s, 1), "per_process": round(100 * sum(cs) / len(cs) / wall_s, 1)}
        for r, cs in sorted(roles.items())
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=48)
    ap.add_argument("--pack", type=int, default=6)
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds after start-up to form")
    ap.add_argument("--no-emulation", action="store_true")
    ap.add_argument("--no-robot-routers", action="store_true")
    ap.add_argument("--together", action="store_true", help="each robot's agent and bridge in one process")
    ap.add_argument(
        "--proximity",
        choices=["auto", "all", "cells"],
        default="auto",
        help="how agents listening directly hear the robots near them (network.proximity)",
    )
    ap.add_argument("--cell", type=float, help="network.cell_m: the cells' side (m; default sensing range / 2)")
    ap.add_argument("--sensing-range", type=float, help="safety.sensing_range_m (m; default the fleet file's)")
    ap.add_argument("--rate", type=float, help="odometry, agent and bridge rates (Hz; default the fleet file's 20)")
    ap.add_argument("--record", action="store_true", help="record the bag as fleet up does")
    ap.add_argument("--hold", type=float, default=0.0, help="seconds to run on once formed")
    ap.add_argument("--out", type=Path, help="write the report (JSON) here")
    ap.add_argument("--trajectory", type=Path, help="write the monitor's samples (npz: t, pose, shape error) here")
    a = ap.parse_args()
    data = bench_fleet(a.robots, "arrival").as_data()
    data["network"]["emulated"] = not a.no_emulation
    data["network"]["proximity"] = a.proximity
    if a.rate is not None:
        data["rates"].update(odom_hz=a.rate, agent_hz=a.rate, bridge_hz=a.rate)
        gamma = SafetySpec(**data["safety"]).params(a.robots, True).gamma  # within the longer period: gamma * dt < 1
        data["safety"]["gamma"] = min(gamma, 0.8 * a.rate)
    if a.cell is not None:
        data["network"]["cell_m"] = a.cell
    if a.sensing_range is not None:
        data["safety"]["sensing_range_m"] = a.sensing_range
    fleet = build_fleet(data, f"grid of {a.robots}")
    opts = RunOptions(record=a.record, start_timeout_s=900.0, pack=a.pack, robot_routers=not a.no_robot_routers,
                      together=a.together)  # fmt: skip
    t0 = time.monotonic()
    rss: dict[str, float] = {}
    cpu: dict[str, tuple[str, float]] = {}  # process -> (role, CPU s so far)
    with tempfile.TemporaryDirectory() as tmp, FleetRun(fleet, Path(tmp), opts) as run:
        up_s = time.monotonic() - t0
        print(f"{len(run.procs.procs)} processes up after {up_s:.1f} s", flush=True)
        t1 = time.monotonic()
        said = [t1]

        def tick() -> None:
            for name, p in run.procs.procs.items():
                role = p.group
                if p.pid is not None and (m := rss_mb(p.pid)) is not None:
                    rss[role] = max(rss.get(role, 0.0), m)
                if p.pid is not None and (c := cpu_s(p.pid)) is not None:
                    cpu[name] = (role, c)
            if time.monotonic() - said[0] >= 10.0:
                said[0] = time.monotonic()
                print(f"{said[0] - t1:5.0f} s: shape error {run.monitor.last_error()}", flush=True)

        formed = run.wait_until(run.formed, a.timeout, tick=tick)
        formed_s = time.monotonic() - t1 if formed else None
        held: dict[str, Any] | None = None
        if formed and a.hold > 0.0:
            k = len(run.monitor.errors)
            run.wait_until(lambda: False, a.hold, tick=tick)
            errs = np.array(run.monitor.errors[k:])
            held = {
                "s": a.hold,
                "samples": len(errs),
                "max_shape_error_m": float(errs.max()) if len(errs) else None,
                "below_tolerance": float(np.mean(errs < run.monitor.tolerance)) if len(errs) else None,
            }
        tick()
        wall_s = time.monotonic() - t0
        if a.trajectory is not None:
            t, pose, _ = run.monitor.trajectory()
            np.savez_compressed(a.trajectory, t=t, pose=pose, shape_error=np.array(run.monitor.errors))
        err = run.monitor.last_error()
        res = run.finish()
    rates = [  # relative positions delivered to each agent per second of its life (neighbours' and near ones)
        sum(n for k, n in r["received"].items() if "/rel/" in k) / r["wall_s"]
        for r in res.reports.values()
        if r.get("role") == "agent" and r.get("wall_s")
    ]
    states: dict[str, int] = {}  # every agent's cycles by the state it said (why robots do not move)
    counts: dict[str, int] = {}  # and every count of what they did and dropped, summed over the agents
    for r in res.reports.values():
        if r.get("role") == "agent":
            for k, n in r["counters"]["state_cycles"].items():
                states[k] = states.get(k, 0) + n
            for k, n in r["counters"].items():
                if isinstance(n, int) and n:
                    counts[k] = counts.get(k, 0) + n
    report: dict[str, Any] = {
        "robots": a.robots,
        "pack": a.pack,
        "together": a.together,
        "record": a.record,
        "processes": len(run.procs.procs),
        "emulated_network": not a.no_emulation,
        "robot_routers": not a.no_robot_routers,
        "proximity": a.proximity,
        "region": None if fleet.region() is None else vars(fleet.region()),
        "sensing_range_m": fleet.spec.safety.sensing_range_m,
        "gamma": fleet.spec.safety.params(fleet.formation.n_agents, True).gamma,
        "rates_hz": {k: getattr(fleet.spec.rates, k) for k in ("odom_hz", "agent_hz", "bridge_hz")},
        "up_s": round(up_s, 1),
        "formed": formed,
        "formed_after_up_s": None if formed_s is None else round(formed_s, 1),
        "last_shape_error_m": err,
        "tolerance_m": run.monitor.tolerance,
        "latency_s": latency_summary(res, t0 + up_s),
        "restarts": {k: v for k, v in res.restarts.items() if v},
        "held": held,
        "max_rss_mb": {k: round(v) for k, v in sorted(rss.items())},
        "cpu_percent_of_a_core": cpu_by_role(cpu, wall_s),
        "agent_state_cycles": dict(sorted(states.items())),
        "agent_counters": dict(sorted(counts.items())),
        "relative_positions_per_agent_s": {
            "median": round(float(np.median(rates)), 1) if rates else None,
            "max": round(max(rates), 1) if rates else None,
        },
    }
    print(json.dumps(report, indent=1))
    if a.out:
        a.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
