"""What a change moved, trial by trial: the batch's outcomes now against those of an earlier commit's code.

The earlier commit is checked out in a temporary git worktree; both trees run the same trials in a subprocess each
(``--dump``: 10,000 random starts of the hexagon and of the rectangle, 30 s, the safety filter on and off, the
defaults of each tree otherwise), and the per-trial results are compared: formed (final shape error below
5 cm) in each, the status codes, how far the final positions moved.

    .venv/bin/python bench/outcomes_vs_commit.py --rev fce79bd --out docs/performance/outcomes-vs-fce79bd.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FORMATIONS = ("hexagon", "rectangle")
FORMED_M = 0.05


def dump(out: Path, trials: int) -> None:
    """Run the trials with the code on ``sys.path`` and save their results to ``out`` (npz)."""
    from agent.formation import load_formation
    from agent.safetyspec import SafetySpec
    from simfleet.batch.engine import BatchSpec
    from simfleet.batch.run import run_batch
    from simfleet.world.starts import start_poses, trial_seeds

    res: dict[str, np.ndarray] = {}
    for name in FORMATIONS:
        f = load_formation(Path("configs/formations") / f"{name}.yaml")
        seeds = trial_seeds(0, np.arange(trials))
        pose = start_poses("random", f, seeds)
        for on in (True, False):
            r = run_batch(BatchSpec(formation=f, duration=30.0, safety=SafetySpec(enabled=on)), pose, seeds)
            key = f"{name}-{'on' if on else 'off'}"
            res[key + "-err"] = r.shape_error[:, -1]
            res[key + "-status"] = r.status
            res[key + "-points"] = r.final_points
    np.savez(out, **res)  # type: ignore[arg-type]


def compare(old: Any, new: Any) -> list[dict[str, Any]]:
    rows = []
    for name in FORMATIONS:
        for filt in ("on", "off"):
            key = f"{name}-{filt}"
            fa, fb = old[key + "-err"] < FORMED_M, new[key + "-err"] < FORMED_M
            moved = np.abs(old[key + "-points"] - new[key + "-points"]).max(axis=(1, 2))
            rows.append({
                "cell": f"{name}, filter {filt}",
                "trials": int(fa.size),
                "formed_before": float(fa.mean()),
                "formed_after": float(fb.mean()),
                "formed_changed": int((fa != fb).sum()),
                "status_changed": int((old[key + "-status"] != new[key + "-status"]).sum()),
                "moved_more_than_1e-9_m": int((moved > 1e-9).sum()),
                "moved_more_than_1_mm": int((moved > 1e-3).sum()),
                "median_moved_m": float(np.median(moved)),
            })  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rev", help="the earlier commit")
    ap.add_argument("--trials", type=int, default=10_000)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--dump", type=Path, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.dump:
        dump(a.dump, a.trials)
        return
    if not a.rev:
        ap.error("--rev is needed")
    with tempfile.TemporaryDirectory(prefix="outcomes-") as tmp:
        old_tree = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old_tree), a.rev], check=True)
        try:
            for tree, out in ((old_tree, Path(tmp) / "old.npz"), (ROOT, Path(tmp) / "new.npz")):
                print(f"running {a.trials} trials x {2 * len(FORMATIONS)} cells with {tree} ...", flush=True)
                env = dict(os.environ, PYTHONPATH=str(tree))
                cmd = [sys.executable, str(Path(__file__).resolve()), "--dump", str(out), "--trials", str(a.trials)]
                subprocess.run(cmd, cwd=tree, env=env, check=True)
            rows = compare(np.load(Path(tmp) / "old.npz"), np.load(Path(tmp) / "new.npz"))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)], check=False)
    print("| cell | formed before -> after | formed changed | status changed | moved > 1e-9 m | moved > 1 mm |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['cell']} | {100 * r['formed_before']:.2f}% -> {100 * r['formed_after']:.2f}% | "
              f"{r['formed_changed']} | {r['status_changed']} | {r['moved_more_than_1e-9_m']} | "
              f"{r['moved_more_than_1_mm']} |")  # fmt: skip
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"rev": a.rev, "trials": a.trials, "cells": rows}, indent=2) + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
