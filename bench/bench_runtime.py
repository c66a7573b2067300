"""Benchmark of the distributed runtime: where the time from odometry in to cmd_vel out goes, and CPU per process,
against fleet size, with the agents computing on arrival and on the earlier fixed timer in the same run.

For each fleet size and each agent mode (``rates.agent_mode``) it starts a real fleet (router, simulated robots
with their network emulator, an agent and a bridge process per robot) on a free loopback port, lets it settle
once every process is up, then measures over a window:

- latency, at each bridge, from an odometry sample's arrival to the cmd_vel computed from it, and the stages of
  that way, joined per command by its control point's sequence number (the processes of one machine read the
  same monotonic clock): ``bridge_in`` (odometry judged, turned into the control point and encoded), ``transport``
  (the two puts, the hops bridge -> router -> agent and back, and the callback dispatch at each end), ``wait``
  (on arrival from the control point judged to the step, in the same thread or through the computing thread's
  slot; the wait for the next tick in timer mode),
  ``decode`` (the agent decoding and judging its control point), ``law`` (the step: inputs, law, safety filter,
  state), ``encode`` (the command) and ``bridge_out`` (command decoded, judged, turned into (v, w), sent as
  cmd_vel); they add up to ``total``;
- CPU per process from ``/proc/<pid>/stat`` (user + system time over the window, as % of one core), by role;
- the 1-minute load average before and after, since the machine may be shared.

Ratios are the arrival mode's against the timer mode's at the same fleet size, and with ``--placements apart
together`` each robot's agent and bridge in one process (``triform robot``: its control point and command pass
inside one Zenoh session, not through a router) against a process each, at the same size and mode.

    .venv/bin/python bench/bench_runtime.py --sizes 4 12 24 --modes timer arrival --settle 8 --window 20 \\
        --out runs/bench-runtime
    .venv/bin/python bench/bench_runtime.py --sizes 4 12 24 --modes timer arrival --placements apart together \\
        --settle 8 --window 20 --out runs/bench-placements

48 and 100 robots need many robots per process (146 and 302 processes do not fit this 2-core machine):
``--pack N`` runs N robots' agents in one process (and their bridges, and their guards), each robot on a Zenoh
session of its own (``RunOptions.pack``); CPU is then per process and per robot.

    .venv/bin/python bench/bench_runtime.py --sizes 48 100 --pack 6 13 --modes arrival --out runs/bench-packed

``--against REV`` then runs the same command with an earlier commit's code (that commit's own copy of this file, in
a temporary git worktree of it) and writes ``against.json`` beside ``results.json``: both runs' rows and, per size,
mode and placement, the ratios of this tree's latency to REV's (one after the other: the machine's own drift
between them is in the ratio too, so a run at a quiet hour says more).

    .venv/bin/python bench/bench_runtime.py --sizes 4 24 --modes arrival --placements apart together \\
        --against 542e06c --out runs/bench-against
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.fleetfile import Fleet, build_fleet
from simfleet.launch.fleet import FleetRun, RunOptions

CLK_TCK = os.sysconf("SC_CLK_TCK")
SPACING_M = 0.9
"""Grid spacing (m): wider than two Waffle Pi clearances need (0.63 m with the safety filter on)."""
MODES = ("timer", "arrival")
STAGES = ("bridge_in", "transport", "wait", "decode", "law", "encode", "bridge_out", "total")
ROLES = ("agent", "bridge", "robot", "simfleet", "router")
"""Process roles CPU is reported for (``robot``: an agent and a bridge in one process, ``--placements together``)."""
PLACEMENTS = ("apart", "together")
START_TIMEOUT_S = 300.0
"""How long (s) a fleet may take to come up: 74 processes starting on a shared 2-core machine can take minutes."""


def grid_targets(n: int, seed: int) -> np.ndarray:
    """``n`` targets on a slightly jittered grid ``SPACING_M`` apart (a Delaunay triangulation makes the formation)."""
    cols = int(np.ceil(np.sqrt(n)))
    rng = np.random.default_rng(seed)
    pts = np.array([(i % cols, i // cols) for i in range(n)], dtype=float) * SPACING_M
    return pts + rng.uniform(-0.05, 0.05, size=pts.shape)


def bench_fleet(n: int, mode: str, seed: int = 0) -> Fleet:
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
            "rates": {"agent_mode": mode},
            "run": {"timeout_s": 600},
        },
        f"benchmark fleet of {n} ({mode})",
    )


def cpu_ticks(pid: int) -> int | None:
    """utime + stime of ``pid`` in clock ticks (None if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(fields[11]) + int(fields[12])


def stage_samples(reports: dict[str, dict[str, Any]], robots: list[str], t0: float, t1: float) -> np.ndarray:
    """(commands, len(STAGES)) in ms: every command whose odometry arrived within [t0, t1] (monotonic s), its
    bridge's instants joined with its agent's by the control point's sequence number (the first of each)."""
    rows = []
    for r in robots:
        if f"bridge-{r}" not in reports or f"agent-{r}" not in reports:
            continue  # a process that left no report (overloaded, killed): its commands are not in the split
        br, ag = reports[f"bridge-{r}"]["latency_ns"], reports[f"agent-{r}"]["times_ns"]
        first: dict[int, int] = {}
        for k, seq in enumerate(ag["pose_seq"]):
            first.setdefault(seq, k)
        seen: set[int] = set()
        for i, seq in enumerate(br["pose_seq"]):
            found = first.get(seq)
            odom = br["odom_rx_ns"][i]
            if found is None or seq in seen or not t0 * 1e9 <= odom <= t1 * 1e9:
                continue
            j = found
            seen.add(seq)
            pose_sent, cmd_rx, sent = br["pose_sent_ns"][i], br["command_rx_ns"][i], br["sent_ns"][i]
            rx, d0, d1, step, computed, encoded = (
                ag[k][j]
                for k in ("received_ns", "decode_start_ns", "decoded_ns", "step_ns", "computed_ns", "encoded_ns")
            )
            rows.append(
                [
                    pose_sent - odom,
                    (rx - pose_sent) + (cmd_rx - encoded),
                    (d0 - rx) + (step - d1),
                    d1 - d0,
                    computed - step,
                    encoded - computed,
                    sent - cmd_rx,
                    sent - odom,
                ]
            )
    return np.array(rows, dtype=float).reshape(-1, len(STAGES)) / 1e6


HOST_ROLES = {"agents": "agent", "bridges": "bridge", "guards": "guard", "robots": "robot"}
"""The role of a packed process (``agents-K``) by its name's first part."""


def measure(
    n: int,
    mode: str,
    out: Path,
    settle_s: float,
    window_s: float,
    pack: int = 1,
    start_s: float = START_TIMEOUT_S,
    together: bool = False,
) -> dict[str, Any]:
    fleet = bench_fleet(n, mode)
    load0 = os.getloadavg()[0]
    opt = RunOptions(record=False, start_timeout_s=start_s, pack=pack, together=together)
    with FleetRun(fleet, out / f"n{n}-{mode}-p{pack}{'-together' if together else ''}", opt) as run:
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
        role = HOST_ROLES.get(role, role)
        cpu.setdefault(role, []).append(100.0 * (b - a) / CLK_TCK / span)
    st = stage_samples(res.reports, fleet.robot_names, t0, t1)
    q = {
        s: {
            "p50": float(np.quantile(st[:, k], 0.5)),
            "p99": float(np.quantile(st[:, k], 0.99)),
            "mean": float(st[:, k].mean()),
        }
        for k, s in enumerate(STAGES)
    }
    agents = [res.reports[f"agent-{r}"]["commands"] for r in fleet.robot_names]
    return {
        "robots": n,
        "mode": mode,
        "placement": "together" if together else "apart",
        "processes": len(pids),
        "pack": pack,
        "window_s": span,
        "latency_p50_ms": q["total"]["p50"],
        "latency_p99_ms": q["total"]["p99"],
        "latency_samples": int(st.shape[0]),
        "stages_ms": q,
        "commands": {k: sum(a.get(k, 0) for a in agents) for k in ("on_arrival", "inline", "on_tick", "superseded")},
        "cpu_pct": {role: {"mean": float(np.mean(v)), "max": float(np.max(v)), "n": len(v)} for role, v in cpu.items()},
        "cpu_total_pct": float(sum(sum(v) for v in cpu.values())),
        "cpu_per_robot_pct": {
            role: float(sum(cpu[role]) / n) for role in ("agent", "bridge", "robot", "guard") if role in cpu
        },
        "final_shape_error_m": err,
        "load_avg_1min": [load0, os.getloadavg()[0]],
    }


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Latency quantiles and CPU per process role against fleet size, per agent mode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    colours = {("timer", "apart"): "tab:gray", ("arrival", "apart"): "tab:blue", ("timer", "together"): "tab:brown",
               ("arrival", "together"): "tab:green"}  # fmt: skip
    for (mode, place), colour in colours.items():
        rs = [r for r in rows if r["mode"] == mode and r.get("placement", "apart") == place]
        if not rs:
            continue
        n = [r["robots"] for r in rs]
        label = mode if place == "apart" else f"{mode}, together"
        a1.plot(n, [r["latency_p50_ms"] for r in rs], "o-", color=colour, label=f"{label} p50")
        a1.plot(n, [r["latency_p99_ms"] for r in rs], "s--", color=colour, label=f"{label} p99")
    arrival = [r for r in rows if r["mode"] == "arrival"] or rows
    for role, colour in zip(ROLES, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"), strict=True):
        for place, style in (("apart", "o-"), ("together", "s--")):
            rs = [r for r in arrival if r.get("placement", "apart") == place and role in r["cpu_pct"]]
            if rs:
                each = " (each)" if role in ("agent", "bridge", "robot") else ""
                a2.plot([r["robots"] for r in rs], [r["cpu_pct"][role]["mean"] for r in rs], style, color=colour,
                        label=f"{role}{each}, {place}")  # fmt: skip
    a1.set(xlabel="robots", ylabel="ms", yscale="log", title="odometry in -> cmd_vel out, at the bridges")
    a2.set(xlabel="robots", ylabel="% of one core", title=f"CPU per process ({arrival[0]['mode']})")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
        a.set_xticks(sorted({r["robots"] for r in rows}))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def ratios(rows: list[dict[str, Any]]) -> None:
    """Each arrival row's ``vs_timer``: its numbers over the timer row's of the same size and placement; each
    ``together`` row's ``vs_apart``: over the ``apart`` row's of the same size and mode (when both ran)."""

    def place(r: dict[str, Any]) -> str:
        return str(r.get("placement", "apart"))

    timer = {(r["robots"], place(r)): r for r in rows if r["mode"] == "timer"}
    apart = {(r["robots"], r["mode"]): r for r in rows if place(r) == "apart"}
    for r in rows:
        b = timer.get((r["robots"], place(r)))
        if r["mode"] == "arrival" and b is not None:
            r["vs_timer"] = {
                "latency_p50": r["latency_p50_ms"] / b["latency_p50_ms"],
                "latency_p99": r["latency_p99_ms"] / b["latency_p99_ms"],
                **{
                    f"cpu_{role}": r["cpu_pct"][role]["mean"] / b["cpu_pct"][role]["mean"]
                    for role in ROLES
                    if role in r["cpu_pct"] and role in b["cpu_pct"]
                },
                "cpu_total": r["cpu_total_pct"] / b["cpu_total_pct"],
            }
        a = apart.get((r["robots"], r["mode"]))
        if place(r) == "together" and a is not None:
            r["vs_apart"] = {
                "latency_p50": r["latency_p50_ms"] / a["latency_p50_ms"],
                "latency_p99": r["latency_p99_ms"] / a["latency_p99_ms"],
                "transport_p50": r["stages_ms"]["transport"]["p50"] / a["stages_ms"]["transport"]["p50"],
                "cpu_total": r["cpu_total_pct"] / a["cpu_total_pct"],
            }


def print_tables(rows: list[dict[str, Any]]) -> None:
    """The stages and CPU tables of ``rows``."""
    from rich.console import Console
    from rich.table import Table

    stages = Table(title="where the time goes: p50 / p99 (ms) per stage, odometry in -> cmd_vel out")
    for col in ("robots", "mode", "placement", "samples", *STAGES, "x p50 vs apart"):
        stages.add_column(col, justify="right")
    for r in rows:
        s = r["stages_ms"]
        stages.add_row(
            str(r["robots"]),
            r["mode"],
            r.get("placement", "apart"),
            str(r["latency_samples"]),
            *(f"{s[k]['p50']:.2f} / {s[k]['p99']:.2f}" for k in STAGES),
            f"{r['vs_apart']['latency_p50']:.3f}" if "vs_apart" in r else "-",
        )
    cpu = Table(title=f"CPU (% of one core) on {os.cpu_count()} CPUs; x: arrival over timer at the same size")
    for col in (
        "robots",
        "mode",
        "procs",
        "pack",
        "agent",
        "bridge",
        "robot",
        "sim",
        "router",
        "total",
        "x p50",
        "x p99",
        "x agent",
        "x total",
        "load",
    ):
        cpu.add_column(col, justify="right")
    for r in rows:
        c, v = r["cpu_pct"], r.get("vs_timer")
        mine = "cpu_robot" if r.get("placement") == "together" else "cpu_agent"
        x = ["-"] * 4 if v is None else [f"{v[k]:.3f}" for k in ("latency_p50", "latency_p99", mine, "cpu_total")]
        cpu.add_row(
            str(r["robots"]),
            r["mode"],
            str(r["processes"]),
            str(r.get("pack", 1)),
            *(f"{c[role]['mean']:.2f}" if role in c else "-" for role in ROLES),
            f"{r['cpu_total_pct']:.0f}",
            *x,
            "{:.1f}-{:.1f}".format(*r["load_avg_1min"]),
        )
    console = Console(width=220)
    console.print(stages)
    console.print(cpu)


ROOT = Path(__file__).resolve().parents[1]


def without(argv: list[str], *options: str) -> list[str]:
    """``argv`` without each of ``options`` and the value after it."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in options:
            skip = True
        elif not any(a.startswith(f"{o}=") for o in options):
            out.append(a)
    return out


def against(rev: str, argv: list[str], out: Path, rows: list[dict[str, Any]]) -> None:
    """Run this command (``argv``, without ``--against`` and ``--out``) with ``rev``'s code; write and print the
    ratios of ``rows`` to its rows."""
    with tempfile.TemporaryDirectory(prefix="bench-runtime-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(tree), rev], check=True)
        try:
            cmd = [sys.executable, str(tree / "bench" / "bench_runtime.py"), *without(argv, "--against", "--out")]
            cmd += ["--out", str(out / f"against-{rev}")]
            subprocess.run(cmd, cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree)), check=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
    before = json.loads((out / f"against-{rev}" / "results.json").read_text())["rows"]
    key = ("robots", "mode", "placement")
    old = {tuple(r.get(k, "apart") for k in key): r for r in before}
    pairs = []
    for r in rows:
        b = old.get(tuple(r.get(k, "apart") for k in key))
        if b is None:
            continue
        pairs.append({
            **{k: r.get(k, "apart") for k in key},
            "before_p50_ms": b["latency_p50_ms"], "before_p99_ms": b["latency_p99_ms"],
            "now_p50_ms": r["latency_p50_ms"], "now_p99_ms": r["latency_p99_ms"],
            "x_p50": r["latency_p50_ms"] / b["latency_p50_ms"], "x_p99": r["latency_p99_ms"] / b["latency_p99_ms"],
        })  # fmt: skip
    (out / "against.json").write_text(
        json.dumps({"rev": rev, "pairs": pairs, "before": before, "now": rows}, indent=2) + "\n"
    )
    for p in pairs:
        print(
            f"{p['robots']:4d} {p['mode']:>8} {p['placement']:>9}: {rev} {p['before_p50_ms']:.2f} / "
            f"{p['before_p99_ms']:.2f} ms, now {p['now_p50_ms']:.2f} / {p['now_p99_ms']:.2f} ms "
            f"(x{p['x_p50']:.3f} p50, x{p['x_p99']:.3f} p99)"
        )
    print(f"wrote {out / 'against.json'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 12, 24])
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES), help="agent modes, each size in each")
    ap.add_argument("--settle", type=float, default=8.0, help="seconds between every process up and measurement")
    ap.add_argument("--window", type=float, default=20.0, help="seconds measured")
    ap.add_argument(
        "--pack", type=int, nargs="+", default=[1], help="robots per agent, bridge and guard process, one per size"
    )
    ap.add_argument(
        "--placements",
        nargs="+",
        choices=PLACEMENTS,
        default=["apart"],
        help="apart: an agent and a bridge process per robot; together: both in one process (triform robot)",
    )
    ap.add_argument("--start-timeout", type=float, default=START_TIMEOUT_S, help="seconds a fleet may take to come up")
    ap.add_argument("--out", type=Path, default=Path("runs/bench-runtime"))
    ap.add_argument("--replot", type=Path, help="only redraw the figure of a results.json")
    ap.add_argument("--against", metavar="REV", help="then the same command with this commit's code, and the ratios")
    args = ap.parse_args()
    if args.replot is not None:
        rows = json.loads(args.replot.read_text())["rows"]
        print_tables(rows)
        plot(rows, args.replot.with_suffix(".png"))
        return

    from rich.progress import Progress

    rows: list[dict[str, Any]] = []
    args.out.mkdir(parents=True, exist_ok=True)
    packs = args.pack if len(args.pack) == len(args.sizes) else [args.pack[0]] * len(args.sizes)
    meta = {"cpus": os.cpu_count(), "settle_s": args.settle, "window_s": args.window, "command": sys.argv}
    with Progress() as bar:
        task = bar.add_task("fleets", total=len(args.sizes) * len(args.modes) * len(args.placements))
        for n, pack in zip(args.sizes, packs, strict=True):
            for placement in args.placements:
                together = placement == "together"
                for mode in args.modes:
                    procs = (2 if together else 3) * -(-n // pack) + 2
                    bar.update(task, description=f"fleet of {n} ({procs} processes, {pack} per process), {mode}, "
                               f"{placement}")  # fmt: skip
                    rows.append(
                        measure(n, mode, args.out, args.settle, args.window, pack, args.start_timeout, together)
                    )
                    ratios(rows)
                    (args.out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
                    bar.advance(task)
    print_tables(rows)
    plot(rows, args.out / "results.png")
    print(f"wrote {args.out / 'results.json'} and results.png")
    if args.against:
        against(args.against, sys.argv[1:], args.out, rows)


if __name__ == "__main__":
    main()
