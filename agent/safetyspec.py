"""The safety filter's settings as fleet and scenario files write them, and the clearance two bodies keep.

A scenario's and a fleet file's ``safety`` mapping is one :class:`SafetySpec` (``agent.safety.SafetyParams``
plus ``enabled``); :func:`body_clearance` is the one rule for the clearance (m) between two control points.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from agent.defaults import LATENCY_ALLOWANCE_S, MAX_COORD_M, MAX_DURATION_S, MAX_SPEED_M_S, STALE_RANGE_S
from agent.safety import SafetyParams, pair_clearance

_SAFETY = SafetyParams()
ESCAPE_SMALL_AGENTS = 12
"""Formations of at most this many agents escape at :data:`ESCAPE_ANGLE_SMALL_DEG` with ``escape_angle_deg: auto``,
larger ones at ``SafetyParams.escape_angle_deg`` (90 deg)."""
ESCAPE_ANGLE_SMALL_DEG = 110.0
"""The escape turn (deg) of small formations: past the perpendicular, an agent backs off a little as it goes around
the one that blocks it, and head-on pairs part sooner (docs/safety.md, the same starts: the rectangle from random
starts 85.4% -> 98.1% holonomic, 89.9% -> 96.0% as Burgers); in a crowd of 30 the same backing off stretches
edges until the law's field runs away (30-agent disks from random starts: 5 of 40 formed at 90 deg, none at 110)."""


ESCAPE_S_UNICYCLE = 4.0
"""The longest escape (s) of a unicycle with ``escape_s: auto`` (holonomic robots: ``SafetyParams.escape_s``, 2 s).
A unicycle first turns to the turned velocity and moves its control point sideways at ``L w_max`` at most (a Burger
0.142 m/s), so an escape of 2 s can end before the robot is round the one that blocked it (docs/safety.md:
the rectangle as Burgers from random starts 96.35% -> 98.40%, at 100 ms of latency 83.5% -> 89.3%; holonomic robots
gain without faults but lose at 100 ms, rectangle 91.6% -> 89.0%)."""


GAMMA_SMALL_AGENTS = 10
"""Holonomic formations of at most this many agents close at :data:`GAMMA_SMALL_HOLONOMIC` with ``gamma: auto``."""
GAMMA_SMALL_HOLONOMIC = 5.0
"""The barrier rate (1/s) of small holonomic formations with ``gamma: auto`` (unicycles and larger formations:
``SafetyParams.gamma``, 10 1/s). A gentler barrier leaves a pair more room for the age of what it sees
(docs/safety.md, 10,000 random starts without faults and at 100 ms of latency: the rectangle 98.4% / 96.7%, at 10
1/s 98.3% / 92.0%; the hexagon 88.1% / 86.2%; 10-agent grids 42% -> 63% of 200) but slows the approach: the
10-agent grid's median time to form doubles, a 12-agent grid's nearly triples (8.8 -> 23.5 s). Burgers keep 10:
they would lose 0.9 points without faults (the rectangle 98.4% -> 97.5%)."""


def escape_angle_for(n_agents: int) -> float:
    """The escape turn (deg, clockwise) ``escape_angle_deg: auto`` gives a formation of ``n_agents``."""
    return ESCAPE_ANGLE_SMALL_DEG if n_agents <= ESCAPE_SMALL_AGENTS else _SAFETY.escape_angle_deg


def gamma_for(n_agents: int, unicycle: bool) -> float:
    """The barrier rate (1/s) ``gamma: auto`` gives a formation of ``n_agents`` unicycles or holonomic robots."""
    return GAMMA_SMALL_HOLONOMIC if n_agents <= GAMMA_SMALL_AGENTS and not unicycle else _SAFETY.gamma


def escape_s_for(unicycle: bool) -> float:
    """The longest escape (s) ``escape_s: auto`` gives a unicycle or a holonomic robot."""
    return ESCAPE_S_UNICYCLE if unicycle else _SAFETY.escape_s


def _auto_or(ok: Callable[[float], bool], what: str) -> Callable[[object], object]:
    """A field validator: ``auto``, or a number for which ``ok`` holds (as a float); one message for anything else."""

    def check(v: object) -> object:
        if v == "auto":
            return v
        if isinstance(v, int | float) and not isinstance(v, bool) and ok(float(v)):
            return float(v)
        raise ValueError(f"{v!r} is neither auto nor {what}")

    return check


_gamma = _auto_or(lambda v: 0.0 < v <= 1e4, "a rate above 0 and at most 10000 1/s")
_escape_angle = _auto_or(lambda v: 0.0 < v < 180.0, "an angle between 0 and 180 deg")
_escape_s = _auto_or(lambda v: 0.0 < v <= MAX_DURATION_S, f"a duration above 0 and at most {MAX_DURATION_S:g} s")


class SafetySpec(BaseModel):
    """The safety filter's settings (``agent.safety.SafetyParams``); ``enabled: false`` runs the law alone."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    enabled: bool = True
    margin_m: float = Field(default=_SAFETY.margin_m, ge=0.0, le=10.0, description="added to two bodies' radii (m)")
    gamma: Annotated[float | Literal["auto"], BeforeValidator(_gamma)] = Field(
        default="auto",
        description=f"barrier rate (1/s), gamma * dt < 1; auto: {GAMMA_SMALL_HOLONOMIC:g} for holonomic formations of "
        f"at most {GAMMA_SMALL_AGENTS} agents, {_SAFETY.gamma:g} for unicycles and larger ones",
    )
    share: float = Field(default=_SAFETY.share, gt=0.0, le=1.0, description="each agent's part of a pair's constraint")
    sensing_range_m: float = Field(
        default=_SAFETY.sensing_range_m, gt=0.0, le=MAX_COORD_M, description="how far an agent sees (m)"
    )
    escape: bool = Field(default=_SAFETY.escape, description="escape deadlocks by the right-hand rule")
    escape_angle_deg: Annotated[float | Literal["auto"], BeforeValidator(_escape_angle)] = Field(
        default="auto",
        description=f"clockwise (deg); auto: {ESCAPE_ANGLE_SMALL_DEG:g} for formations of at most "
        f"{ESCAPE_SMALL_AGENTS} agents, {_SAFETY.escape_angle_deg:g} above",
    )
    escape_s: Annotated[float | Literal["auto"], BeforeValidator(_escape_s)] = Field(
        default="auto",
        description=f"longest escape (s); auto: {ESCAPE_S_UNICYCLE:g} for unicycles, {_SAFETY.escape_s:g} for "
        "holonomic robots",
    )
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

    def params(self, n_agents: int, unicycle: bool) -> SafetyParams:
        """The filter's parameters for a formation of ``n_agents`` robots, unicycles or holonomic (which
        ``gamma``, ``escape_angle_deg`` and ``escape_s`` depend on when ``auto``)."""
        d = self.model_dump(exclude={"enabled", "latency_s"})
        if d["gamma"] == "auto":
            d["gamma"] = gamma_for(n_agents, unicycle)
        if d["escape_angle_deg"] == "auto":
            d["escape_angle_deg"] = escape_angle_for(n_agents)
        if d["escape_s"] == "auto":
            d["escape_s"] = escape_s_for(unicycle)
        return SafetyParams(**d)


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
