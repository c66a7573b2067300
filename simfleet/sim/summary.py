"""``summary.json``: the fields of ``shared/contracts/summary.schema.md``, plus a few diagnostics."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from agent.baseline import relabel
from agent.files import write_json
from agent.formation import Formation
from agent.metrics import (
    area_errors,
    convergence_time,
    distance_errors,
    min_pair_distance,
    reflected,
    shape_error,
    tolerance_of,
)
from agent.reference import Reference
from agent.types import FloatArray
from simfleet.world.scenario import Outcome


class Summary(BaseModel):
    """What every run writes (see ``shared/contracts/summary.schema.md``); extra keys are diagnostics."""

    model_config = ConfigDict(extra="allow")
    scenario: str
    method: str
    robot_model: str
    converged: bool
    convergence_time_s: float | None
    final_shape_error: float
    max_distance_error: float
    max_area_error: float
    min_pair_distance: float
    final_positions: list[list[float]]
    duration_s: float
    shape_tolerance_m: float
    outcome: Outcome
    unordered_shape_error: float
    left_domain: bool = False
    safety_enabled: bool | None = None
    clearance_m: float | None = None
    """Clearance (m) every pair of control points should keep: delta for point robots, else footprints + L + margin."""
    min_clearance_margin_m: float | None = None
    """Smallest distance minus clearance (m) over all pairs and output steps; negative: a close approach."""
    footprint_overlaps: int | None = None
    """Pairs whose bodies overlapped at some output step (axle midpoints closer than the two footprints, or
    control points closer than delta for point robots)."""
    safety_active_steps: int | None = None
    safety_infeasible_steps: int | None = None
    deadlock_escapes: int | None = None
    move_path_m: float | None = None
    """Length (m) of the virtual leader's path, when the formation is moved."""
    move_max_shape_error_m: float | None = None
    """Largest shape error (m) while the leader moves, from the time the shape first met its tolerance on (``None``:
    it never did while the leader moved)."""
    move_max_centroid_lag_m: float | None = None
    """Largest distance (m) between the fleet's centroid displacement and the leader's, from the leader's start on."""
    move_final_centroid_error_m: float | None = None
    """The same distance (m) at the end of the run."""

    def write(self, path: Path) -> None:
        write_json(path, self.model_dump())


PAIR_CHUNK = 256
"""Output steps per chunk when scanning all pairs of a trajectory (bounds the memory to chunk x pairs)."""


def pair_min_distances(p: FloatArray) -> FloatArray:
    """Smallest distance (m) of each pair ``i < j`` (``np.triu_indices`` order) over a trajectory (T, N, 2)."""
    iu, ju = np.triu_indices(p.shape[-2], 1)
    out = np.full(iu.size, np.inf)
    for t0 in range(0, len(p), PAIR_CHUNK):
        d = p[t0 : t0 + PAIR_CHUNK, iu, :] - p[t0 : t0 + PAIR_CHUNK, ju, :]
        out = np.minimum(out, np.hypot(d[..., 0], d[..., 1]).min(axis=0))
    return out


def clearance_metrics(
    points: FloatArray, clearance: float | FloatArray, bodies: FloatArray, overlap_m: float | FloatArray
) -> dict[str, Any]:
    """The summary's clearance fields of control points ``points`` (T, N, 2) that should keep ``clearance`` (m),
    and of body centres ``bodies`` (T, N, 2) that overlap when closer than ``overlap_m`` (m); either one number
    for every pair or one per pair (``np.triu_indices`` order; ``clearance_m`` is then the smallest)."""
    margin = float((pair_min_distances(points) - clearance).min()) if points.shape[-2] > 1 else float("inf")
    overlaps = int((pair_min_distances(bodies) < overlap_m).sum())
    smallest = float(np.min(clearance)) if np.size(clearance) else float("inf")
    return {"clearance_m": smallest, "min_clearance_margin_m": margin, "footprint_overlaps": overlaps}


def move_metrics(t: FloatArray, points: FloatArray, ref: Reference, err: FloatArray, tol: float) -> dict[str, Any]:
    """The summary's move fields of control points ``points`` (T, N, 2) at ``t`` (T,) with shape error ``err`` (T,)
    led by ``ref`` with tolerance ``tol`` (m)."""
    moving = (t >= ref.start_s) & (t <= ref.end_s)
    k0 = int(np.argmax(t >= ref.start_s)) if (t >= ref.start_s).any() else len(t) - 1
    centroid = points[k0:].mean(axis=1)
    lag = np.hypot(*(centroid - centroid[0] - ref.displacement(t[k0:])).T)
    formed = np.flatnonzero(moving & (err <= tol))
    during = err[formed[0] :][moving[formed[0] :]] if formed.size else err[:0]
    return {
        "move_path_m": ref.length_m,
        "move_max_shape_error_m": float(during.max()) if during.size else None,
        "move_max_centroid_lag_m": float(lag.max()),
        "move_final_centroid_error_m": float(lag[-1]),
    }


