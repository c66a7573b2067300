"""The batch simulator of this tree against another checkout of the project (the base of a change): speed and results.

A benchmark script (``bench_law.py`` by default, or ``bench_batch.py``) is run alternately from each tree, each
run a fresh process with ``PYTHONPATH`` pointing at its tree, ``--rounds`` times; the ratio this/base is printed
per path and round, of wall time and, for the rows done in the benchmark's own process, of its CPU time (which
other load on the machine disturbs less). The rows that do not touch the batch simulator (the per-agent loop, the
numpy batch) run the same code in both trees: their ratio shows how much the machine's load moved between runs.

``--steps`` times ``BatchSim.step`` alone per variant with the thread's CPU clock, best of several short runs.

``--check`` first runs the same batches in both trees (both methods, holonomic and unicycle, with and without
the network model, Euler and Heun) and compares every trial's outcome and final state bit for bit.

Make the base checkout once, e.g. ``git worktree add --detach ../batch-base d487171``, then:

    .venv/bin/python bench/bench_vs_base.py --base ../batch-base --check --rounds 3 -- --trials 10000 --duration 30
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parents[1]

# Run in each tree: a batch per variant, every trial's end state and outcome saved to an .npz (public API only, so
# it runs unchanged against older checkouts).
CHECK_CHILD = r"""
import dataclasses, sys
import numpy as np
from agent.formation import load_formation
from simfleet.batch.engine import BatchSpec, NetworkSpec
from simfleet.batch.run import run_batch
try:
    from agent.defaults import configs_dir
except ImportError:  # a tree from before agent/defaults.py
    from simfleet.world.scenario import configs_dir
from simfleet.world.scenario import RobotSpec
from simfleet.world.starts import start_poses, trial_seeds

out, trials, duration = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
LAW = {}  # the law alone (a tree with the safety filter has it on by default)
if "safety" in {fl.name for fl in dataclasses.fields(BatchSpec)}:
    from simfleet.world.scenario import SafetySpec
    LAW = {"safety": SafetySpec(enabled=False)}
uni = RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)
net = NetworkSpec(latency_s=0.05, loss=0.1, noise_m=0.002)
arrays = {}
for name in ("hexagon", "rectangle"):
    f = load_formation(configs_dir() / "formations" / f"{name}.yaml")
    seeds = trial_seeds(7, np.arange(trials))
    pose = start_poses("random", f, seeds)
    for method in ("proposed", "conventional"):
        for robot in ("holonomic", "unicycle"):
            for network in ("exact", "network"):
                for order in (1, 2):
                    spec = BatchSpec(formation=f, method=method, duration=duration, order=order, **LAW,
                                     robot=uni if robot == "unicycle" else RobotSpec(),
                                     network=net if network == "network" else NetworkSpec())
                    run = run_batch(spec, pose, seeds, workers=1)
                    key = f"{name}-{method}-{robot}-{network}-order{order}"
                    for field in ("final_pose", "status", "left_at_s", "substeps", "min_pair_distance",
                                  "final_speed", "relabelings", "shape_error"):
                        arrays[f"{key}/{field}"] = getattr(run, field)
np.savez(out, **arrays)
"""

# Run in each tree: CPU time (this thread's clock, so other load counts less) of BatchSim.step per variant, best of
# several repeats after a warm-up.
STEP_CHILD = r"""
import dataclasses, json, sys, time
import numpy as np
from agent.formation import load_formation
from simfleet.batch.engine import BatchSim, BatchSpec, NetworkSpec
try:
    from agent.defaults import configs_dir
except ImportError:  # a tree from before agent/defaults.py
    from simfleet.world.scenario import configs_dir
from simfleet.world.scenario import RobotSpec
from simfleet.world.starts import start_poses, trial_seeds

trials, steps, repeats = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
f = load_formation(configs_dir() / "formations" / "hexagon.yaml")
seeds = trial_seeds(3, np.arange(trials))
pose = start_poses("random", f, seeds)
LAW = {}  # the law alone (a tree with the safety filter has it on by default)
if "safety" in {fl.name for fl in dataclasses.fields(BatchSpec)}:
    from simfleet.world.scenario import SafetySpec
    LAW = {"safety": SafetySpec(enabled=False)}
