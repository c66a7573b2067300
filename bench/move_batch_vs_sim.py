"""A moving formation in both simulators: ``move-square-path`` (the square of Experiment 1 led 3 m) run once by
``simfleet.sim.engine`` (RK4) and once by the batch simulator (one trial, Euler substeps), the safety filter on;
the move fields of each (``simfleet.sim.summary.move_metrics``), the clearance and the overlaps.

    .venv/bin/python bench/move_batch_vs_sim.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.metrics import shape_error
from simfleet.batch.engine import BatchSpec
from simfleet.batch.run import run_batch
from simfleet.sim.engine import run_scenario, summarize_run
from simfleet.sim.summary import move_metrics
from simfleet.world.scenario import load_scenario


def main() -> None:
    sc = load_scenario("move-square-path")
    assert sc.reference is not None
    s = summarize_run(run_scenario(sc))
    sim = {
        "move_max_shape_error_m": s.move_max_shape_error_m,
        "move_max_centroid_lag_m": s.move_max_centroid_lag_m,
        "min_clearance_margin_m": s.min_clearance_margin_m,
        "footprint_overlaps": s.footprint_overlaps,
    }
    spec = BatchSpec.from_scenario(sc)
    run = run_batch(spec, sc.start_pose[None], sample_every=1, record=True)
    assert run.trajectory is not None
    p = run.trajectory[:, 0]
    m = move_metrics(run.t, p, sc.reference, shape_error(p, sc.formation.targets), spec.shape_tol)
    batch = {
        "move_max_shape_error_m": m["move_max_shape_error_m"],
        "move_max_centroid_lag_m": m["move_max_centroid_lag_m"],
        "min_clearance_margin_m": float(run.min_clearance_margin[0]),
        "footprint_overlaps": int(run.footprint_overlaps[0]),
    }
    print(json.dumps({"scenario": sc.name, "sim": sim, "batch": batch}, indent=1))


if __name__ == "__main__":
    main()
