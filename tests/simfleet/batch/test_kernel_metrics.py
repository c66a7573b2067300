"""The batch's compiled shape-error samples against :func:`agent.metrics.shape_error` of the same control points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.formation import load_formation
from agent.metrics import shape_error
from agent.safetyspec import SafetySpec
from simfleet.batch.engine import BatchSim, BatchSpec
from simfleet.world.starts import start_poses, trial_seeds

CONFIGS = Path(__file__).resolve().parents[3] / "configs" / "formations"


@pytest.mark.parametrize(("name", "method"), [("hexagon", "proposed"), ("rectangle", "conventional")])
def test_compiled_shape_errors_are_numpys_within_a_few_ulp(name: str, method: str) -> None:
    f = load_formation(CONFIGS / f"{name}.yaml")
    spec = BatchSpec(formation=f, duration=2.0, safety=SafetySpec(enabled=True), method=method)  # type: ignore[arg-type]
    seeds = trial_seeds(3, np.arange(150))  # not a multiple of the lanes: the last block is padded
    sim = BatchSim(spec, start_poses("random", f, seeds), seeds)
    relabeled = False
    for k in range(spec.n_steps):
        if k % 20 == 0:
            got, want = sim.shape_error(), shape_error(sim.points, f.targets)
            assert got.shape == (150,)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
            relabeled |= bool((sim.agent_in != np.arange(f.n_agents)).any())
        sim.step()
    assert relabeled == (method == "conventional")  # the conventional method's relabelings are followed
