"""Benchmark of the law: agent-steps per second for one fleet and for a batch, against a plain per-agent loop.

Every path integrates the paper's hexagon (holonomic robots, the proposed law) from random starts at the
default step dt = 0.01 s; an *agent-step* is one agent advanced by one step ``dt``.

- ``loop``: a plain per-agent Python loop. Each agent gathers its neighbours' relative vectors and calls
  :func:`agent.law.agent_velocity`, as one agent process does; then an Euler step. Timed on a short run and
  counted per agent-step (its cost does not depend on how many fleets there are).
- ``numpy``: :func:`agent.law.fleet_field` over (trials, N, 2) and an Euler step, no step bounds: the
  straightforward numpy batch.
- ``batch``: :class:`simfleet.batch.engine.BatchSim` stepped alone (compiled kernels over ``agent.law``'s elementwise
  functions, numpy ``pair_sinh``), bounded substeps, one thread.
- ``run_batch``: :func:`simfleet.batch.run.run_batch`, the path of every experiment: chunks of trials on one
  worker process per core, shape errors sampled every 0.1 s with ``agent.metrics``.

Speeds are reported as agent-steps/s and as ratios against ``loop`` measured in the same run: the machine is
shared, so the ratios are what to compare. The numba kernels are compiled (or loaded from the cache) before
any timing.

    .venv/bin/python bench/bench_law.py --trials 10000 --duration 30 --out runs/bench-law.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent import law
from agent.defaults import configs_dir
from agent.formation import Formation, load_formation
from agent.law import agent_velocity, fleet_field, plan
from agent.safetyspec import SafetySpec
from agent.types import FloatArray
from simfleet.batch.engine import BatchSim, BatchSpec
from simfleet.batch.run import default_workers, run_batch
from simfleet.world.scenario import RandomStart, random_positions

DT = 0.01


@dataclass
class Row:
    path: str
    trials: int
    steps: int
    agents: int
    wall_s: float
    cpu_s: float

    @property
    def agent_steps(self) -> int:
        return self.trials * self.steps * self.agents

    @property
    def rate(self) -> float:
        return self.agent_steps / self.wall_s


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def starts(f: Formation, trials: int, seed: int = 0) -> FloatArray:
    """Random starts in [-1, 1]^2, every pair 1.5 delta apart (``simfleet.world.scenario.random_positions``)."""
    pts = np.array([random_positions(f.n_agents, RandomStart(seed=seed + t), f.delta) for t in range(trials)])
    return np.concatenate((pts, np.zeros((trials, f.n_agents, 1))), axis=2)


class AgentLoop:
    """Each agent's own view: its neighbours (with k, alpha) and its rotations of the triplets."""

    def __init__(self, f: Formation) -> None:
        self.f = f
        self.nbr: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.rot: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        for i in range(f.n_agents):
            js, ks, als = [], [], []
            for (a, b), k, al in zip(f.edges.tolist(), f.edge_k, f.edge_alpha, strict=True):
                if i in (a, b):
                    js.append(b if a == i else a)
                    ks.append(k)
                    als.append(al)
            self.nbr.append((np.array(js), np.array(ks), np.array(als)))
            tj, tk, tg, tz = [], [], [], []
            for t, g, z in zip(f.triplets.tolist(), f.tri_gain, f.tri_area, strict=True):
                if i in t:
                    r = t.index(i)
                    tj.append(t[(r + 1) % 3])
                    tk.append(t[(r + 2) % 3])
                    tg.append(g)
                    tz.append(z)
            self.rot.append((np.array(tj), np.array(tk), np.array(tg), np.array(tz)))

    def velocities(self, p: FloatArray) -> FloatArray:
        u = np.empty_like(p)
        for i in range(self.f.n_agents):
            js, ks, als = self.nbr[i]
            tj, tk, tg, tz = self.rot[i]
            u[i] = agent_velocity(p[i] - p[js], ks, als, self.f.delta, p[i] - p[tj], p[i] - p[tk], tg, tz)
        return u

    def run(self, p: FloatArray, steps: int) -> FloatArray:
        """Euler steps, with numpy's ``np.sinh`` (:func:`c_library_sinh`)."""
        p = p.copy()
        with c_library_sinh():
            for _ in range(steps):
                p = p + DT * self.velocities(p)
        return p


@contextmanager
def c_library_sinh() -> Iterator[None]:
    """Inside: ``agent.law.pair_sinh`` as numpy's ``np.sinh`` (the C library's), not the law's plain arithmetic.

    The law's own ``sinh`` is a few dozen array operations, made to vectorise when compiled: in numpy it is several
    times slower than ``np.sinh``. The numpy baselines take the faster one, what a straightforward numpy program
    would call, so the compiled paths are not measured against a handicapped baseline.
    """
    own = law.pair_sinh
    law.pair_sinh = lambda dist, k, delta: np.sinh((dist - delta) / k)  # type: ignore[assignment]
    try:
        yield
    finally:
        law.pair_sinh = own


