"""What the safety filter costs and buys: random hexagon starts and the paper's scenarios, filter off and on.

Each trial runs in the single-process simulator (:func:`simfleet.sim.engine.run_scenario`) three times from the
same start: the filter off (the published law alone), on without the deadlock escape, and on with it (the
default). Random starts are the Monte-Carlo experiments' (``simfleet.world.starts``, kind ``random``, trial
seeds from ``--seed``), holonomic point robots as in the paper's Figure 3, so the clearance is ``delta``.

Per variant: success (outcome ``formed``) with its 95% Wilson interval, close approaches (trials in which some
pair, connected or not, came closer than its clearance at an output step), the smallest clearance margin, the
median convergence time of the successful trials, and the filter's counts. Then each paper scenario
(``configs/scenarios/*.yaml``, its own duration) with the filter off and on.

    .venv/bin/python bench/safety_check.py --n 200 --duration 15 --out runs/safety-check.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from rich.progress import Progress

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.defaults import configs_dir
from simfleet.sim.engine import run_scenario, summarize_run
from simfleet.world.scenario import Scenario, load_scenario
from simfleet.world.starts import start_pose, trial_seeds

VARIANTS = ("off", "on, no escape", "on")
TEMPLATE = "fig3-hexagon-scattered"


def variant(sc: Scenario, name: str) -> Scenario:
    if name == "off":
        return sc.with_safety(False)
    on = sc.with_safety(True)
    if name == "on, no escape":
        return dataclasses.replace(on, safety=on.safety.model_copy(update={"escape": False}))
    return on


def one_run(sc: Scenario) -> dict[str, Any]:
    s = summarize_run(run_scenario(sc))
    return {
        "outcome": s.outcome,
        "t_conv": s.convergence_time_s,
        "margin": s.min_clearance_margin_m,
        "overlaps": s.footprint_overlaps,
        "active": s.safety_active_steps,
        "infeasible": s.safety_infeasible_steps,
        "escapes": s.deadlock_escapes,
    }


def random_trial(args: tuple[int, int, float, dict[str, Any]]) -> dict[str, Any]:
    trial, seed, duration, safety = args
    base = load_scenario(TEMPLATE)
    base = dataclasses.replace(
        base,
        name=f"hexagon-random-{trial}",
        duration=duration,
        safety=base.safety.model_copy(update=safety),
        start_pose=start_pose("random", base.formation, trial_seeds(seed, np.array([trial]))[0]),
    )
    return {"trial": trial, **{v: one_run(variant(base, v)) for v in VARIANTS}}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def digest(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    out: dict[str, Any] = {}
    for v in VARIANTS:
        runs = [r[v] for r in rows]
        k = sum(r["outcome"] == "formed" for r in runs)
        close = sum(r["margin"] < 0.0 for r in runs)
        times = [r["t_conv"] for r in runs if r["outcome"] == "formed"]
        out[v] = {
            "success": k / n,
            "success_ci": wilson(k, n),
            "close_approach": close / n,
            "close_approach_ci": wilson(close, n),
            "min_margin_m": min(r["margin"] for r in runs),
            "t_conv_median_s": float(np.median(times)) if times else None,
            "t_conv_p90_s": float(np.percentile(times, 90)) if times else None,
            "outcomes": {o: sum(r["outcome"] == o for r in runs) for o in sorted({r["outcome"] for r in runs})},
            "escapes_total": sum(r["escapes"] or 0 for r in runs),
            "trials_with_escape": sum(bool(r["escapes"]) for r in runs),
            "infeasible_steps_total": sum(r["infeasible"] or 0 for r in runs),
        }
    off = [r["off"]["outcome"] == "formed" for r in rows]
    on = [r["on"]["outcome"] == "formed" for r in rows]
    out["paired"] = {
        "formed_off_not_on": sum(a and not b for a, b in zip(off, on, strict=True)),
        "formed_on_not_off": sum(b and not a for a, b in zip(off, on, strict=True)),
    }
    return out


def paper(show: bool) -> list[dict[str, Any]]:
    rows = []
    paths = sorted((configs_dir() / "scenarios").glob("*.yaml"))
    with Progress(disable=not show, transient=True) as bar:
        task = bar.add_task("paper scenarios", total=2 * len(paths))
        for p in paths:
            sc = load_scenario(str(p))
            row: dict[str, Any] = {"scenario": sc.name, "robot": sc.robot.model, "clearance_m": sc.clearance}
            for v in ("off", "on"):
                row[v] = one_run(variant(sc, v))
                bar.advance(task)
            rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=200, help="random hexagon starts")
    ap.add_argument("--duration", type=float, default=15.0, help="simulated seconds per random trial")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1, help="processes (the machine may be shared)")
    ap.add_argument("--gamma", type=float, help="override the filter's gamma (1/s)")
    ap.add_argument("--no-paper", action="store_true", help="skip the paper scenarios")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    safety = {} if args.gamma is None else {"gamma": args.gamma}
    jobs = [(t, args.seed, args.duration, safety) for t in range(args.n)]
    rows: list[dict[str, Any]] = []
    with (
        Progress(disable=args.no_progress) as bar,
        ProcessPoolExecutor(args.workers) as pool,
    ):
        task = bar.add_task(f"{args.n} random hexagon starts x {len(VARIANTS)} variants", total=args.n)
        for r in pool.map(random_trial, jobs):
            rows.append(r)
            bar.advance(task)
    res: dict[str, Any] = {
        "settings": {"n": args.n, "duration_s": args.duration, "seed": args.seed, "safety": safety},
        "random_hexagon": digest(rows),
        "trials": rows,
    }
    for v in VARIANTS:
        d = res["random_hexagon"][v]
        lo, hi = d["success_ci"]
        print(
            f"{v:14s} success {100 * d['success']:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]  close approaches "
            f"{100 * d['close_approach']:.1f}%  min margin {d['min_margin_m']:+.4f} m  t_conv median "
            f"{d['t_conv_median_s']} s  escapes {d['escapes_total']} in {d['trials_with_escape']} trials  "
            f"outcomes {d['outcomes']}"
        )
    print(f"paired: {res['random_hexagon']['paired']}")
    if not args.no_paper:
        res["paper"] = paper(not args.no_progress)
        for row in res["paper"]:
            off, on = row["off"], row["on"]
            print(
                f"{row['scenario']:28s} off: {off['outcome']:10s} t {off['t_conv']} s margin {off['margin']:+.4f} m | "
                f"on: {on['outcome']:10s} t {on['t_conv']} s margin {on['margin']:+.4f} m "
                f"active {on['active']} escapes {on['escapes']}"
            )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {args.out}")
    return res


if __name__ == "__main__":
    main()
