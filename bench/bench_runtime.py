"""Benchmark of the distributed runtime: latency odometry-in -> cmd_vel-out and CPU per process vs fleet size.

For each fleet size it starts a real fleet (router, simulated robots with their network emulator, an agent
and a bridge process per robot) on a free loopback port, lets it settle, then measures over a window:

- latency, at each bridge, from an odometry sample's arrival to the cmd_vel computed from it (through the
  agent and back), on the bridge's own clock: p50 and p99 over every robot;
- CPU per process from ``/proc/<pid>/stat`` (user + system time over the window, as % of one core), by role.

Growth is reported as ratios against the smallest fleet measured in the same run (the baseline), since the
absolute numbers depend on the machine and on whatever else it is running.

    .venv/bin/python bench/bench_runtime.py --sizes 4 6 12 24 --window 20 --out runs/bench-runtime
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.fleetfile import Fleet, build_fleet
from simfleet.launch.fleet import FleetRun, RunOptions

CLK_TCK = os.sysconf("SC_CLK_TCK")
SPACING_M = 0.6


def grid_targets(n: int, seed: int) -> np.ndarray:
    """``n`` targets on a slightly jittered grid ``SPACING_M`` apart (a Delaunay triangulation makes the formation)."""
    cols = int(np.ceil(np.sqrt(n)))
    rng = np.random.default_rng(seed)
    pts = np.array([(i % cols, i // cols) for i in range(n)], dtype=float) * SPACING_M
    return pts + rng.uniform(-0.05, 0.05, size=pts.shape)


def bench_fleet(n: int, seed: int = 0) -> Fleet:
    """A fleet of ``n`` Waffle Pi starting 30% spread out around their targets, random headings."""
    targets = grid_targets(n, seed)
    rng = np.random.default_rng(seed + 1)
    start = 1.3 * (targets - targets.mean(axis=0)) + rng.uniform(-0.03, 0.03, size=targets.shape)
    heads = rng.uniform(-np.pi, np.pi, size=n)
    return build_fleet(
        {
            "name": f"bench{n}",
            "formation": {"name": f"grid{n}", "agents": n, "targets": targets.tolist()},
            "robots": [
                {"name": f"tb3_{i}", "model": "waffle_pi", "start": [float(x), float(y), float(h)]}
                for i, ((x, y), h) in enumerate(zip(start, heads, strict=True))
            ],
            "run": {"timeout_s": 600},
        },
        f"benchmark fleet of {n}",
    )


def cpu_ticks(pid: int) -> int | None:
    """utime + stime of ``pid`` in clock ticks (None if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[11]) + int(fields[12])


