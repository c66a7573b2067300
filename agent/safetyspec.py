"""The safety filter's settings as fleet and scenario files write them, and the clearance two bodies keep.

A scenario's and a fleet file's ``safety`` mapping is one :class:`SafetySpec` (``agent.safety.SafetyParams``
plus ``enabled``); :func:`body_clearance` is the one rule for the clearance (m) between two control points.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from agent.defaults import LATENCY_ALLOWANCE_S, MAX_COORD_M, MAX_DURATION_S, MAX_SPEED_M_S, STALE_RANGE_S
from agent.safety import SafetyParams, pair_clearance

_SAFETY = SafetyParams()


class SafetySpec(BaseModel):
    """The safety filter's settings (``agent.safety.SafetyParams``); ``enabled: false`` runs the law alone."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    enabled: bool = True
    margin_m: float = Field(default=_SAFETY.margin_m, ge=0.0, le=10.0, description="added to two bodies' radii (m)")
    gamma: float = Field(default=_SAFETY.gamma, gt=0.0, le=1e4, description="barrier rate (1/s); gamma * dt < 1")
    share: float = Field(default=_SAFETY.share, gt=0.0, le=1.0, description="each agent's part of a pair's constraint")
    sensing_range_m: float = Field(
        default=_SAFETY.sensing_range_m, gt=0.0, le=MAX_COORD_M, description="how far an agent sees (m)"
    )
    escape: bool = Field(default=_SAFETY.escape, description="escape deadlocks by the right-hand rule")
    escape_angle_deg: float = Field(default=_SAFETY.escape_angle_deg, gt=0.0, lt=180.0, description="clockwise")
    escape_s: float = Field(default=_SAFETY.escape_s, gt=0.0, le=MAX_DURATION_S, description="longest escape (s)")
    stall_ratio: float = Field(default=_SAFETY.stall_ratio, gt=0.0, lt=1.0)
    stall_speed_mps: float = Field(default=_SAFETY.stall_speed_mps, ge=0.0, le=MAX_SPEED_M_S, description="m/s")
    stall_hold_s: float = Field(
        default=_SAFETY.stall_hold_s, gt=0.0, le=MAX_DURATION_S, description="s held still before escaping"
    )

    release_ratio: float = Field(
        default=_SAFETY.release_ratio, gt=0.0, le=1.0, description="an escape ends once this much speed is let through"
    )
    latency_s: float = Field(
        default=LATENCY_ALLOWANCE_S,
        ge=0.0,
        le=STALE_RANGE_S[1],
        description="one-way delay (s) of another robot's message that no clock can show: its clearance grows by "
        "its speed times this (runtime agents)",
    )

    def params(self) -> SafetyParams:
        return SafetyParams(**self.model_dump(exclude={"enabled", "latency_s"}))


def body_clearance(
    footprint_i: float | None, offset_i: float, footprint_j: float | None, offset_j: float, margin: float, delta: float
) -> float:
    """Clearance (m) between two robots' control points: ``delta`` when either is a point robot (no footprint),
    else ``(footprint_i + offset_i) + (footprint_j + offset_j) + margin`` (:func:`agent.safety.pair_clearance`).

    ``footprint`` (m) is a body's radius about its axle midpoint, ``offset`` (m) how far its control point lies
    ahead of it (``L`` for a unicycle, 0 for a holonomic robot).
    """
    if footprint_i is None or footprint_j is None:
        return delta
    return float(pair_clearance(footprint_i, offset_i, footprint_j, offset_j, margin))  # type: ignore[arg-type]
