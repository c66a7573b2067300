"""Every Monte-Carlo cell with the safety filter on and off, side by side, trial for trial.

Each cell runs ``triform experiment montecarlo`` (the four paper formations from random and line starts, holonomic
point robots for 30 s and TurtleBot3 Burger unicycles for 60 s: L = 0.05 m, 0.22 m/s, 2.84 rad/s, as points and
with the Burger's and the Waffle Pi's bodies where they fit the shape) or
``triform experiment large`` (triangulated grids and disks of 10 and 30 agents from random starts, 120 s) twice as
real subprocesses, ``--safety`` and ``--no-safety``, with the same seed, so trial ``t`` starts from the same place
in both. Per cell and filter: success with its 95% Wilson interval, trials with a pair below its clearance and with
overlapping footprints, stuck and unsettled trials. Paired: trials formed with the filter off but not on and the
reverse, how many of the first the law alone formed only by bringing a pair closer than its clearance (and how close
the closest such pair came, median), and the law alone's success counting only trials with no pair below
clearance (what a fleet that must not touch could have had from it). Each run resumes from its folder
(``--out``/CELL-on|off), so an interrupted run goes on where it stopped. Run from the repository root:

    .venv/bin/python bench/safety_cells.py --out docs/experiments/safety-cells.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.formation import Formation
from agent.safetyspec import SafetySpec
from simfleet.experiments.groups import wilson
from simfleet.experiments.runs import large_formation, load_named_formation
from simfleet.world.scenario import RobotSpec, shape_fit_problems

ROOT = Path(__file__).resolve().parents[1]
FORMATIONS = ("hexagon", "rectangle", "square", "two-triangles")
BURGER = ["--robot", "unicycle", "--L", "0.05", "--v-max", "0.22", "--w-max", "2.84"]
BODIES = ("burger", "waffle_pi")
"""Cells with the robots' bodies (``--turtlebot3``): clearance ``2 (footprint + L) + margin`` between control
points, footprints overlapping below ``2 footprint`` between axle midpoints; a cell only where the bodies can hold
the formation's shape at all (a Waffle Pi cannot hold the hexagon's 0.45 m edges)."""


@dataclasses.dataclass(frozen=True)
class Cell:
    name: str
    argv: list[str]
    """``triform experiment`` arguments but ``--trials``, ``--safety`` and ``--out``."""
    trials: int


def fits(formation: Formation, body: str) -> bool:
    """Whether robots of TurtleBot3 model ``body`` (Burger dynamics) can hold ``formation``'s shape at all."""
    robot = RobotSpec(model="unicycle", L=0.05, v_max=0.22, w_max=2.84, turtlebot3=body)
    return not shape_fit_problems(formation, robot, SafetySpec())


def cells(holonomic: int, unicycle: int, large: int, large30: int, bodies: int) -> list[Cell]:
    out = []
    for f in FORMATIONS:
        for start in ("random", "line"):
            mc = ["montecarlo", f, "--method", "proposed", "--start", start]
            out.append(Cell(f"{f}/{start}/holonomic", mc, holonomic))
            out.append(Cell(f"{f}/{start}/burger", [*mc, *BURGER, "--duration", "60"], unicycle))
            for body in BODIES:
                if fits(load_named_formation(f), body):
                    argv = [*mc, *BURGER, "--turtlebot3", body, "--duration", "60"]
                    out.append(Cell(f"{f}/{start}/{body}-body", argv, bodies))
    for shape in ("grid", "disk"):
        for n in (10, 30):
            argv = ["large", "--sizes", str(n), "--shapes", shape, "--method", "proposed", "--duration", "120"]
            out.append(Cell(f"{shape}-{n}/random/holonomic", argv, large if n == 10 else large30))
        for body in BODIES:
            if fits(large_formation(shape, 10), body):
                argv = ["large", "--sizes", "10", "--shapes", shape, "--method", "proposed", "--duration", "120"]
                out.append(Cell(f"{shape}-10/random/{body}-body", [*argv, *BURGER, "--turtlebot3", body], large))
    return out


