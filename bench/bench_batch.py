"""Benchmark of the batch simulator: where the time goes, and what each option costs.

0. The law's one transcendental, ``agent.law.sinh``, per element, against the C library's ``sinh``: each in numpy
   over an array and compiled in a loop (numba).
1. Profile: one chunk of trials of the paper's hexagon on one thread, each phase timed with the thread's CPU clock:
   the output steps' kernels (``kernels.step.advance``: distances, ``pair_sinh``, field, rates, integrator, the
   end-of-step pair distances), the shape-error samples (compiled, ``kernels.metrics``), the state as arrays, and the
   rest (Python).
2. Variants of the 10,000-trial hexagon run: threads, integrator order, method, the network model, unicycles.
3. Cost per agent-step against the number of agents (grid formations, one thread).

Sections 1-3 time the law alone (the safety filter off). ``--safety`` times only what the filter costs: the profile
of section 1 with the filter off and on (``--profile-trials`` hexagon trials, 10 s), then the same random starts of
the hexagon and of a ``--grid-agents`` grid (30; its trials that reach the substep limit make it take minutes; 0
skips it), filter off and on alternately (``--rounds`` times), one chunk on one thread, CPU agent-steps/s (the
thread's clock) and their ratio on/off.

Speeds are agent-steps/s of wall time, with ratios against the plain per-agent loop of ``bench_law.py`` timed
in the same run; the profile is CPU time, so other load on the machine counts less. With worker processes the
CPU time of the parent alone is not the work done, so the variants report wall time only.

    .venv/bin/python bench/bench_batch.py --trials 10000 --out runs/bench-batch.json
    .venv/bin/python bench/bench_batch.py --safety --trials 1024 --duration 30 --grid-agents 0 \
        --out docs/performance/bench-batch-safety.json
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any

import numba as nb
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_law import DT, AgentLoop, starts, write_result

import simfleet.batch.engine as batch_mod
from agent import law
from agent.defaults import configs_dir
from agent.formation import load_formation
from agent.safetyspec import SafetySpec
from simfleet.batch.engine import BatchSpec, NetworkSpec
from simfleet.batch.kernels import step as kernels_step
from simfleet.batch.run import default_workers, run_batch, run_chunk
from simfleet.experiments.runs import large_formation
from simfleet.world.scenario import RobotSpec
from simfleet.world.starts import start_poses, trial_seeds


def profile(spec: BatchSpec, pose: np.ndarray) -> dict[str, Any]:
    """CPU time per phase of :func:`simfleet.batch.run.run_chunk` on the calling thread."""
    spent: dict[str, float] = {}
    originals: list[tuple[Any, str, Any]] = []

    def wrap(mod: Any, name: str, label: str) -> None:
        fn = getattr(mod, name)
        originals.append((mod, name, fn))

        def timed(*a: Any, **k: Any) -> Any:
            t = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.thread_time() - t

        setattr(mod, name, timed)

    wrap(kernels_step, "advance", "advance (distances, sinh, field, integrator)")
    wrap(batch_mod.BatchSim, "shape_error", "shape-error samples (compiled)")
    wrap(batch_mod.BatchSim, "_per_trial", "state to (trials, N, 2)")
    try:
        t0 = time.thread_time()
        run_chunk(spec, pose)
        total = time.thread_time() - t0
    finally:
        for mod, name, fn in originals:
            setattr(mod, name, fn)
    agent_steps = len(pose) * spec.formation.n_agents * spec.n_steps
    spent["Python and the rest"] = total - sum(spent.values())
    rows = [
        {"phase": k, "cpu_s": v, "ns_per_agent_step": 1e9 * v / agent_steps, "share": v / total}
        for k, v in spent.items()
    ]
    return {"trials": len(pose), "cpu_s": total, "ns_per_agent_step": 1e9 * total / agent_steps, "phases": rows}


_law_sinh = nb.njit(cache=True, error_model="numpy")(law.pair_sinh)


@nb.njit(cache=True, error_model="numpy")
def compiled_law_sinh(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.size):
        out[i] = _law_sinh(x[i], 1.0, 0.0)


@nb.njit(cache=True, error_model="numpy")
def compiled_libm_sinh(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.size):
        out[i] = np.sinh(x[i])


def primitives() -> dict[str, float]:
    """ns per element of ``sinh`` over the arguments a hexagon's pairs see, best of 7: ``agent.law.sinh`` and the C
    library's, each in numpy and compiled."""
    x = (np.random.default_rng(0).uniform(0.3, 2.0, 90_000) - 0.2) / 0.1123
    out = np.empty_like(x)
    compiled_law_sinh(x, out)
    compiled_libm_sinh(x, out)
    res = {}
    for name, fn in (
        ("numpy agent.law.sinh", lambda: law.sinh(x)),
        ("numpy np.sinh (C library)", lambda: np.sinh(x)),
        ("compiled agent.law.sinh (SIMD)", lambda: compiled_law_sinh(x, out)),
        ("compiled np.sinh (C library, a call each)", lambda: compiled_libm_sinh(x, out)),
    ):
        best = np.inf
        for _ in range(7):
            t0 = time.thread_time()
            for _ in range(10):
                fn()
            best = min(best, time.thread_time() - t0)
        res[name] = 1e9 * best / (10 * x.size)
        print(f"{name:>44s}: {res[name]:5.1f} ns per element (best of 7)", flush=True)
    return res


