"""Latency compensation in the batch simulator: success against latency, with each kind of prediction.

Runs (or resumes) ``triform experiment sweep FORMATION --method proposed --trials N --predict P`` for the
hexagon and the rectangle, with the safety filter on, for ``P`` in ``none`` (the held position as it came),
``receipt`` (moved on by its age since arrival: what a runtime agent measures, trusting no clock) and ``stamp``
(moved on by its age since sending: clocks trusted), over latencies 0 to 200 ms with 0 and 30% loss; then draws
success against latency per prediction and writes the cells as JSON.

    .venv/bin/python bench/latency_prediction.py --out docs/experiments/latency-prediction.json \
        --figure docs/figures/latency-prediction.png
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PREDICTIONS = ("none", "receipt", "stamp")
FORMATIONS = ("hexagon", "rectangle")


def triform() -> list[str]:
    exe = Path(sys.executable).with_name("triform")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "triform"]


def sweep(formation: str, predict: str, latencies: str, losses: str, trials: int, runs: Path) -> dict[str, Any]:
    """The sweep's ``results.json``, run (or resumed) as the CLI runs it."""
    out = runs / f"latency-prediction-{predict}-{formation}"
    cmd = [*triform(), "experiment", "sweep", formation, "--method", "proposed", "--trials", str(trials),
           "--latency", latencies, "--loss", losses, "--predict", predict, "--out", str(out)]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    print(" ".join(["triform", *cmd[len(triform()) :]]), file=sys.stderr, flush=True)
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    results: dict[str, Any] = json.loads((out / "results.json").read_text())
    return results


def cells_of(results: dict[str, Any], formation: str, predict: str) -> list[dict[str, Any]]:
    out = []
    for g in results["groups"]:
        s = g["summary"]
        out.append({
            "formation": formation,
            "predict": predict,
            "latency_s": g["latency_s"],
            "loss": g["loss"],
            "trials": s["trials"],
            "success": s["success"],
            "left_domain": s["left_domain"]["rate"],
            "min_clearance_margin_m": s["min_clearance_margin_m"],
            "footprint_overlap": s["footprint_overlap"]["rate"],
        })  # fmt: skip
    return out


def figure(cells: list[dict[str, Any]], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, len(FORMATIONS), sharey=True)
    styles = {"none": ("k", "o"), "receipt": ("tab:blue", "s"), "stamp": ("tab:red", "^")}
    for ax, formation in zip(axes, FORMATIONS, strict=True):
        for predict in PREDICTIONS:
            for loss, ls in ((0.0, "-"), (0.3, ":")):
                pts = sorted(
                    (c["latency_s"], c["success"])
                    for c in cells
                    if c["formation"] == formation and c["predict"] == predict and c["loss"] == loss
                )
                if not pts:
                    continue
                color, marker = styles[predict]
                x = [1000 * p[0] for p in pts]
                y = [100 * p[1]["rate"] for p in pts]
                err = [
                    [100 * (p[1]["rate"] - p[1]["lo"]) for p in pts],
                    [100 * (p[1]["hi"] - p[1]["rate"]) for p in pts],
                ]
                ax.errorbar(x, y, yerr=err, color=color, marker=marker, ls=ls, ms=4, capsize=2,
                            label=f"{predict}, {100 * loss:g}% loss")  # fmt: skip
        ax.set_title(f"{formation}, filter on", fontsize=9)
        ax.set_xlabel("latency (ms)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success (%), 95% interval")
    axes[0].set_ylim(0, 100)
    axes[-1].legend(fontsize=7, loc="lower left")
    fig.suptitle("prediction of held positions: none, by age since receipt, by age since sending", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--latency", default="0,0.02,0.05,0.1,0.2", help="comma-separated latencies (s)")
    ap.add_argument("--loss", default="0,0.3", help="comma-separated loss probabilities")
    ap.add_argument("--runs", type=Path, default=ROOT / "runs" / "experiments")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "latency-prediction.json")
    ap.add_argument("--figure", type=Path, default=ROOT / "runs" / "latency-prediction.png")
    a = ap.parse_args()
    cells: list[dict[str, Any]] = []
    for formation in FORMATIONS:
        for predict in PREDICTIONS:
            cells += cells_of(sweep(formation, predict, a.latency, a.loss, a.trials, a.runs), formation, predict)
    print(
        "| formation | predict | loss | " + " | ".join(f"{1000 * float(x):g} ms" for x in a.latency.split(",")) + " |"
    )
    print("|---|---|---|" + "---|" * len(a.latency.split(",")))
    for formation in FORMATIONS:
        for predict in PREDICTIONS:
            for loss in sorted({c["loss"] for c in cells}):
                row = sorted((c["latency_s"], c) for c in cells
                             if (c["formation"], c["predict"], c["loss"]) == (formation, predict, loss))  # fmt: skip
                vals = " | ".join(f"{100 * c['success']['rate']:.1f}%" for _, c in row)
                print(f"| {formation} | {predict} | {100 * loss:g}% | {vals} |")
    worst = min(c["min_clearance_margin_m"] for c in cells)
    overlaps = max(c["footprint_overlap"] for c in cells)
    print(
        f"smallest clearance margin over every cell: {worst:.3g} m; largest share of trials with an overlap: {overlaps}"
    )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"trials": a.trials, "cells": cells}, indent=1) + "\n")
    figure(cells, a.figure)
    print(f"wrote {a.out} and {a.figure}", file=sys.stderr)


if __name__ == "__main__":
    main()
