"""The batch simulator with the safety filter on, trial by trial, against numbers stored in ``golden_safety.json``.

The same cases as ``test_golden_results.py`` (formation, robot, network model, method) at order 1, the only order the
filter runs at, with the filter on. Per trial the outcome (status, when it left, substeps, relabelings) must be the
same, the filter's counts (active and infeasible agent-steps, escapes) too, and the final state, pair distances and
every shape-error sample equal bit for bit (their SHA-256).

The numbers were computed by the kernels before their lane loops were moved into the block functions and the
shape-error samples compiled (commit c909606), on a machine with AVX-512, and computed again by the code of the commit
that pinned numpy's CPU kernels (:mod:`triform`) and fixed the rotation of reconstructed formation targets, on a
2-core AMD EPYC (AVX2). There the kernels of c909606 give the same outcomes, filter counts and final-state checksums
as the current ones in every case, and shape-error samples that differ in their last bits (numpy's shape error then,
the compiled one now). Computed again when ``agent.law.pair_sinh`` became plain arithmetic instead of the C library's
``sinh``: the same statuses, left-at steps and filter counts, except the rectangle's conventional cases (relabelings;
in one case substeps and active agent-steps: its relabeling's near-ties). Computed again when the batch's shape-error
samples were compiled (:mod:`simfleet.batch.kernels.metrics`, within a few ulp of numpy's): only the SHA-256 moved,
and with the numpy sampler put back the code gives the file's earlier hashes in every case (the state itself bit for
bit). Computed again when ``gamma: auto`` gave small holonomic formations 5 1/s: the holonomic cases moved, the
unicycles' stayed bit for bit. A change of the law, the filter or the integrator changes them on purpose; then
regenerate the file and say why in the commit:

    PYTHONPATH=$PWD .venv/bin/python tests/simfleet/batch/test_golden_safety.py --write
"""

from __future__ import annotations

import triform  # noqa: F401  # isort: skip  (as a script too: numpy's CPU kernels pinned before numpy loads)
import argparse
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.defaults import configs_dir
from agent.formation import load_formation
from agent.safetyspec import SafetySpec
from simfleet.batch.engine import BatchSpec, NetworkSpec
from simfleet.batch.run import BatchRun, run_batch
from tests.simfleet.batch.test_golden_results import BLOCK, DURATION_S, NETWORK, TRIALS, UNICYCLE, summary

GOLDEN = Path(__file__).with_name("golden_safety.json")
GOLDEN_ESCAPE_ANGLE_DEG = 90.0
"""The escape angle the numbers were computed with (the default then): the file checks the kernels' arithmetic,
not the choice of defaults."""
CASES = [
    f"{formation}-{robot}-{network}-{method}"
    for formation, robot, network, method in itertools.product(
        ("hexagon", "rectangle"), ("holonomic", "unicycle"), ("exact", "network"), ("proposed", "conventional")
    )
]


def run_case(name: str) -> BatchRun:
    from simfleet.world.scenario import RobotSpec
    from simfleet.world.starts import start_poses, trial_seeds

    formation, robot, network, method = name.split("-")
    f = load_formation(configs_dir() / "formations" / f"{formation}.yaml")
    spec = BatchSpec(
        formation=f,
        method=method,  # type: ignore[arg-type]
        robot=UNICYCLE if robot == "unicycle" else RobotSpec(),
        duration=DURATION_S,
        network=NETWORK if network == "network" else NetworkSpec(),
        safety=SafetySpec(enabled=True, escape_angle_deg=GOLDEN_ESCAPE_ANGLE_DEG),
    )
    seeds = trial_seeds(100 + CASES.index(name), np.arange(TRIALS))
    return run_batch(spec, start_poses("random", f, seeds), seeds, block=BLOCK, workers=1)


def safety_summary(run: BatchRun) -> dict[str, Any]:
    out = summary(run)
    del out["checksum_scale"]
    out["safety_active_steps"] = run.safety_active_steps.tolist()
    out["safety_infeasible_steps"] = run.safety_infeasible_steps.tolist()
    out["deadlock_escapes"] = run.deadlock_escapes.tolist()
    return out


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(GOLDEN.read_text())
    return data


@pytest.mark.parametrize("name", CASES)
def test_results_with_the_filter_on_equal_the_stored_ones_bit_for_bit(name: str, golden: dict[str, Any]) -> None:
    want = golden["cases"][name]
    got = safety_summary(run_case(name))
    for key in want:
        assert got[key] == want[key], key


def test_the_stored_cases_cover_the_filter_at_work() -> None:
    """The stored numbers are worth comparing with: the filter binds, trials converge and some are frozen."""
    cases = json.loads(GOLDEN.read_text())["cases"]
    assert sorted(cases) == sorted(CASES)
    assert sum(sum(c["safety_active_steps"]) for c in cases.values()) > 0
    status = np.concatenate([c["status"] for c in cases.values()])
    assert (status == 0).mean() > 0.5


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help=f"write {GOLDEN.name} from the code on PYTHONPATH")
    args = ap.parse_args()
    cases = {name: safety_summary(run_case(name)) for name in CASES}
    for name, c in cases.items():
        print(f"{name:40s} ok {c['status'].count(0):2d}/{TRIALS}  active {sum(c['safety_active_steps']):6d}  "
              f"escapes {sum(c['deadlock_escapes']):3d}  {c['sha256'][:12]}")  # fmt: skip
    if args.write:
        data = {"source": "c909606, again with numpy's kernels pinned", "cases": cases}
        GOLDEN.write_text(json.dumps(data, separators=(",", ":")) + "\n")
        print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
