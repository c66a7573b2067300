"""How closely the batch simulator follows ``simfleet.sim.engine`` (classical RK4 substeps), and what Euler costs.

1. Every paper scenario, both methods: largest and final distance (m) between the batch's control points and
   ``simfleet.sim.engine``'s over the whole run, the law alone for Euler (order 1) and Heun (order 2), and with the
   safety filter on (both simulators then hold the filtered velocities over each substep).
2. The same random starts under both orders (paired, the law alone): how many trials change outcome, and the
   success rates.

    .venv/bin/python bench/batch_vs_sim.py --trials 2000 --out runs/batch-vs-sim.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from simfleet.batch.engine import BatchSpec
from simfleet.batch.run import run_batch
from simfleet.experiments.groups import Group, records_of
from simfleet.experiments.runs import load_named_formation
from simfleet.sim.engine import run_scenario
from simfleet.sim.reproduce import paper_scenarios
from simfleet.world.starts import start_poses, trial_seeds


def trajectories() -> list[dict[str, Any]]:
    rows = []
    for paper_sc in paper_scenarios():  # the paper's, which hold still (a moving one: tests/simfleet/sim/test_move.py)
        for method in ("proposed", "conventional"):
            sc = paper_sc.with_method(method)
            row: dict[str, Any] = {"scenario": sc.name, "method": method, "robot": sc.robot.model}
            for key, order, safety in (("order1", 1, False), ("order2", 2, False), ("safety", 1, True)):
                ref = run_scenario(sc.with_safety(safety))
                spec = BatchSpec.from_scenario(sc, order=order, safety=safety)
                run = run_batch(spec, sc.start_pose[None], sample_every=1, record=True)
                assert run.trajectory is not None
                tr = run.trajectory[:, 0]
                n = min(len(tr), len(ref.points))
                dev = np.abs(tr[:n] - ref.points[:n]).max(axis=(1, 2))
                row[key] = {"max_m": float(dev.max()), "final_m": float(dev[-1])}
            rows.append(row)
            print(f"{sc.name:30s} {method:12s} Euler max {row['order1']['max_m']:.1e} m, final "
                  f"{row['order1']['final_m']:.1e} m; Heun max {row['order2']['max_m']:.1e} m, final "
                  f"{row['order2']['final_m']:.1e} m; filter on max {row['safety']['max_m']:.1e} m",
                  flush=True)  # fmt: skip
    return rows


def paired(trials: int) -> list[dict[str, Any]]:
    rows = []
    for name in ("hexagon", "rectangle", "square", "two-triangles"):
        f = load_named_formation(name)
        idx = np.arange(trials)
        seeds = trial_seeds(0, idx)
        poses = start_poses("random", f, seeds)
        outcomes = {}
        for order in (1, 2):
            spec = dataclasses.replace(BatchSpec(formation=f).with_safety(False), order=order)
            run = run_batch(spec, poses, seeds)
            recs = records_of(Group(f"order{order}", spec, "random"), run, idx.tolist(), seeds.tolist(), 0.0, 0.0)
            outcomes[order] = [r.outcome for r in recs]
        changed = sum(a != b for a, b in zip(outcomes[1], outcomes[2], strict=True))
        row = {
            "formation": name,
            "trials": trials,
            "success_euler": sum(o == "formed" for o in outcomes[1]) / trials,
            "success_heun": sum(o == "formed" for o in outcomes[2]) / trials,
            "outcome_changed": changed,
        }
        rows.append(row)
        print(f"{name:14s} success Euler {100 * row['success_euler']:.2f}%, Heun {100 * row['success_heun']:.2f}%, "
              f"{changed}/{trials} trials change outcome", flush=True)  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=2000, help="random starts per formation for the paired runs")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    res = {"trajectories": trajectories(), "paired": paired(args.trials)}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
