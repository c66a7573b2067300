"""Whole-process benchmark: ``triform experiment montecarlo`` against its own batch time, and the kernels' rate.

1. ``triform experiment montecarlo hexagon --method proposed --trials N`` runs as a real subprocess (a fresh
   output folder, the safety filter on unless ``--no-safety``). Its wall time is set against the batch time of
   the same run: the time spent in ``simfleet.batch.run.run_batch`` as the command's own ``results.json`` records
   it (the sum of its trials' ``wall_s``). Their ratio is the command's overhead: imports, starts,
   classification, records, figures.
2. In this process, on the very starts of that run (``simfleet.world.starts``, same seeds): ``run_batch`` with the
   filter on and off, and the straightforward numpy batch (``bench_law.numpy_run``: ``agent.law.fleet_field`` over
   (trials, N, 2) and Euler, ``--numpy-steps`` steps), each as agent-steps/s of wall time, with ratios.

The machine is shared: compare the ratios of one run, next to the load average recorded with them. Kernels are
compiled (or loaded from numba's cache) before any timing; ``--cold`` first clears that cache so the command's
first run includes compiling. Self-contained (run it from the repository root):

    .venv/bin/python bench/bench_experiment.py --trials 10000 --out docs/performance/bench-experiment.json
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_law import numpy_run, write_result

from agent.formation import Formation, load_formation
from agent.safetyspec import SafetySpec
from simfleet.batch.engine import BatchSpec
from simfleet.batch.run import default_workers, run_batch
from simfleet.world.starts import start_poses, trial_seeds

ROOT = Path(__file__).resolve().parents[1]
FORMATION = "hexagon"


def triform() -> list[str]:
    """The ``triform`` command of this interpreter's environment, run on this checkout's sources."""
    exe = Path(sys.executable).with_name("triform")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "triform"]


def run_command(trials: int, duration: float, safety: bool, folder: Path) -> dict[str, Any]:
    """The command as a subprocess: its wall time, its batch time (``results.json``) and what it said on stderr."""
    cmd = [*triform(), "experiment", "montecarlo", FORMATION, "--method", "proposed", "--trials", str(trials),
           "--duration", f"{duration:g}", "--fresh", "--out", str(folder),
           "--safety" if safety else "--no-safety"]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=3600, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    summary = json.loads((folder / "results.json").read_text())["groups"][0]["summary"]
    return {
        "command": " ".join(["triform", *cmd[len(triform()) :]]),
        "wall_s": wall,
        "batch_s": summary["wall_s"],
        "ratio_wall_to_batch": wall / summary["wall_s"],
        "agent_steps": summary["agent_steps"],
        "stderr": [line for line in proc.stderr.splitlines() if line.strip()][-20:],
    }


def timed_batch(spec: BatchSpec, pose: np.ndarray, seeds: np.ndarray) -> float:
    t0 = time.perf_counter()
    run_batch(spec, pose, seeds)
    return time.perf_counter() - t0


def kernel_rates(f: Formation, trials: int, duration: float, numpy_steps: int) -> list[dict[str, Any]]:
    """``run_batch`` with the filter on and off and the numpy batch, on the command's own starts."""
    seeds = trial_seeds(0, np.arange(trials))
    pose = start_poses("random", f, seeds)
    rows = []
    for on in (True, False):
        spec = BatchSpec(formation=f, duration=duration, safety=SafetySpec(enabled=on))
        run_batch(BatchSpec(formation=f, duration=0.1, safety=SafetySpec(enabled=on)), pose[:2048], seeds[:2048])
        wall = timed_batch(spec, pose, seeds)
        rows.append({"path": f"run_batch, filter {'on' if on else 'off'}", "trials": trials,
                     "steps": spec.n_steps, "wall_s": wall})  # fmt: skip
    t0 = time.perf_counter()
    numpy_run(f, pose[..., :2], numpy_steps)
    rows.append({"path": "numpy batch (fleet_field + Euler, law alone)", "trials": trials, "steps": numpy_steps,
                 "wall_s": time.perf_counter() - t0})  # fmt: skip
    for r in rows:
        r["agent_steps"] = r["trials"] * r["steps"] * f.n_agents
        r["agent_steps_per_s"] = r["agent_steps"] / r["wall_s"]
    numpy_rate = rows[-1]["agent_steps_per_s"]
    for r in rows:
        r["ratio_vs_numpy"] = r["agent_steps_per_s"] / numpy_rate
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10_000, help="hexagon trials")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds per trial")
    ap.add_argument("--numpy-steps", type=int, default=100, help="steps of the numpy batch")
    ap.add_argument("--no-safety", action="store_true", help="the command with the law alone")
    ap.add_argument("--skip-kernels", action="store_true", help="only the whole command")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    args = ap.parse_args(argv)

    load_before = os.getloadavg()[0]
    f = load_formation(ROOT / "configs" / "formations" / f"{FORMATION}.yaml")
    with tempfile.TemporaryDirectory(prefix="bench-experiment-") as tmp:
        # a short run first: the timed one neither compiles nor waits for a cold file cache
        run_command(64, 0.1, not args.no_safety, Path(tmp) / "warm")
        cmd = run_command(args.trials, args.duration, not args.no_safety, Path(tmp) / "run")
    print(f"{cmd['command']}")
    print(f"  wall {cmd['wall_s']:.2f} s, batch {cmd['batch_s']:.2f} s: "
          f"wall / batch = {cmd['ratio_wall_to_batch']:.3f}")  # fmt: skip
    rows = [] if args.skip_kernels else kernel_rates(f, args.trials, args.duration, args.numpy_steps)
    if rows:
        print()
        print("| path | trials x steps | agent-steps/s | x numpy batch |")
        print("|---|---|---|---|")
        for r in rows:
            print(f"| {r['path']} | {r['trials']} x {r['steps']} | {r['agent_steps_per_s']:.3g} | "
                  f"{r['ratio_vs_numpy']:.1f} |")  # fmt: skip
        on, off = rows[0]["agent_steps_per_s"], rows[1]["agent_steps_per_s"]
        print(f"filter on / off: {on / off:.3f}")
    result = {
        "formation": FORMATION,
        "duration_s": args.duration,
        "workers": default_workers(),
        "command": cmd,
        "kernels": rows,
    }
    return write_result(result, load_before, args.out)


if __name__ == "__main__":
    main()
