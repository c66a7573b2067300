"""Formation metrics: shape error after the best rigid fit (no reflection), edge and area errors,
smallest pair distance, convergence time. Pure numpy; leading axes (time, trials) broadcast.
"""

from __future__ import annotations

import numpy as np

from agent.formation import Formation
from agent.law import signed_area
from agent.types import FloatArray

SHAPE_TOL_FRACTION = 0.05
"""Default shape tolerance: 5% of the target's RMS radius about its centroid (m)."""


def shape_tolerance(targets: FloatArray, fraction: float = SHAPE_TOL_FRACTION) -> float:
    """Shape-error tolerance (m) for ``targets``: ``fraction`` of their RMS radius."""
    c = targets - targets.mean(axis=0)
    return float(fraction * np.sqrt((c * c).sum(axis=1).mean()))


def tolerance_of(targets: FloatArray, given: float | None) -> float:
    """``given`` (m, a scenario's or fleet file's ``shape_tolerance``), else :func:`shape_tolerance` of ``targets``:
    the one rule every judge of "formed" uses (simulator, batch, fleet monitor, live view)."""
    return given if given is not None else shape_tolerance(targets)


def shape_error(p: FloatArray, targets: FloatArray) -> FloatArray:
    """RMS distance (m) from ``p`` (..., N, 2) to ``targets`` (N, 2) after the best rotation + translation.

    Agent i is compared with target i, so a mislabeled or reflected formation scores high.
    """
    pc = p - p.mean(axis=-2, keepdims=True)
    rx, ry = _fit(pc, targets)
    return np.asarray(np.sqrt(squared_miss(rx, ry, pc[..., 0], pc[..., 1]).mean(axis=-1)))


def rotated_xy(c: FloatArray, s: FloatArray, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``(x, y)`` turned by the angle whose cosine and sine are ``c``, ``s``; elementwise (the batch kernels'
    shape errors compile it)."""
    return c * x - s * y, s * x + c * y


def squared_miss(rx: FloatArray, ry: FloatArray, px: FloatArray, py: FloatArray) -> FloatArray:
    """``|r - p|^2`` (m^2) from the components; elementwise."""
    dx, dy = rx - px, ry - py
    return dx * dx + dy * dy


def _fit(pc: FloatArray, targets: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(x, y) (..., N) of ``targets`` centred and turned by the rotation that best fits centred points ``pc``."""
    q = targets - targets.mean(axis=0)
    dot = (q * pc).sum(axis=(-1, -2))
    cross = (q[:, 0] * pc[..., 1] - q[:, 1] * pc[..., 0]).sum(axis=-1)
    th = np.arctan2(cross, dot)
    return rotated_xy(np.cos(th)[..., None], np.sin(th)[..., None], q[:, 0], q[:, 1])


def fitted_targets(p: FloatArray, targets: FloatArray) -> FloatArray:
    """``targets`` (N, 2) moved onto ``p`` (..., N, 2) by the rigid fit :func:`shape_error` measures from (m)."""
    mean = p.mean(axis=-2, keepdims=True)
    rx, ry = _fit(p - mean, targets)
    return np.asarray(np.stack([rx, ry], axis=-1) + mean)


def reflected(p: FloatArray, targets: FloatArray) -> FloatArray:
    """True where the mirror image of the targets fits ``p`` better than the targets do."""
    mirror = targets * np.array([1.0, -1.0])
    return np.asarray(shape_error(p, mirror) < shape_error(p, targets))


def distance_errors(p: FloatArray, formation: Formation) -> FloatArray:
    """abs(|l_ij| - d_ij) per edge (m), shape (..., M)."""
    e = formation.edges
    d = p[..., e[:, 0], :] - p[..., e[:, 1], :]
    return np.asarray(np.abs(np.hypot(d[..., 0], d[..., 1]) - formation.edge_distance))


def area_errors(p: FloatArray, formation: Formation) -> FloatArray:
    """abs(Z - Z*) per triplet (m^2), shape (..., T)."""
    t = formation.triplets
    pi = p[..., t[:, 0], :]
    z = signed_area(pi - p[..., t[:, 1], :], pi - p[..., t[:, 2], :])
    return np.asarray(np.abs(z - formation.tri_area))


def min_pair_distance(p: FloatArray) -> FloatArray:
    """Smallest distance (m) between any two agents, connected or not, per leading index: (..., N, 2) -> (...)."""
    n = p.shape[-2]
    iu, ju = np.triu_indices(n, 1)
    d = p[..., iu, :] - p[..., ju, :]
    return np.asarray(np.hypot(d[..., 0], d[..., 1]).min(axis=-1))


def convergence_time(t: FloatArray, err: FloatArray, tol: float) -> float | None:
    """First time after which ``err`` stays below ``tol`` to the end; ``None`` if it never does."""
    above = np.flatnonzero(~(err < tol))
    if above.size == 0:
        return float(t[0])
    last = int(above[-1])
    return None if last == len(t) - 1 else float(t[last + 1])
