"""Paper-style figures of a simulation: the formation and the trajectory with its shape error, edge cases included."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from agent.formation import Formation, build_formation
from simfleet.sim.plots import plot_formation, plot_trajectory
from tests.figures import assert_png

FORMATION_PX = ((5.5, 5.5), 120)
TRAJECTORY_PX = ((11.0, 5.0), 110)


def triangle() -> Formation:
    """The smallest formation: three agents, one triplet."""
    return build_formation({"name": "triangle", "agents": 3, "targets": [[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]]})


def grid_of_49() -> Formation:
    """Past every labelling threshold (12 agents for trajectories, 40 for formations)."""
    rng = np.random.default_rng(3)
    xy = np.stack(np.meshgrid(np.arange(7.0), np.arange(7.0)), axis=-1).reshape(-1, 2) * 0.5
    return build_formation({"name": "grid", "agents": 49, "targets": (xy + rng.normal(0, 0.05, xy.shape)).tolist()})


def approach(f: Formation, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(t (T,), points (T, N, 2)): from a line straight to the targets."""
    start = np.c_[np.arange(f.n_agents, dtype=float), np.zeros(f.n_agents)]
    s = np.linspace(0.0, 1.0, steps)[:, None, None]
    return np.linspace(0.0, 10.0, steps), (1 - s) * start + s * f.targets


@pytest.mark.parametrize("make", [triangle, grid_of_49])
def test_the_formation_figure(make: Callable[[], Formation], tmp_path: Path) -> None:
    f = make()
    out = tmp_path / "new" / "folder" / "formation.png"
    plot_formation(f, out)
    assert_png(out, *FORMATION_PX)


@pytest.mark.parametrize("make", [triangle, grid_of_49])
def test_the_trajectory_figure(make: Callable[[], Formation], tmp_path: Path) -> None:
    f = make()
    t, points = approach(f, 200)
    out = tmp_path / "new" / "trajectory.png"
    plot_trajectory(t, points, f, out, "approach", tolerance=0.05)
    assert_png(out, *TRAJECTORY_PX)


def test_trajectories_of_one_sample_none_and_an_exact_formation_still_draw(tmp_path: Path) -> None:
    f = triangle()
    at_targets = np.repeat(f.targets[None], 5, axis=0)  # a shape error of zero, on a log axis
    cases = {
        "one sample": (np.zeros(1), f.targets[None]),
        "no sample": (np.zeros(0), np.zeros((0, 3, 2))),
        "exact": (np.arange(5.0), at_targets),
    }
    for name, (t, points) in cases.items():
        out = tmp_path / f"{name}.png"
        plot_trajectory(t, points, f, out, name)  # the tolerance from the targets
        assert_png(out, *TRAJECTORY_PX)
