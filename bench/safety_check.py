"""What the safety filter costs and buys: every shape from random and line starts, filter off and on.

Each trial runs in the single-process simulator (:func:`simfleet.sim.engine.run_scenario`) three times from the
same start: the filter off (the published law alone), on without the deadlock escape, and on with it (the
default). Cases (:func:`cases`): the hexagon, rectangle, square and two-triangles formations of ``configs/``
from the Monte-Carlo experiments' ``random`` and ``line`` starts (``simfleet.world.starts``), holonomic point
robots (clearance ``delta``), ``--duration`` s each; random 10- and 30-robot shapes (random target points, random
starts, 40 s at 0.02 s, as the simulator's tests); TurtleBot3 burger unicycles (footprint, L = 0.05 m,
0.22 m/s, 2.84 rad/s) forming the hexagon and the square from random starts with their bodies apart, 40 s.
Starts and random targets come from ``(--seed, trial)`` alone.

Per case and variant: trials formed (outcome ``formed``) with a 95% Wilson interval in the JSON, close
approaches (trials in which some pair, connected or not, came closer than its clearance at an output step), the
smallest clearance margin, the median convergence time of the formed trials, and the escapes. Then each paper
scenario (``configs/scenarios/*.yaml``, its own duration) with the filter off and on, unless ``--no-paper``.

    .venv/bin/python bench/safety_check.py --n 6 --workers 2 --no-paper --out runs/safety-check.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from rich.progress import Progress

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.defaults import configs_dir
from simfleet.experiments.groups import wilson
from simfleet.sim.engine import run_scenario, summarize_run
from simfleet.world.scenario import RandomStart, Scenario, build_scenario, load_scenario, random_positions
from simfleet.world.starts import start_pose, trial_seeds

VARIANTS = ("off", "on, no escape", "on")
SHAPES = ("hexagon", "rectangle", "square", "two-triangles")
TB3 = {"model": "unicycle", "L": 0.05, "v_max": 0.22, "w_max": 2.84, "turtlebot3": "burger"}


@dataclasses.dataclass(frozen=True)
class Case:
    """A family of trials: a formation (a configs file, or ``random-N`` for N random target points), a robot, a
    start kind (``random`` or ``line``) and the simulated seconds per trial."""

    name: str
    formation: str
    robot: dict[str, Any]
    start: str
    duration: float
    dt: float = 0.01


def cases(duration: float) -> list[Case]:
    out = [Case(f"{f}/{k}", f, {"model": "holonomic"}, k, duration) for f in SHAPES for k in ("random", "line")]
    out += [Case(f"random-{n}/random", f"random-{n}", {"model": "holonomic"}, "random", 40.0, 0.02) for n in (10, 30)]
    out += [Case(f"burger-{f}/random", f, TB3, "random", 40.0) for f in ("hexagon", "square")]
    return out


def random_targets(n: int, seed: int) -> list[list[float]]:
    """``n`` target points 0.45 m apart or more in a box of side ``0.8 sqrt(n)`` m (as the simulator's tests)."""
    half = 0.4 * n**0.5
    box = RandomStart(seed=seed, low=(-half, -half), high=(half, half), min_separation=0.45)
    pts: list[list[float]] = random_positions(n, box, 0.2).tolist()
    return pts


def trial_scenario(case: Case, trial: int, seed: int, safety: dict[str, Any]) -> Scenario:
    """One trial of ``case``: its own start (and its own targets for a random formation), from (seed, trial) only."""
    s = int(trial_seeds(seed, np.array([trial]))[0] % 2**31)
    if case.formation.startswith("random-"):
        n = int(case.formation.split("-")[1])
        formation: Any = {"name": case.formation, "agents": n, "targets": random_targets(n, s)}
    else:
        formation = str(configs_dir() / "formations" / f"{case.formation}.yaml")
    spec: dict[str, Any] = {
        "name": f"{case.name}-{trial}",
        "formation": formation,
        "robot": case.robot,
        "start": {"positions": [[0.0, 0.0]]},
        "duration": case.duration,
        "dt": case.dt,
        "safety": safety,
    }
    if case.robot["model"] == "unicycle":
        # bodies apart at the start: a pair that starts inside its clearance is no test of the filter
        half = 1.5 + 0.3 * (len(formation["targets"]) if isinstance(formation, dict) else 6) ** 0.5
        spec["start"] = {"random": {"seed": s, "low": [-half, -half], "high": [half, half], "min_separation": 0.5}}
        return build_scenario(spec, f"{case.name}.yaml")
    sc = build_scenario({**spec, "start": {"line": {"from": [0.0, 0.0], "to": [9.0, 0.0]}}}, f"{case.name}.yaml")
    if case.formation.startswith("random-"):
        n = sc.formation.n_agents
        half = 0.6 * n**0.5
        box = RandomStart(seed=s, low=(-half, -half), high=(half, half))
        pose = np.column_stack((random_positions(n, box, 1.5 * sc.formation.delta), np.zeros(n)))
    else:
        pose = start_pose(case.start, sc.formation, np.uint64(s))  # type: ignore[arg-type]
    return dataclasses.replace(sc, start_pose=pose)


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


def trial_job(args: tuple[Case, int, int, dict[str, Any]]) -> dict[str, Any]:
    case, trial, seed, safety = args
    sc = trial_scenario(case, trial, seed, safety)
    return {"case": case.name, "trial": trial, **{v: one_run(variant(sc, v)) for v in VARIANTS}}


def interval(k: int, n: int) -> tuple[float, float]:
    """The 95% Wilson interval of ``k / n`` (the experiments' own, :func:`simfleet.experiments.groups.wilson`)."""
    w = wilson(k, n)
    return (0.0, 1.0) if n == 0 else (w["lo"], w["hi"])


def digest(rows: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(rows)
    out: dict[str, Any] = {}
    for v in VARIANTS:
        runs = [r[v] for r in rows]
        k = sum(r["outcome"] == "formed" for r in runs)
        close = sum(r["margin"] < 0.0 for r in runs)
        times = [r["t_conv"] for r in runs if r["outcome"] == "formed"]
        out[v] = {
            "n": n,
            "formed": k,
            "close": close,
            "success": k / n,
            "success_ci": interval(k, n),
            "close_approach": close / n,
            "close_approach_ci": interval(close, n),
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
    ap.add_argument("--n", type=int, default=12, help="trials per case (a 30-robot case: a third of them)")
    ap.add_argument("--duration", type=float, default=15.0, help="simulated seconds per trial of a fixed shape")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1, choices=(1, 2), help="processes (the machine is shared)")
    ap.add_argument("--cases", help="comma-separated case names or prefixes (default: all)")
    ap.add_argument("--gamma", type=float, help="override the filter's gamma (1/s)")
    ap.add_argument("--no-paper", action="store_true", help="skip the paper scenarios")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    safety = {} if args.gamma is None else {"gamma": args.gamma}
    chosen = cases(args.duration)
    if args.cases:
        want = args.cases.split(",")
        chosen = [c for c in chosen if any(c.name.startswith(w) for w in want)]
    jobs = [
        (c, t, args.seed, safety)
        for c in chosen
        for t in range(max(1, args.n // 3) if c.formation == "random-30" else args.n)
    ]
    rows: list[dict[str, Any]] = []
    with (
        Progress(disable=args.no_progress) as bar,
        ProcessPoolExecutor(args.workers) as pool,
    ):
        task = bar.add_task(f"{len(jobs)} trials x {len(VARIANTS)} variants", total=len(jobs))
        for r in pool.map(trial_job, jobs):
            rows.append(r)
            bar.advance(task)
    res: dict[str, Any] = {
        "settings": {"n": args.n, "duration_s": args.duration, "seed": args.seed, "safety": safety},
        "cases": {c.name: digest([r for r in rows if r["case"] == c.name]) for c in chosen},
        "trials": rows,
    }
    head = f"{'case':24s} {'variant':14s} {'formed':>7s} {'close':>6s} {'min margin m':>12s} {'t_conv med s':>12s}"
    print(head + " escapes")
    for name, d in res["cases"].items():
        for v in VARIANTS:
            x = d[v]
            t = "-" if x["t_conv_median_s"] is None else f"{x['t_conv_median_s']:.2f}"
            print(
                f"{name:24s} {v:14s} {x['formed']:>3d}/{x['n']:<3d} {x['close']:>6d} {x['min_margin_m']:>+12.4f} "
                f"{t:>12s} {x['escapes_total']}"
            )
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