def classify(final: FloatArray, formation: Formation, tol: float, converged: bool, left: bool) -> tuple[Outcome, float]:
    """How a run ended, and its shape error when agents may swap slots (anticlockwise relabeling)."""
    slot_of = relabel(final, formation.targets)
    agent_in = np.empty_like(slot_of)
    agent_in[slot_of] = np.arange(slot_of.size)
    unordered = float(shape_error(final[agent_in], formation.targets))
    if left:
        return "left_domain", unordered
    if converged:
        return "formed", unordered
    if (
        bool(reflected(final, formation.targets))
        and float(shape_error(final, formation.targets * np.array([1.0, -1.0]))) < tol
    ):
        return "reflected", unordered
    if unordered < tol:
        return "out_of_order", unordered
    if float(distance_errors(final, formation).max()) < tol:
        return "folded", unordered
    return "not_formed", unordered


def summarize(
    *,
    scenario: str,
    method: str,
    robot_model: str,
    formation: Formation,
    t: FloatArray,
    points: FloatArray,
    tolerance: float | None = None,
    left_domain: bool = False,
    reference: Reference | None = None,
    **extra: Any,
) -> Summary:
    """Build the summary of a trajectory of control points ``points`` (T, N, 2) sampled at ``t`` (T,)."""
    tol = tolerance_of(formation.targets, tolerance)
    err = shape_error(points, formation.targets)
    t_conv = None if left_domain else convergence_time(t, err, tol)
    final = points[-1]
    converged = t_conv is not None
    outcome, unordered = classify(final, formation, tol, converged, left_domain)
    if reference is not None:
        extra |= move_metrics(t, points, reference, err, tol)
    return Summary(
        scenario=scenario,
        method=method,
        robot_model=robot_model,
        converged=converged,
        convergence_time_s=t_conv,
        final_shape_error=float(err[-1]),
        max_distance_error=float(distance_errors(final, formation).max()),
        max_area_error=float(area_errors(final, formation).max()),
        min_pair_distance=float(min_pair_distance(points).min()),
        final_positions=[[float(x), float(y)] for x, y in final],
        duration_s=float(t[-1] - t[0]),
        shape_tolerance_m=tol,
        outcome=outcome,
        unordered_shape_error=unordered,
        left_domain=left_domain,
        **extra,
    )


def version_summary(
    t: FloatArray, points: FloatArray, phases: list[tuple[int, Formation, float]], tolerance: float | None
) -> list[dict[str, Any]]:
    """Per formation version (``phases``: version, formation, from s): its span, its convergence time (s from
    its start, ``None``: not within it), final shape error (m) and smallest pair distance (m) within it."""
    out = []
    for n, (version, formation, start) in enumerate(phases):
        end = phases[n + 1][2] if n + 1 < len(phases) else float(t[-1]) + 1.0
        k = np.flatnonzero((t >= start) & (t < end))
        tol = tolerance_of(formation.targets, tolerance)
        row: dict[str, Any] = {"version": version, "formation": formation.name, "from_s": start, "samples": int(k.size)}
        if k.size:
            err = shape_error(points[k], formation.targets)
            conv = convergence_time(t[k], err, tol)
            row |= {
                "to_s": float(t[k[-1]]),
                "converged": conv is not None,
                "convergence_time_s": None if conv is None else conv - start,
                "final_shape_error": float(err[-1]),
                "shape_tolerance_m": tol,
                "min_pair_distance": float(min_pair_distance(points[k]).min()),
            }
        out.append(row)
    return out


def write_run_outputs(
    out: Path,
    summary: Summary,
    formation: Formation,
    t: FloatArray,
    points: FloatArray,
    pose: FloatArray | None = None,
    title: str | None = None,
) -> None:
    """``out/summary.json``, ``out/trajectory.npz`` (t, points, pose, targets, edges) and ``out/trajectory.png``."""
    from simfleet.sim.plots import plot_trajectory

    out.mkdir(parents=True, exist_ok=True)
    summary.write(out / "summary.json")
    arrays: dict[str, Any] = {
        "t": t,
        "points": points,
        "targets": formation.targets,
        "edges": formation.edges,
        "triplets": formation.triplets,
    }
    if pose is not None:
        arrays["pose"] = pose
    np.savez_compressed(out / "trajectory.npz", **arrays)
    plot_trajectory(
        t,
        points,
        formation,
        out / "trajectory.png",
        title or f"{summary.scenario} ({summary.method}, {summary.robot_model}): {summary.outcome}",
        summary.shape_tolerance_m,
    )
