"""Where the whole ``triform experiment montecarlo`` command spends the time outside its batch: a timeline.

Runs the command in this process (``triform.cli.main``) with its stages wrapped to note when each starts and ends:
``run_groups``, every ``run_batch`` (and the kernels' loading in it), the two figures and the results; prints
seconds since the process's start. The batch is what the ``run_batch`` calls span; the rest is the fixed cost
``bench_experiment.py`` divides by it. The wrapped modules are imported before the command starts (matplotlib with
them), so the command's imports overlap its workers differently from a plain run: ``bench_experiment.py`` measures
the plain command.

    .venv/bin/python bench/experiment_timeline.py --trials 10000
"""

from __future__ import annotations

import argparse
import functools
import importlib
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

T0 = time.perf_counter()
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10_000)
    ap.add_argument("--formation", default="hexagon")
    args = ap.parse_args()
    marks: list[tuple[float, str]] = []

    def mark(name: str) -> None:
        marks.append((time.perf_counter() - T0, name))

    def wrap(modname: str, attr: str, label: str) -> Callable[..., Any]:
        m = importlib.import_module(modname)
        f = getattr(m, attr)

        @functools.wraps(f)
        def timed(*a: Any, **k: Any) -> Any:
            mark(f"{label} starts")
            try:
                return f(*a, **k)
            finally:
                mark(f"{label} ends")

        setattr(m, attr, timed)
        return timed

    mark("this script runs")
    import triform.cli as cli

    # every module that imported a wrapped name gets the wrapped one
    groups_run = wrap("simfleet.experiments.groups", "run_groups", "run_groups")
    importlib.import_module("simfleet.experiments.runs").run_groups = groups_run
    wrap("simfleet.batch.run", "_kernels_here", "kernels loaded here (or the workers that loaded them waited for)")
    batch = wrap("simfleet.batch.run", "run_batch", "run_batch")
    importlib.import_module("simfleet.experiments.groups").run_batch = batch
    wrap("simfleet.experiments.plots", "plot_outcomes", "outcomes figure")
    wrap("simfleet.experiments.plots", "plot_convergence", "convergence figure")
    wrap("simfleet.experiments.runs", "_write_results", "results.json")
    with tempfile.TemporaryDirectory(prefix="timeline-") as tmp:
        sys.argv = ["triform", "experiment", "montecarlo", args.formation, "--method", "proposed", "--trials",
                    str(args.trials), "--duration", "30", "--fresh", "--out", f"{tmp}/run", "--safety"]  # fmt: skip
        try:
            cli.main()
        except SystemExit as exc:
            if exc.code:
                raise
        mark("the command returns")
    batches = [t for t, n in marks if n.startswith("run_batch")]
    for t, n in marks:
        print(f"{t:8.3f} s  {n}")
    end = marks[-1][0]
    print(f"before the first batch {batches[0]:.2f} s, the batches {batches[-1] - batches[0]:.2f} s, after them "
          f"{end - batches[-1]:.2f} s (the interpreter's own start before this script is not counted)")  # fmt: skip


if __name__ == "__main__":
    main()