def safety_cost(trials: int, duration: float, rounds: int, grid_agents: int) -> list[dict[str, Any]]:
    """CPU agent-steps/s of one chunk on this thread, the filter off and on alternately; best of ``rounds`` each.
    The hexagon, then a grid of ``grid_agents`` (none if 0)."""
    rows = []
    formations = [load_formation(configs_dir() / "formations" / "hexagon.yaml")]
    formations += [large_formation("grid", grid_agents)] if grid_agents else []
    for f in formations:
        seeds = trial_seeds(0, np.arange(trials))
        pose = start_poses("random", f, seeds)
        specs = {on: BatchSpec(formation=f, duration=duration, dt=DT).with_safety(on) for on in (False, True)}
        for spec in specs.values():
            run_chunk(dataclasses.replace(spec, duration=0.1), pose[:8], seeds[:8])
        best = {False: np.inf, True: np.inf}
        runs = {}
        for _ in range(rounds):
            for on, spec in specs.items():
                t0 = time.thread_time()
                runs[on] = run_chunk(spec, pose, seeds)
                best[on] = min(best[on], time.thread_time() - t0)
        steps = trials * f.n_agents * specs[False].n_steps
        rate = {on: steps / best[on] for on in best}
        row = {
            "formation": f.name,
            "agents": f.n_agents,
            "trials": trials,
            "duration_s": duration,
            "agent_steps_per_cpu_s_off": rate[False],
            "agent_steps_per_cpu_s_on": rate[True],
            "ratio_on_off": rate[True] / rate[False],
            "substeps_per_step_off": float(runs[False].substeps.mean() / specs[False].n_steps),
            "substeps_per_step_on": float(runs[True].substeps.mean() / specs[True].n_steps),
            "filter_active_share": float(runs[True].safety_active_steps.sum() / steps),
            "trials_below_clearance_off": int((runs[False].min_clearance_margin < 0).sum()),
            "trials_below_clearance_on": int((runs[True].min_clearance_margin < 0).sum()),
        }
        rows.append(row)
        print(f"{f.name:>10s} ({f.n_agents} agents, {trials} trials, {duration:g} s): off {rate[False]:.3g}, "
              f"on {rate[True]:.3g} CPU agent-steps/s, on/off {row['ratio_on_off']:.2f}; substeps per step "
              f"{row['substeps_per_step_off']:.2f} / {row['substeps_per_step_on']:.2f}; filter active in "
              f"{100 * row['filter_active_share']:.1f}% of agent-steps; trials below clearance "
              f"{row['trials_below_clearance_off']} / {row['trials_below_clearance_on']}", flush=True)  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--profile-trials", type=int, default=1024)
    ap.add_argument("--sizes", type=int, nargs="*", default=[10, 25, 50, 100])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--safety", action="store_true", help="only the safety filter's cost (on against off)")
    ap.add_argument("--rounds", type=int, default=2, help="--safety: alternate runs per setting (best kept)")
    ap.add_argument("--grid-agents", type=int, default=30, help="--safety: the grid's size after the hexagon (0: none)")
    args = ap.parse_args(argv)

    load_before = os.getloadavg()[0]
    if args.safety:
        f = load_formation(configs_dir() / "formations" / "hexagon.yaml")
        pose = starts(f, args.profile_trials)
        profiles = {}
        for on in (False, True):
            spec = BatchSpec(formation=f, duration=10.0, dt=DT, safety=SafetySpec(enabled=on))
            run_chunk(dataclasses.replace(spec, duration=0.1), pose[:8])
            profiles[f"filter {'on' if on else 'off'}"] = prof = profile(spec, pose)
            print(f"profile, filter {'on' if on else 'off'}, {prof['trials']} trials, 10 s, one thread: "
                  f"{prof['ns_per_agent_step']:.1f} CPU ns per agent-step", flush=True)  # fmt: skip
            for r in prof["phases"]:
                print(f"  {r['phase']:>44s}: {r['ns_per_agent_step']:6.1f} ns ({100 * r['share']:4.1f}%)")
        rows = safety_cost(args.trials, args.duration, args.rounds, args.grid_agents)
        return write_result({"profiles": profiles, "safety_cost": rows}, load_before, args.out)
    f = load_formation(configs_dir() / "formations" / "hexagon.yaml")
    pose = starts(f, args.trials)
    spec = BatchSpec(formation=f, duration=args.duration, dt=DT, safety=SafetySpec(enabled=False))
    run_batch(spec, pose[:64], workers=1)
    loop = AgentLoop(f)
    w0 = time.perf_counter()
    loop.run(pose[0, :, :2], 1000)
    loop_rate = 1000 * f.n_agents / (time.perf_counter() - w0)
    print(f"per-agent loop: {loop_rate:.3g} agent-steps/s", flush=True)

    prims = primitives()
    prof = profile(spec, pose[: args.profile_trials])
    print(f"\nprofile, {prof['trials']} trials on one thread: {prof['ns_per_agent_step']:.1f} CPU ns per agent-step")
    for r in prof["phases"]:
        print(f"  {r['phase']:>40s}: {r['ns_per_agent_step']:6.1f} ns ({100 * r['share']:4.1f}%)")

    workers = default_workers()
    uni = RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)
    variants: list[tuple[str, BatchSpec, int, bool]] = [
        (f"proposed, Euler, {workers} processes", spec, workers, True),
        (f"proposed, Euler, {workers} threads", spec, workers, False),
        ("proposed, Euler, 1 worker", spec, 1, False),
        (f"proposed, Heun, {workers} processes", dataclasses.replace(spec, order=2), workers, True),
        (f"conventional, Euler, {workers} processes", dataclasses.replace(spec, method="conventional"), workers, True),
        (
            f"proposed, network (50 ms, 10% loss), {workers} processes",
            dataclasses.replace(spec, network=NetworkSpec(latency_s=0.05, loss=0.1)),
            workers,
            True,
        ),
        (
            f"proposed, unicycle 0.2 m/s 0.9 rad/s, {workers} processes",
            dataclasses.replace(spec, robot=uni),
            workers,
            True,
        ),
    ]
    rows = []
    print()
    for name, sp, w, procs in variants:
        run_batch(sp, pose[:64], workers=1)
        run_batch(sp, pose[:2048], workers=w, processes=procs)
        w0 = time.perf_counter()
        run_batch(sp, pose, workers=w, processes=procs)
        wall = time.perf_counter() - w0
        steps = args.trials * f.n_agents * sp.n_steps
        rows.append({"variant": name, "wall_s": wall, "agent_steps_per_s": steps / wall,
                     "ratio_vs_loop": steps / wall / loop_rate})  # fmt: skip
        print(f"{name:>56s}: {steps / wall:9.3g} agent-steps/s (x{steps / wall / loop_rate:5.0f})", flush=True)

    scaling = []
    print()
    for n in args.sizes:
        fn = large_formation("grid", n)
        sp = BatchSpec(formation=fn, duration=2.0, dt=DT, safety=SafetySpec(enabled=False))
        seeds = trial_seeds(0, np.arange(256))
        p = start_poses("random", fn, seeds)
        run_chunk(sp, p[:8])
        c0 = time.process_time()
        run_chunk(sp, p)
        cpu = time.process_time() - c0
        per = 1e9 * cpu / (len(p) * n * sp.n_steps)
        scaling.append({"agents": n, "edges": len(fn.edges), "cpu_ns_per_agent_step": per})
        print(f"grid of {n:3d} agents ({len(fn.edges)} edges): {per:6.1f} CPU ns per agent-step", flush=True)

    result = {
        "loop_agent_steps_per_s": loop_rate,
        "sinh_ns_per_element": prims,
        "profile": prof,
        "variants": rows,
        "scaling": scaling,
    }
    return write_result(result, load_before, args.out)


if __name__ == "__main__":
    main()