base = BatchSpec(formation=f, duration=1e3, **LAW)
variants = {
    f"step, {trials} trials": (base, trials),
    "step, one fleet": (base, 1),
    f"step, {trials} trials, Heun": (dataclasses.replace(base, order=2), trials),
    f"step, {trials} trials, conventional": (dataclasses.replace(base, method="conventional"), trials),
    f"step, {trials} trials, network": (
        dataclasses.replace(base, network=NetworkSpec(latency_s=0.05, loss=0.1, noise_m=0.002)), trials),
    f"step, {trials} trials, unicycle": (
        dataclasses.replace(base, robot=RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)), trials),
}
out = {}
for name, (spec, n) in variants.items():
    k = steps if n > 1 else 20 * steps
    best = float("inf")
    for _ in range(repeats):
        sim = BatchSim(spec, pose[:n], seeds[:n])
        for _ in range(20):
            sim.step()
        t0 = time.thread_time()
        for _ in range(k):
            sim.step()
        best = min(best, time.thread_time() - t0)
    out[name] = 1e9 * best / (n * f.n_agents * k)
print(json.dumps(out))
"""


def _env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(tree)}


def check(trees: dict[str, Path], trials: int, duration: float) -> bool:
    """Run :data:`CHECK_CHILD` in every tree; True when every array is equal bit for bit."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, tree in trees.items():
            out = Path(tmp) / f"{label}.npz"
            subprocess.run([sys.executable, "-c", CHECK_CHILD, str(out), str(trials), str(duration)], cwd=tree,
                           env=_env(tree), check=True)  # fmt: skip
            with np.load(out) as data:
                results[label] = {k: data[k] for k in data.files}
    this, base = results["this"], results["base"]
    same = sorted(this) == sorted(base)
    variants = sorted({k.split("/")[0] for k in base})
    print(f"results, {trials} trials x {duration:g} s per variant, {len(variants)} variants:")
    for v in variants:
        fields = [k for k in base if k.startswith(v + "/")]
        diff = [k.split("/")[1] for k in fields if not np.array_equal(this.get(k), base[k], equal_nan=True)]
        same = same and not diff
        print(f"  {v:45s} {'identical' if not diff else 'DIFFERENT: ' + ', '.join(diff)}")
    return same


def step_times(trees: dict[str, Path], rounds: int, trials: int, steps: int, repeats: int) -> dict[str, Any]:
    """:data:`STEP_CHILD` in each tree, alternating, ``rounds`` times; prints CPU ns per agent-step and the ratio."""
    got: dict[str, list[dict[str, float]]] = {label: [] for label in trees}
    for r in range(rounds):
        for label, tree in trees.items() if r % 2 == 0 else reversed(trees.items()):
            cmd = [sys.executable, "-c", STEP_CHILD, str(trials), str(steps), str(repeats)]
            res = subprocess.run(cmd, cwd=tree, env=_env(tree), check=True, capture_output=True, text=True)
            got[label].append(json.loads(res.stdout.strip().splitlines()[-1]))
    print(f"\nBatchSim.step, CPU ns per agent-step, best of {rounds} x {repeats} runs per tree:")
    print("| variant | this | base | this/base (time) |\n|---|---|---|---|")
    rows = []
    for name in got["base"][0]:
        this, base = min(g[name] for g in got["this"]), min(g[name] for g in got["base"])
        rows.append({"variant": name, "this_ns": this, "base_ns": base, "time_ratio": this / base})
        print(f"| {name} | {this:.2f} | {base:.2f} | {this / base:.3f} |")
    return {"rows": rows, "runs": got}


