"""Shape error (rigid fit, no reflection), convergence time, pair distances."""

from __future__ import annotations

import numpy as np

from agent.metrics import convergence_time, min_pair_distance, reflected, shape_error, shape_tolerance

SQUARE = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def test_rigid_motions_score_zero_and_mirrors_or_swaps_do_not() -> None:
    th = 1.1
    r = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    moved = SQUARE @ r.T + [4.0, -1.0]
    np.testing.assert_allclose(shape_error(moved, SQUARE), 0.0, atol=1e-12)
    mirror = moved * [1.0, -1.0]
    assert shape_error(mirror, SQUARE) > 0.3 and bool(reflected(mirror, SQUARE))
    swapped = moved[[1, 0, 2, 3]]
    assert shape_error(swapped, SQUARE) > 0.3 and not bool(reflected(moved, SQUARE))


def test_shape_error_broadcasts_over_time() -> None:
    traj = np.stack([SQUARE * s for s in (1.0, 1.1, 2.0)])
    err = shape_error(traj, SQUARE)
    assert err.shape == (3,) and err[0] < 1e-12 < err[1] < err[2]


def test_convergence_time_is_the_last_entry_below_tolerance() -> None:
    t = np.arange(6.0)
    assert convergence_time(t, np.array([5, 0.1, 5, 0.1, 0.1, 0.1]), 1.0) == 3.0
    assert convergence_time(t, np.array([5, 0.1, 0.1, 0.1, 0.1, 5]), 1.0) is None
    assert convergence_time(t, np.full(6, 0.1), 1.0) == 0.0


def test_min_pair_distance_and_tolerance() -> None:
    np.testing.assert_allclose(min_pair_distance(SQUARE), 1.0)
    np.testing.assert_allclose(shape_tolerance(SQUARE), 0.05 * np.sqrt(0.5))
