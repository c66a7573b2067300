"""Plot a formed fleet holding (or leaving) its formation, from ``fleet_scale.py --trajectory`` files.

Each file's shape error and the smallest distance between two robots' axle midpoints over time, with the
formation's tolerance and the distance below which two bodies overlap (twice the footprint radius of the fleet's
robot model):

    .venv/bin/python bench/plot_hold.py --out docs/runtime/fleet-hold-24.png --tolerance 0.0882 --model waffle_pi \\
        "cells, on the network thread=docs/runtime/fleet-hold-24-cells-direct.npz" \\
        "cells, a thread per cell=docs/runtime/fleet-hold-24-cells.npz" \\
        "cells, and the clock rule (now)=docs/runtime/fleet-hold-24-cells-now.npz" \\
        "every robot=docs/runtime/fleet-hold-24-all.npz"
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.defaults import ROBOT_MODELS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="LABEL=FILE.npz")
    ap.add_argument("--tolerance", type=float, required=True, help="the formation's shape tolerance (m)")
    ap.add_argument("--model", default="waffle_pi", choices=sorted(ROBOT_MODELS))
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args()
    fig, (ax_e, ax_d) = plt.subplots(1, 2, figsize=(12, 4.5))
    for run in a.runs:
        label, _, path = run.partition("=")
        d = np.load(path)
        t, pose, err = d["t"], d["pose"][:, :, :2], d["shape_error"]
        gap = np.linalg.norm(pose[:, :, None] - pose[:, None], axis=-1) + np.diag(np.full(pose.shape[1], np.inf))
        ax_e.plot(t[: len(err)], err[: len(t)], label=label)
        ax_d.plot(t, gap.min(axis=(1, 2)), label=label)
    ax_e.axhline(a.tolerance, color="red", ls="--", lw=1, label=f"tolerance {a.tolerance:g} m")
    ax_e.set(yscale="log", xlabel="t (s)", ylabel="shape error (m)", title="shape error")
    overlap = 2 * ROBOT_MODELS[a.model].footprint_m
    ax_d.axhline(overlap, color="red", ls="--", lw=1, label=f"bodies overlap ({overlap:.3f} m)")
    ax_d.set(xlabel="t (s)", ylabel="m", title="smallest distance between two robots (axle midpoints)")
    for ax in (ax_e, ax_d):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
