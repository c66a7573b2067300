"""Trial seeds and start poses: what numpy's SeedSequence and Generator give, trial by trial."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.formation import load_formation
from simfleet.world.starts import (
    box_half_width,
    shape_targets,
    start_pose,
    start_poses,
    start_separation,
    trial_seeds,
)


def _seed_sequence(seed: int, trials: np.ndarray) -> np.ndarray:
    return np.array(
        [np.random.SeedSequence([seed, int(t)]).generate_state(1, np.uint64)[0] for t in trials], dtype=np.uint64
    )


@pytest.mark.parametrize("seed", [0, 1, 7, 12345, 2**32 - 1, 2**32, 2**40 + 3])
def test_trial_seeds_are_seed_sequence_s_first_word(seed: int) -> None:
    trials = np.concatenate((np.arange(2000), [2**31, 2**32 - 1, 2**32, 2**35])).astype(np.int64)
    np.testing.assert_array_equal(trial_seeds(seed, trials), _seed_sequence(seed, trials))
    assert trial_seeds(seed, np.zeros(0, dtype=np.int64)).shape == (0,)


@pytest.mark.parametrize("kind", ["random", "line", "shuffled-line"])
def test_start_poses_are_each_trial_s_own_start_pose(kind: str) -> None:
    f = load_formation(Path("configs/formations/hexagon.yaml"))
    seeds = trial_seeds(3, np.arange(50))
    poses = start_poses(kind, f, seeds)  # type: ignore[arg-type]
    assert poses.shape == (50, f.n_agents, 3)
    for k, s in enumerate(seeds):
        np.testing.assert_array_equal(poses[k], start_pose(kind, f, s))  # type: ignore[arg-type]
    if kind == "random":
        half = box_half_width(f)
        assert (np.abs(poses[..., :2]) <= half).all()
        d = np.hypot(*(poses[:, :, None, :2] - poses[:, None, :, :2]).transpose(3, 0, 1, 2))
        d[:, np.arange(f.n_agents), np.arange(f.n_agents)] = np.inf
        assert d.min() > 1.5 * f.delta
    assert start_poses(kind, f, seeds[:0]).shape == (0, f.n_agents, 3)  # type: ignore[arg-type]


@pytest.mark.parametrize(("n", "delta"), [(3, 0.12), (20, 0.4), (40, 0.15)])
def test_random_starts_of_many_trials_are_each_trials_own_also_when_crowded(n: int, delta: float) -> None:
    from agent.formation import build_formation

    # 20 agents 0.6 m apart in their box: a quarter of these trials draw a second block of candidates
    targets = shape_targets("disk", n, 0.5).tolist()
    f = build_formation({"name": f"crowd{n}", "agents": n, "targets": targets, "delta": delta}, "test")
    seeds = trial_seeds(5, np.arange(40))
    poses = start_poses("random", f, seeds)
    for k, s in enumerate(seeds):
        assert poses[k].tobytes() == start_pose("random", f, s).tobytes()


@pytest.mark.parametrize("kind", ["random", "line", "shuffled-line"])
def test_robots_with_bodies_start_apart_by_their_separation_in_a_box_they_fit(kind: str) -> None:
    f = load_formation(Path("configs/formations/disk-10.yaml"))
    seeds = trial_seeds(2, np.arange(30))
    sep = 0.6  # 1.5 m of box for ten robots 0.6 m apart would be too tight: the box grows
    half, got, line_min = start_separation(f, sep)
    assert got == line_min == sep and half > box_half_width(f)
    poses = start_poses(kind, f, seeds, sep)  # type: ignore[arg-type]
    for k, s in enumerate(seeds):
        assert poses[k].tobytes() == start_pose(kind, f, s, sep).tobytes()  # type: ignore[arg-type]
    d = np.hypot(*(poses[:, :, None, :2] - poses[:, None, :, :2]).transpose(3, 0, 1, 2))
    d[:, np.arange(f.n_agents), np.arange(f.n_agents)] = np.inf
    assert d.min() >= sep - 1e-12
    if kind == "random":
        assert (np.abs(poses[..., :2]) <= half).all()
    point = start_poses(kind, f, seeds)  # type: ignore[arg-type]
    assert start_separation(f) == (box_half_width(f), 1.5 * f.delta, 0.0)
    assert point.tobytes() != poses.tobytes()