def numpy_run(f: Formation, p: FloatArray, steps: int) -> FloatArray:
    """Fixed Euler steps, no bounds: some random starts blow up (overflow is silenced); the timing is the point.
    With numpy's ``np.sinh`` (:func:`c_library_sinh`)."""
    fp = plan(f.law_graph())
    p = p.copy()
    with np.errstate(all="ignore"), c_library_sinh():
        for _ in range(steps):
            p = p + DT * fleet_field(p, fp)
    return p


def batch_run(spec: BatchSpec, pose: FloatArray, steps: int) -> None:
    sim = BatchSim(spec, pose)
    for _ in range(steps):
        sim.step()


def best_of(fn: Callable[[], object], reps: int, rounds: int = 7) -> float:
    """Best mean wall time (s) of ``reps`` calls of ``fn``, over ``rounds``."""
    best = math.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / reps


def write_result(result: dict[str, Any], load_before: float, out: Path | None) -> dict[str, Any]:
    """Add the 1-minute load average before and after to ``result``, print it, and write the JSON to ``out``."""
    after = os.getloadavg()[0]
    result["load_average_1m"] = {"before": load_before, "after": after}
    print(f"load average (1 min) before {load_before:.2f}, after {after:.2f}")
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {out}")
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10_000, help="fleets in the batch")
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds of the batch runs")
    ap.add_argument("--loop-steps", type=int, default=3000, help="steps of the per-agent loop (one fleet)")
    ap.add_argument("--numpy-steps", type=int, default=100, help="steps of the numpy batch")
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    args = ap.parse_args(argv)

    load_before = os.getloadavg()[0]
    f = load_formation(configs_dir() / "formations" / "hexagon.yaml")
    n = f.n_agents
    steps = round(args.duration / DT)
    pose = starts(f, args.trials)
    one = pose[:1]
    loop = AgentLoop(f)
    np.testing.assert_allclose(loop.velocities(one[0, :, :2]), fleet_field(one[0, :, :2], plan(f.law_graph())))
    spec = BatchSpec(formation=f, duration=args.duration, dt=DT, safety=SafetySpec(enabled=False))
    batch_run(spec, pose[:64], 2)  # compile (or load) the kernels and start the worker processes before timing
    run_batch(spec, pose[:64], workers=1)
    run_batch(spec, pose[:2048], workers=default_workers())

    rows: list[Row] = []

    def add(path: str, trials: int, k: int, fn: Callable[[], object]) -> None:
        w, c = _timed(fn)
        rows.append(Row(path, trials, k, n, w, c))
        r = rows[-1]
        print(f"{path:>24s} {trials:6d} trials x {k:5d} steps: {r.rate:10.3g} agent-steps/s ({w:.2f} s)", flush=True)

    add("loop (one fleet)", 1, args.loop_steps, lambda: loop.run(one[0, :, :2], args.loop_steps))
    add("numpy (one fleet)", 1, steps, lambda: numpy_run(f, one[:, :, :2], steps))
    add("batch (one fleet)", 1, steps, lambda: batch_run(spec, one, steps))
    add("numpy (batch)", args.trials, args.numpy_steps, lambda: numpy_run(f, pose[..., :2], args.numpy_steps))
    add("batch, 1 thread", args.trials, steps, lambda: batch_run(spec, pose, steps))
    workers = default_workers()
    add(f"run_batch, {workers} processes", args.trials, steps, lambda: run_batch(spec, pose, workers=workers))
    base = rows[0].rate
    table = [
        {
            "path": r.path,
            "trials": r.trials,
            "steps": r.steps,
            "agent_steps": r.agent_steps,
            "wall_s": round(r.wall_s, 4),
            "cpu_s": round(r.cpu_s, 4),
            "agent_steps_per_s": r.rate,
            "ratio_vs_loop": r.rate / base,
        }
        for r in rows
    ]
    print()
    print("| path | trials x steps | agent-steps/s | x per-agent loop |")
    print("|---|---|---|---|")
    for t in table:
        print(
            f"| {t['path']} | {t['trials']} x {t['steps']} | {t['agent_steps_per_s']:.3g} | {t['ratio_vs_loop']:.0f} |"
        )
    result = {
        "formation": "hexagon",
        "dt": DT,
        "duration_s": args.duration,
        "workers": workers,
        "rows": table,
    }
    return write_result(result, load_before, args.out)


if __name__ == "__main__":
    main()