def run(cell: Cell, folder: Path, safety: bool, workers: int | None) -> float:
    cmd = [sys.executable, "-m", "triform", "experiment", *cell.argv, "--trials", str(cell.trials),
           "--safety" if safety else "--no-safety", "--out", str(folder),
           *(["--workers", str(workers)] if workers else [])]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    print(f"{cell.name} ({'on' if safety else 'off'}):", " ".join(cmd[2:]), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def records(folder: Path) -> dict[tuple[str, int], dict[str, Any]]:
    out = {}
    for line in (folder / "trials.jsonl").read_text().splitlines():
        r = json.loads(line)
        key = (r["group"].split("/")[0], int(r["trial"]))  # montecarlo: proposed/START, large: proposed/SHAPE/N
        out[key] = r
    return out


def side(rs: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rs)
    formed = sum(bool(r["success"]) for r in rs)
    stuck = sum(bool(r["stuck"]) and not r["success"] for r in rs)
    return {
        "trials": n,
        "formed": formed,
        "success": formed / n,
        "success_ci": [(ci := wilson(formed, n))["lo"], ci["hi"]],
        "below_clearance": sum(bool(r["below_clearance"]) for r in rs),
        "footprint_overlaps": sum(bool(r["footprint_overlaps"]) for r in rs),
        "stuck": stuck,
        "unsettled": sum(r["outcome"] == "not_formed" and not r["stuck"] for r in rs),
        "other": n - formed - sum(r["outcome"] == "not_formed" for r in rs),
        "closest_pair_m": min(float(r["min_pair_distance"]) for r in rs),
    }


def compare(on: dict[tuple[str, int], dict[str, Any]], off: dict[tuple[str, int], dict[str, Any]]) -> dict[str, Any]:
    if on.keys() != off.keys():
        raise SystemExit("error: the two runs of a cell hold different trials")
    keys = sorted(on)
    lost = [k for k in keys if off[k]["success"] and not on[k]["success"]]
    gained = [k for k in keys if on[k]["success"] and not off[k]["success"]]
    lost_close = [k for k in lost if off[k]["below_clearance"]]
    safe_off = sum(bool(off[k]["success"]) and not off[k]["below_clearance"] for k in keys)
    return {
        "on": side([on[k] for k in keys]),
        "off": side([off[k] for k in keys]),
        "formed_off_not_on": len(lost),
        "formed_on_not_off": len(gained),
        "lost_where_off_came_below_clearance": len(lost_close),
        "lost_off_closest_pair_median_m": (
            statistics.median(float(off[k]["min_pair_distance"]) for k in lost_close) if lost_close else None
        ),
        "off_formed_with_no_pair_below_clearance": safe_off,
        "off_safe_success": safe_off / len(keys),
    }


def pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def table(rows: dict[str, dict[str, Any]]) -> str:
    head = (
        "| cell | trials | off: success | off: formed, no pair below clearance | on: success | on: below clearance"
        " / overlaps | lost / gained by the filter | lost where off passed below clearance (median closest, m) |"
    )
    lines = [head, "|" + "---|" * 8]
    for name, c in rows.items():
        on, off = c["on"], c["off"]
        med = c["lost_off_closest_pair_median_m"]
        lines.append(
            f"| {name} | {on['trials']} | {pct(off['success'])} | {pct(c['off_safe_success'])} | "
            f"**{pct(on['success'])}** [{pct(on['success_ci'][0])}, {pct(on['success_ci'][1])}] | "
            f"{on['below_clearance']} / {on['footprint_overlaps']} | {c['formed_off_not_on']} / "
            f"{c['formed_on_not_off']} | {c['lost_where_off_came_below_clearance']}"
            f"{'' if med is None else f' ({med:.3f})'} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10000, help="trials per holonomic Monte-Carlo cell")
    ap.add_argument("--unicycle-trials", type=int, default=2000, help="trials per Burger cell (60 s each)")
    ap.add_argument("--large-trials", type=int, default=100, help="trials per 10-agent cell (120 s each)")
    ap.add_argument("--large30-trials", type=int, default=20, help="trials per 30-agent cell (120 s each)")
    ap.add_argument("--bodies-trials", type=int, default=2000, help="trials per paper cell with bodies (60 s each)")
    ap.add_argument("--cells", help="comma-separated cell names or prefixes (default: all)")
    ap.add_argument("--bodies-only", action="store_true", help="only the cells whose robots have bodies")
    ap.add_argument("--workers", type=int, help="worker processes per run (default: the CPU count)")
    ap.add_argument("--runs", type=Path, default=ROOT / "runs" / "safety-cells", help="the experiments' folders")
    ap.add_argument("--out", type=Path, help="write the report (JSON) here")
    a = ap.parse_args()
    todo = cells(a.trials, a.unicycle_trials, a.large_trials, a.large30_trials, a.bodies_trials)
    if a.cells:
        wanted = a.cells.split(",")
        todo = [c for c in todo if any(c.name.startswith(w) for w in wanted)]
    if a.bodies_only:
        todo = [c for c in todo if c.name.endswith("-body")]
    rows: dict[str, dict[str, Any]] = {}
    walls: dict[str, dict[str, float]] = {}
    for i, cell in enumerate(todo, 1):
        print(f"[{i}/{len(todo)}]", flush=True)
        folders = {s: a.runs / f"{cell.name.replace('/', '-')}-{s}" for s in ("on", "off")}
        walls[cell.name] = {s: run(cell, folders[s], s == "on", a.workers) for s in ("on", "off")}
        rows[cell.name] = compare(records(folders["on"]), records(folders["off"]))
    print(table(rows))
    if a.out:
        report = {"command": " ".join(sys.argv), "cells": rows, "wall_s": walls}
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=1) + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