def rates(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Every row of a benchmark's JSON with a speed: its name (``path`` or ``variant``) -> agent-steps per second
    of wall time (``wall``) and, where the row has its CPU time, per CPU second of the benchmark's process
    (``cpu``; meaningless for rows whose work is done in worker processes)."""
    found: dict[str, dict[str, float]] = {}

    def walk(x: Any) -> None:
        if isinstance(x, dict):
            name = x.get("path", x.get("variant"))
            if isinstance(name, str) and "agent_steps_per_s" in x:
                found[name] = {"wall": float(x["agent_steps_per_s"])}
                if x.get("cpu_s") and x.get("agent_steps"):
                    found[name]["cpu"] = float(x["agent_steps"]) / float(x["cpu_s"])
            for v in x.values():
                walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(result)
    return found


def _ratios(this: list[dict[str, dict[str, float]]], base: list[dict[str, dict[str, float]]], name: str, kind: str
            ) -> list[float]:  # fmt: skip
    return [
        t[name][kind] / b[name][kind] for t, b in zip(this, base, strict=True) if kind in t[name] and kind in b[name]
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", type=Path, required=True, help="the other checkout (its own bench/ is run)")
    ap.add_argument("--script", default="bench_law.py", help="bench/ script (bench_law.py, bench_batch.py; none: skip)")
    ap.add_argument("--rounds", type=int, default=3, help="runs per tree, alternating")
    ap.add_argument("--check", action="store_true", help="first compare the two trees' results bit for bit")
    ap.add_argument("--check-trials", type=int, default=100)
    ap.add_argument("--check-duration", type=float, default=5.0)
    ap.add_argument("--steps", action="store_true", help="also time BatchSim.step alone (CPU time) per variant")
    ap.add_argument("--step-trials", type=int, default=1024)
    ap.add_argument("--step-steps", type=int, default=200)
    ap.add_argument("--step-repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, help="write medians and ratios as JSON here")
    ap.add_argument("script_args", nargs="*", help="arguments of the benchmark (after --)")
    args = ap.parse_args(argv)
    trees = {"this": HERE, "base": args.base.resolve()}

    identical = None
    if args.check:
        identical = check(trees, args.check_trials, args.check_duration)
    steps = None
    if args.steps:
        steps = step_times(trees, args.rounds, args.step_trials, args.step_steps, args.step_repeats)
    runs: dict[str, list[dict[str, dict[str, float]]]] = {label: [] for label in trees}
    loads: dict[str, list[float]] = {label: [] for label in trees}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds if args.script != "none" else 0):
            for label, tree in trees.items() if r % 2 == 0 else reversed(trees.items()):
                out = Path(tmp) / f"{label}-{r}.json"
                print(f"--- round {r + 1}/{args.rounds}: {label} ({tree})", flush=True)
                cmd = [sys.executable, str(tree / "bench" / args.script), *args.script_args, "--out", str(out)]
                subprocess.run(cmd, cwd=tree, env=_env(tree), check=True, stdout=subprocess.DEVNULL)
                result = json.loads(out.read_text())
                runs[label].append(rates(result))
                loads[label].append(float(result.get("load_average_1m", {}).get("before", float("nan"))))
    rows = []
    if runs["base"]:
        print(f"\n{args.script}, {args.rounds} runs per tree; load average (1 min) before each run: "
              f"this {loads['this']}, base {loads['base']}")  # fmt: skip
        print("agent-steps/s of wall time (median), and this/base per round of wall time and of the process's CPU time")
        print("| path | this | base | this/base, wall | this/base, CPU |\n|---|---|---|---|---|")
    for name in runs["base"][0] if runs["base"] else []:
        mt = statistics.median(r[name]["wall"] for r in runs["this"])
        mb = statistics.median(r[name]["wall"] for r in runs["base"])
        wall, cpu = _ratios(runs["this"], runs["base"], name, "wall"), _ratios(runs["this"], runs["base"], name, "cpu")
        rows.append({"path": name, "this": mt, "base": mb, "wall_ratios": wall, "cpu_ratios": cpu})
        fmt = " ".join(f"{x:.3f}" for x in wall), " ".join(f"{x:.3f}" for x in cpu) or "-"
        print(f"| {name} | {mt:.3g} | {mb:.3g} | {fmt[0]} | {fmt[1]} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        summary = {"script": args.script, "identical_results": identical, "rows": rows, "steps": steps, "loads": loads}
        args.out.write_text(json.dumps(summary, indent=2) + "\n")
    return 0 if identical in (None, True) else 1


if __name__ == "__main__":
    raise SystemExit(main())