def measure(n: int, out: Path, settle_s: float, window_s: float) -> dict[str, Any]:
    fleet = bench_fleet(n)
    with FleetRun(fleet, out / f"n{n}", RunOptions(record=False)) as run:
        run.wait_until(lambda: False, settle_s)
        pids = {name: p.pid for name, p in run.procs.procs.items() if p.pid is not None}
        t0, c0 = time.monotonic(), {name: cpu_ticks(pid) for name, pid in pids.items()}
        run.wait_until(lambda: False, window_s)
        t1, c1 = time.monotonic(), {name: cpu_ticks(pid) for name, pid in pids.items()}
        err = run.monitor.last_error()
        res = run.finish()
    span = t1 - t0
    cpu: dict[str, list[float]] = {}
    for name in pids:
        a, b = c0[name], c1[name]
        if a is None or b is None:
            continue
        role = name.split("-", 1)[0]
        cpu.setdefault(role, []).append(100.0 * (b - a) / CLK_TCK / span)
    # latency: each bridge's samples, without those of the settling period (about bridge_hz per second)
    skip = int(settle_s * fleet.spec.rates.bridge_hz)
    lat = np.concatenate(
        [np.array(res.reports[f"bridge-{r}"]["latency_s"]["samples"][skip:]) for r in fleet.robot_names]
    )
    return {
        "robots": n,
        "processes": len(pids),
        "window_s": span,
        "latency_p50_ms": 1e3 * float(np.quantile(lat, 0.5)),
        "latency_p99_ms": 1e3 * float(np.quantile(lat, 0.99)),
        "latency_samples": int(lat.size),
        "cpu_pct": {role: {"mean": float(np.mean(v)), "max": float(np.max(v)), "n": len(v)} for role, v in cpu.items()},
        "cpu_total_pct": float(sum(sum(v) for v in cpu.values())),
        "final_shape_error_m": err,
        "load_avg_1min": os.getloadavg()[0],
    }


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Latency quantiles and CPU per process role against fleet size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [r["robots"] for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    a1.plot(n, [r["latency_p50_ms"] for r in rows], "o-", label="p50")
    a1.plot(n, [r["latency_p99_ms"] for r in rows], "s-", label="p99")
    a1.set(xlabel="robots", ylabel="ms", title="odometry in -> cmd_vel out, at the bridges")
    for role in ("agent", "bridge", "simfleet", "router"):
        a2.plot(
            n,
            [r["cpu_pct"][role]["mean"] for r in rows],
            "o-",
            label=role + (" (each)" if role in ("agent", "bridge") else ""),
        )
    a2.set(xlabel="robots", ylabel="% of one core", title="CPU per process")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend()
        a.set_xticks(n)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 6, 12, 24])
    ap.add_argument("--settle", type=float, default=5.0, help="seconds between start and measurement")
    ap.add_argument("--window", type=float, default=20.0, help="seconds measured")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-runtime"))
    ap.add_argument("--replot", type=Path, help="only redraw the figure of a results.json")
    args = ap.parse_args()
    if args.replot is not None:
        plot(json.loads(args.replot.read_text())["rows"], args.replot.with_suffix(".png"))
        return

    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    rows = []
    with Progress() as bar:
        task = bar.add_task("fleets", total=len(args.sizes))
        for n in args.sizes:
            bar.update(task, description=f"fleet of {n} ({2 * n + 2} processes)")
            rows.append(measure(n, args.out, args.settle, args.window))
            bar.advance(task)
    base = rows[0]
    for r in rows:
        r["vs_baseline"] = {
            "robots": r["robots"] / base["robots"],
            "latency_p50": r["latency_p50_ms"] / base["latency_p50_ms"],
            "latency_p99": r["latency_p99_ms"] / base["latency_p99_ms"],
            "cpu_agent": r["cpu_pct"]["agent"]["mean"] / base["cpu_pct"]["agent"]["mean"],
            "cpu_bridge": r["cpu_pct"]["bridge"]["mean"] / base["cpu_pct"]["bridge"]["mean"],
            "cpu_sim": r["cpu_pct"]["simfleet"]["mean"] / base["cpu_pct"]["simfleet"]["mean"],
            "cpu_router": r["cpu_pct"]["router"]["mean"] / base["cpu_pct"]["router"]["mean"],
            "cpu_total": r["cpu_total_pct"] / base["cpu_total_pct"],
        }
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"cpus": os.cpu_count(), "settle_s": args.settle, "window_s": args.window, "baseline_robots": base["robots"]}
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    tab = Table(title=f"runtime on {os.cpu_count()} CPUs; ratios vs {base['robots']} robots in the same run")
    for col in (
        "robots",
        "procs",
        "lat p50 ms",
        "lat p99 ms",
        "agent %CPU",
        "bridge %CPU",
        "sim %CPU",
        "router %CPU",
        "total %CPU",
        "x lat p50",
        "x lat p99",
        "x agent",
        "x total",
        "load",
    ):
        tab.add_column(col, justify="right")
    for r in rows:
        c, v = r["cpu_pct"], r["vs_baseline"]
        tab.add_row(
            str(r["robots"]),
            str(r["processes"]),
            f"{r['latency_p50_ms']:.1f}",
            f"{r['latency_p99_ms']:.1f}",
            f"{c['agent']['mean']:.1f}",
            f"{c['bridge']['mean']:.1f}",
            f"{c['simfleet']['mean']:.1f}",
            f"{c['router']['mean']:.1f}",
            f"{r['cpu_total_pct']:.0f}",
            f"{v['latency_p50']:.2f}",
            f"{v['latency_p99']:.2f}",
            f"{v['cpu_agent']:.2f}",
            f"{v['cpu_total']:.2f}",
            f"{r['load_avg_1min']:.1f}",
        )
    Console(width=200).print(tab)
    plot(rows, args.out / "results.png")
    print(f"wrote {args.out / 'results.json'} and results.png")


if __name__ == "__main__":
    main()
