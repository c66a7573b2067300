"""The batch simulator's results, trial by trial, against golden numbers stored in ``golden_results.json``.

Every combination of formation (hexagon, rectangle), robot (holonomic, saturated unicycle), network model (none,
latency + loss + noise), method and integrator order runs ``TRIALS`` random starts in blocks of ``BLOCK`` lanes (the
last block padded), with the safety filter off (the law alone, as when the numbers were computed). Per trial the
outcome (status, when it left, substeps, relabelings) must be the same, and a checksum of the final state (poses,
smallest pair distance, last speed) equal to within 1e-12 of its magnitude.

The numbers were computed by the code before its kernels' parameters were grouped (commit d487171), on a machine with
AVX-512, and computed again by the code of the commit that pinned numpy's CPU kernels (:mod:`triform`) and fixed the
rotation of reconstructed formation targets, on a 2-core AMD EPYC (AVX2): every case's outcome was the same then,
except the rectangle's under the conventional method (its relabelings, and after them substeps and status), whose
relabeling decides near-ties by the last bits. Computed again when ``agent.law.pair_sinh`` became plain arithmetic
instead of the C library's ``sinh`` (within 3 ulp of it): every status, left-at and substep count the same, except the
rectangle's conventional cases (relabelings, and in one case substeps, again its near-ties). Computed again when the
batch's shape-error samples were compiled (:mod:`simfleet.batch.kernels.metrics`, within a few ulp of numpy's): only
the SHA-256 moved, and with the numpy sampler put back the code gives the file's earlier hashes in every case (the
state itself bit for bit). A change of the law or of the integrator changes them on purpose; then regenerate the file
and say why in the commit:

    PYTHONPATH=$PWD .venv/bin/python tests/simfleet/batch/test_golden_results.py --write
"""

from __future__ import annotations

import triform  # noqa: F401  # isort: skip  (as a script too: numpy's CPU kernels pinned before numpy loads)
import argparse
import hashlib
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
from simfleet.world.scenario import RobotSpec
from simfleet.world.starts import start_poses, trial_seeds

GOLDEN = Path(__file__).with_name("golden_results.json")
TRIALS = 20
BLOCK = 8
DURATION_S = 3.0
UNICYCLE = RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)
NETWORK = NetworkSpec(latency_s=0.03, loss=0.2, noise_m=0.002)
CASES = [
    f"{formation}-{robot}-{network}-{method}-order{order}"
    for formation, robot, network, method, order in itertools.product(
        ("hexagon", "rectangle"), ("holonomic", "unicycle"), ("exact", "network"), ("proposed", "conventional"), (1, 2)
    )
]


def run_case(name: str) -> BatchRun:
    formation, robot, network, method, order = name.split("-")
    f = load_formation(configs_dir() / "formations" / f"{formation}.yaml")
    spec = BatchSpec(
        formation=f,
        method=method,  # type: ignore[arg-type]
        robot=UNICYCLE if robot == "unicycle" else RobotSpec(),
        duration=DURATION_S,
        network=NETWORK if network == "network" else NetworkSpec(),
        order=int(order.removeprefix("order")),
        safety=SafetySpec(enabled=False),
    )
    seeds = trial_seeds(CASES.index(name), np.arange(TRIALS))
    return run_batch(spec, start_poses("random", f, seeds), seeds, block=BLOCK, workers=1)


def _features(run: BatchRun) -> np.ndarray:
    """Per trial: final poses (heading as cosine and sine, so no wrap at pi), smallest pair distance, last speed."""
    pose = run.final_pose
    return np.concatenate(
        (
            pose[..., :2].reshape(len(pose), -1),
            np.cos(pose[..., 2]),
            np.sin(pose[..., 2]),
            run.min_pair_distance[:, None],
            run.final_speed[:, None],
        ),
        axis=1,
    )


def _weights(n: int) -> np.ndarray:
    return 1.0 + np.arange(n) / n


def summary(run: BatchRun) -> dict[str, Any]:
    feats = _features(run)
    w = _weights(feats.shape[1])
    left = np.where(np.isnan(run.left_at_s), -1, np.round(run.left_at_s / run.spec.dt)).astype(np.int64)
    exact = np.concatenate((run.final_pose.ravel(), run.min_pair_distance, run.final_speed, run.shape_error.ravel()))
    return {
        "status": run.status.tolist(),
        "left_at_step": left.tolist(),
        "substeps": run.substeps.tolist(),
        "relabelings": run.relabelings.tolist(),
        "checksum": (feats @ w).tolist(),
        "checksum_scale": np.abs(feats) @ w,
        "sha256": hashlib.sha256(exact.tobytes()).hexdigest(),
    }


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(GOLDEN.read_text())
    return data


@pytest.mark.parametrize("name", CASES)
def test_results_equal_the_golden_numbers_trial_by_trial(name: str, golden: dict[str, Any]) -> None:
    want = golden["cases"][name]
    got = summary(run_case(name))
    for key in ("status", "left_at_step", "substeps", "relabelings"):
        assert got[key] == want[key], key
    diff = np.abs(np.asarray(got["checksum"]) - np.asarray(want["checksum"]))
    assert (diff <= 1e-12 * got["checksum_scale"]).all(), f"largest checksum change {diff.max():.3g}"


def test_the_golden_cases_cover_outcomes_and_steps() -> None:
    """The stored numbers are worth comparing with: trials that converge, trials frozen on the way, relabelings."""
    cases = json.loads(GOLDEN.read_text())["cases"]
    assert sorted(cases) == sorted(CASES)
    status = np.concatenate([c["status"] for c in cases.values()])
    assert (status == 0).mean() > 0.5 and (status != 0).any()
    assert sum(sum(c["relabelings"]) for c in cases.values()) > 0
    assert min(min(c["substeps"]) for c in cases.values()) > 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", action="store_true", help=f"write {GOLDEN.name} from the code on PYTHONPATH")
    args = ap.parse_args()
    import simfleet.batch.engine as engine

    print(f"code: {Path(engine.__file__).parents[2]}")
    cases = {name: summary(run_case(name)) for name in CASES}
    for c in cases.values():
        del c["checksum_scale"]
    for name, c in cases.items():
        print(f"{name:45s} ok {c['status'].count(0):2d}/{TRIALS}  substeps {sum(c['substeps']):8d}  {c['sha256'][:12]}")
    if args.write:
        data = {"source": "d487171, again with fixed target rotation", "cases": cases}
        GOLDEN.write_text(json.dumps(data, separators=(",", ":")) + "\n")
        print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
