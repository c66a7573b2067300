"""Never a collision: a decentralized safety filter on each agent's control-point velocity.

The law's barrier keeps *connected* pairs apart only. This filter, in the sense of Wang, Ames and Egerstedt's
safety barrier certificates (IEEE T-RO 33(3), 2017), keeps every pair apart: agent ``i`` changes its own
velocity ``u`` as little as possible,

    minimise |u - u_nom|^2  subject to  dh_ij/dt >= -gamma h_ij  (its share of it)  and its velocity limits,

for every robot ``j`` within sensing range, with ``h_ij = |p_i - p_j|^2 - D_ij^2`` and ``D_ij`` the pair's
clearance (m) between control points. Since ``dh_ij/dt = 2 l_ij . (u_i - u_j)`` with ``l_ij = p_i - p_j``, agent
``i`` takes the share ``s`` (1/2 when both filter) of the pair's constraint as the half-plane

    n_ij . u_i >= -s gamma h_ij / (2 |l_ij|),        n_ij = l_ij / |l_ij|,

and when both agents keep theirs, ``dh_ij/dt >= -gamma h_ij``.

Discrete time: an agent applies its ``u`` for a step ``dt`` from the positions it had at the step's start.
Then ``h(t + dt) = h + 2 dt l . (u_i - u_j) + dt^2 |u_i - u_j|^2 >= (1 - gamma dt) h``, so a pair outside its
clearance stays outside it after any number of steps as long as ``gamma dt < 1`` (the bound scenario and agent
settings are checked against); the velocity held over the step must be the one the filter returned, which for
a unicycle is what :func:`held_command` makes exact. A robot outside sensing range ``R`` cannot get inside
its clearance in one step while ``R - D`` exceeds the pair's relative displacement per step.

``u = 0`` meets every barrier constraint while every ``h >= 0``, so the problem is feasible unless some pair is
already inside its clearance. When it is not feasible, the agent asks less: no pair inside its clearance may
get closer (``dh/dt >= 0`` for those, ``dh/dt >= -gamma h`` for the others), which ``u = 0`` always meets; it
moves only as that relaxed problem allows, and it reports the step as infeasible.

Velocity limits are half-planes too: a unicycle driven through its control point (eq. 4) with ``|v| <= v_max``
and ``|w| <= w_max`` has ``|u . e_th| <= v_max`` and ``|u . e_perp| <= L w_max`` (a box turned with the robot,
:func:`box_rows`); a holonomic robot may have a polygon inscribed in the disc of radius ``v_max``
(:func:`disc_rows`) or none.

Deadlocks: two agents facing each other both stop, each held by the other's constraint while its nominal
velocity points through it. When the filter has held an agent nearly still (``|u| < stall_ratio |u_nom|``)
against a nominal velocity above ``stall_speed_mps`` for ``stall_hold_s`` seconds, the agent turns its nominal
velocity clockwise by ``escape_angle_deg`` before filtering (:func:`escape_update`, :func:`escape_nominal`): every
agent veers the same way (a right-hand rule), so two that meet pass each other. The escape ends as soon as the
filter would let ``release_ratio`` of the *unturned* nominal speed through (the agent is free again), or when no
barrier binds, and after ``escape_s`` seconds at most: it lasts only as long as the deadlock, so it does not send
an agent on a detour that the law then has to undo. The turn keeps the nominal speed and is filtered like any
nominal velocity, so it never costs safety; it depends on the state and the elapsed time only (deterministic).

The hot functions (:func:`pair_clearance`, :func:`barrier_row`, :func:`box_rows`, :func:`disc_rows`,
:func:`solve_qp`, :func:`escape_nominal`, :func:`escape_update`, :func:`held_command`) are plain arithmetic and
loops over float64 arrays and scalars, none calling another, so numba compiles these very functions for the
batch kernels; :func:`filter_velocity` and :class:`FleetFilter` gather their inputs with numpy, as an agent and
the single-process simulator do.

Units: positions in m, velocities in m/s, ``gamma`` in 1/s, times in s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, cast

import numpy as np

from agent import elementwise as ew
from agent.types import BoolArray, FloatArray, IntArray

MIN_DISTANCE_M = 1e-9
"""Below this distance (m) two control points are taken as coincident (the constraint's normal is undefined)."""
CLEARANCE_SLACK_M = 1e-9
"""The filter aims this far (m) outside each clearance, so that rounding never lands a pair just inside it
(a pair pressed together closes on the clearance geometrically, down to rounding)."""
FEASIBILITY_TOL = 1e-12
"""Slack (m/s) within which a half-plane counts as met."""
ACTIVE_TOL = 1e-9
"""Slack (m/s) within which a half-plane counts as active at the solution."""
DISC_SIDES = 16
"""Sides of the polygon that stands for a holonomic robot's speed disc in :func:`filter_velocity`."""


@dataclass(frozen=True)
class SafetyParams:
    """The filter's settings (a scenario's ``safety`` mapping has the same names).

    ``margin_m`` (m) is added to the sum of two bodies' radii to make their clearance; ``gamma`` (1/s) is how
    fast a pair may close on its clearance (``gamma * dt < 1``); ``share`` is the part of each pair's constraint
    an agent takes (1/2 when both filter); ``sensing_range_m`` (m) is how far an agent sees other robots. The
    deadlock escape: ``stall_ratio``, ``stall_speed_mps`` (m/s) and ``stall_hold_s`` (s) say when an agent is held
    still, ``escape_angle_deg`` (deg, clockwise) and ``escape_s`` (s) how it escapes.
    """

    margin_m: float = 0.02
    gamma: float = 10.0
    share: float = 0.5
    sensing_range_m: float = 2.0
    escape: bool = True
    escape_angle_deg: float = 90.0
    escape_s: float = 2.0
    stall_ratio: float = 0.1
    stall_speed_mps: float = 0.02
    stall_hold_s: float = 0.2
    release_ratio: float = 0.9

    def problems(self, dt: float, clearance_m: float) -> list[str]:
        """What makes these settings unusable with steps of ``dt`` (s) and the largest clearance (m); one line each."""
        out: list[str] = []
        if not self.gamma * dt < 1.0:
            out.append(
                f"gamma: gamma * dt = {self.gamma:g} * {dt:g} s = {self.gamma * dt:g}; it must stay below 1 "
                "(a pair would overshoot its clearance within one step)"
            )
        if not self.sensing_range_m > clearance_m:
            out.append(
                f"sensing_range_m: {self.sensing_range_m:g} m does not exceed the robots' clearance "
                f"{clearance_m:.4g} m (a robot would be inside it before it is seen)"
            )
        return out


def pair_clearance(r_i: FloatArray, L_i: FloatArray, r_j: FloatArray, L_j: FloatArray, margin: float) -> FloatArray:
    """Clearance (m) between two control points: ``(r_i + L_i) + (r_j + L_j) + margin``; elementwise.

    A body of footprint radius ``r`` (m) about its axle midpoint lies inside the disc of radius ``r + L`` about
    its control point, ``L`` (m) ahead of the axle (``L = 0`` for a holonomic robot).
    """
    return (r_i + L_i) + (r_j + L_j) + margin


def barrier_row(
    lx: FloatArray, ly: FloatArray, clearance: FloatArray, gamma: float, share: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Agent i's share of one pair's constraint as a half-plane ``ax ux + ay uy >= b`` on its velocity; elementwise.

    ``(lx, ly) = p_i - p_j`` (m); ``(ax, ay)`` is the unit vector from j to i and
    ``b = -share gamma (|l|^2 - D^2) / (2 |l|)`` (m/s) with ``D = clearance + CLEARANCE_SLACK_M``: negative outside
    the clearance (i may close in at that speed), positive inside it (i must move away).
    """
    d = ew.sqrt(lx * lx + ly * ly)
    inv = 1.0 / ew.maximum(d, MIN_DISTANCE_M)
    c = clearance + CLEARANCE_SLACK_M
    return lx * inv, ly * inv, -share * gamma * (d * d - c * c) * 0.5 * inv


_barrier_row_f = cast(Callable[[float, float, float, float, float], tuple[float, float, float]], barrier_row)


def box_rows(
    cos_th: float,
    sin_th: float,
    v_max: float,
    lateral_max: float,
    ax: FloatArray,
    ay: FloatArray,
    b: FloatArray,
    at: int,
) -> int:
    """Write a unicycle's limits ``|u . e_th| <= v_max``, ``|u . e_perp| <= lateral_max`` as rows from ``at`` on.

    ``e_th = (cos th, sin th)``, ``e_perp = (-sin th, cos th)``, ``lateral_max = L w_max`` (m/s). A limit that is
    not finite adds no rows. Returns the number of rows written (0, 2 or 4).
    """
    n = at
    if np.isfinite(v_max):
        ax[n], ay[n], b[n] = -cos_th, -sin_th, -v_max
        ax[n + 1], ay[n + 1], b[n + 1] = cos_th, sin_th, -v_max
        n += 2
    if np.isfinite(lateral_max):
        ax[n], ay[n], b[n] = sin_th, -cos_th, -lateral_max
        ax[n + 1], ay[n + 1], b[n + 1] = -sin_th, cos_th, -lateral_max
        n += 2
    return n - at


def disc_rows(v_max: float, sides: int, ax: FloatArray, ay: FloatArray, b: FloatArray, at: int) -> int:
    """Write the regular polygon of ``sides`` sides inscribed in the disc ``|u| <= v_max`` as rows from ``at`` on."""
    apothem = v_max * np.cos(np.pi / sides)
    for k in range(sides):
        a = 2.0 * np.pi * k / sides
        ax[at + k], ay[at + k], b[at + k] = -np.cos(a), -np.sin(a), -apothem
    return sides


def solve_qp(
    ux: float, uy: float, ax: FloatArray, ay: FloatArray, b: FloatArray, m: int, n_barrier: int
) -> tuple[float, float, int, bool]:
    """The velocity nearest ``(ux, uy)`` meeting rows ``0..m-1`` (``ax u_x + ay u_y >= b``), exactly.

    Rows ``0..n_barrier-1`` are barrier rows, the rest velocity limits (which must contain ``u = 0``). Each row is
    added in turn; when the optimum so far violates it, the new optimum lies on its line (the objective is strictly
    convex), found by clamping the projection of ``(ux, uy)`` to the interval the earlier rows leave on that line:
    exact, ``O(m)`` when few rows bind and ``O(m^2)`` at worst. When the rows cannot all be met, the barrier rows'
    ``b`` are capped at 0 (no pair inside its clearance may get closer, which ``u = 0`` meets) and the problem is
    solved again. Returns ``(x, y, active rows, infeasible)``; ``(0, 0)`` if even the capped problem fails.
    """
    x = ux
    y = uy
    infeasible = False
    ok = True
    for attempt in range(2):
        cap = 0.0 if attempt == 1 else np.inf
        x = ux
        y = uy
        ok = True
        for k in range(m):
            bk = min(b[k], cap) if k < n_barrier else b[k]
            axk = ax[k]
            ayk = ay[k]
            if axk * x + ayk * y >= bk - FEASIBILITY_TOL:
                continue
            na2 = axk * axk + ayk * ayk
            if na2 < MIN_DISTANCE_M * MIN_DISTANCE_M:
                ok = False
                break
            qx = axk * bk / na2
            qy = ayk * bk / na2
            inv = 1.0 / np.sqrt(na2)
            dx = -ayk * inv
            dy = axk * inv
            lo = -np.inf
            hi = np.inf
            for j in range(k):
                bj = min(b[j], cap) if j < n_barrier else b[j]
                s = ax[j] * dx + ay[j] * dy
                r = bj - (ax[j] * qx + ay[j] * qy)
                if abs(s) <= FEASIBILITY_TOL:
                    if r > FEASIBILITY_TOL:
                        ok = False
                        break
                elif s > 0.0:
                    lo = max(lo, r / s)
                else:
                    hi = min(hi, r / s)
            if not ok:
                break
            if lo > hi:
                if lo - hi > FEASIBILITY_TOL:
                    ok = False
                    break
                t = 0.5 * (lo + hi)
            else:
                t = min(max(dx * (ux - qx) + dy * (uy - qy), lo), hi)
            x = qx + t * dx
            y = qy + t * dy
        if ok:
            break
        infeasible = True
    if not ok:
        return 0.0, 0.0, 0, True
    active = 0
    for k in range(m):
        bk = min(b[k], 0.0) if infeasible and k < n_barrier else b[k]
        if ax[k] * x + ay[k] * y - bk <= ACTIVE_TOL:
            active += 1
    return x, y, active, infeasible


def escape_nominal(ux: FloatArray, uy: FloatArray, angle_rad: float) -> tuple[FloatArray, FloatArray]:
    """The nominal velocity turned clockwise by ``angle_rad`` (the right-hand rule); elementwise."""
    c = np.cos(angle_rad)
    s = np.sin(angle_rad)
    return c * ux + s * uy, -s * ux + c * uy


def escape_update(
    speed: float,
    nominal_speed: float,
    blocked: bool,
    stall_s: float,
    escape_left_s: float,
    h: float,
    stall_ratio: float,
    stall_speed: float,
    stall_hold_s: float,
    escape_s: float,
    release_ratio: float,
) -> tuple[float, float, bool]:
    """One agent's deadlock clocks after a step of ``h`` seconds: ``(stall_s, escape_left_s, escape started)``.

    ``speed`` (m/s) is the magnitude of what the filter makes of the *unturned* nominal velocity, ``nominal_speed``
    (m/s) that velocity's, ``blocked`` says whether a barrier row bound it. The stall clock counts how long the
    agent has been held below ``stall_ratio`` of a nominal speed above ``stall_speed`` and starts an escape at
    ``stall_hold_s``; an escape runs while the agent would still be held below ``release_ratio`` of its nominal
    speed, for at most ``escape_s``.
    """
    stalled = blocked and nominal_speed > stall_speed and speed < stall_ratio * nominal_speed
    if escape_left_s > 0.0:
        held = blocked and nominal_speed > stall_speed and speed < release_ratio * nominal_speed
        return 0.0, max(escape_left_s - h, 0.0) if held else 0.0, False
    if stalled:
        stall_s += h
    else:
        stall_s = 0.0
    if stall_s >= stall_hold_s:
        return 0.0, escape_s, True
    return stall_s, 0.0, False


def held_command(
    ux: FloatArray, uy: FloatArray, cos_th: FloatArray, sin_th: FloatArray, L: float, h: float
) -> tuple[FloatArray, FloatArray]:
    """The ``v`` (m/s), ``w`` (rad/s) that, held for ``h`` seconds, move the control point by exactly ``h u``.

    Under constant ``v``, ``w`` the control point's displacement is ``h sinc(phi) R(th + phi) (v, L w)`` with
    ``phi = w h / 2``; solving for the commands gives ``tan phi = c_perp / (2 L / h + c_th)``,
    ``v = (cos phi c_th + sin phi c_perp) / sinc(phi)`` and ``w = 2 phi / h``, where ``c_th``, ``c_perp`` are ``u``'s
    components along and across the heading. They differ from eq. 4's ``v = c_th``, ``w = c_perp / L`` by a
    fraction of order ``w h`` (so may pass eq. 4's limits by that much). Elementwise.
    """
    c_th = cos_th * ux + sin_th * uy
    c_perp = -sin_th * ux + cos_th * uy
    phi = np.arctan2(c_perp, 2.0 * L / h + c_th)
    return (np.cos(phi) * c_th + np.sin(phi) * c_perp) / np.sinc(phi / np.pi), 2.0 * phi / h


class FilterStatus(NamedTuple):
    """How the filter treated one agent's velocity: active rows, infeasible, escaping a deadlock."""

    n_active: int
    infeasible: bool
    escaping: bool


Solver = Callable[[float, float, FloatArray, FloatArray, FloatArray, int, int], tuple[float, float, int, bool]]
"""The signature of :func:`solve_qp` (a caller may pass numba's compilation of it)."""


def filter_velocity(
    u_nom: FloatArray,
    rel: FloatArray,
    clearance: FloatArray,
    params: SafetyParams,
    *,
    heading: float | None = None,
    v_max: float | None = None,
    lateral_max: float | None = None,
    escaping: bool = False,
) -> tuple[FloatArray, FilterStatus]:
    """One agent's filtered velocity (2,) (m/s) from its nominal ``u_nom`` (2,) and what it sees.

    ``rel`` (M, 2): ``p_i - p_j`` (m) for each robot within sensing range, ``clearance`` (M,) their clearances (m).
    With a ``heading`` (rad) the limits are a unicycle's box (``v_max`` m/s, ``lateral_max = L w_max`` m/s); without
    one, ``v_max`` bounds a holonomic robot's speed (a 16-gon inscribed in the disc). ``escaping`` turns the nominal
    velocity first (:func:`escape_nominal`).
    """
    rows = barrier_row(rel[:, 0], rel[:, 1], clearance, params.gamma, params.share)
    return filter_rows(u_nom, *rows, params, heading=heading, v_max=v_max, lateral_max=lateral_max, escaping=escaping)


def filter_rows(
    u_nom: FloatArray,
    bx: FloatArray,
    by: FloatArray,
    bb: FloatArray,
    params: SafetyParams,
    *,
    heading: float | None = None,
    v_max: float | None = None,
    lateral_max: float | None = None,
    escaping: bool = False,
    solver: Solver = solve_qp,
) -> tuple[FloatArray, FilterStatus]:
    """:func:`filter_velocity` from the barrier rows ``bx u_x + by u_y >= bb`` (:func:`barrier_row`) themselves."""
    m_bar = len(bb)
    rows = m_bar + DISC_SIDES
    ax, ay, b = np.empty(rows), np.empty(rows), np.empty(rows)
    ax[:m_bar], ay[:m_bar], b[:m_bar] = bx, by, bb
    inf = np.inf
    if heading is not None:
        m = m_bar + box_rows(
            float(np.cos(heading)),
            float(np.sin(heading)),
            inf if v_max is None else v_max,
            inf if lateral_max is None else lateral_max,
            ax,
            ay,
            b,
            m_bar,
        )
    elif v_max is not None:
        m = m_bar + disc_rows(v_max, DISC_SIDES, ax, ay, b, m_bar)
    else:
        m = m_bar
    ux, uy = u_nom[0], u_nom[1]
    if escaping:
        ux, uy = escape_nominal(ux, uy, float(np.radians(params.escape_angle_deg)))
    x, y, n_active, infeasible = solver(float(ux), float(uy), ax, ay, b, m, m_bar)
    return np.array([x, y]), FilterStatus(n_active, infeasible, escaping)


@dataclass(frozen=True)
class FleetStep:
    """One filter step of every agent (N agents): velocities (N, 2) m/s and per-agent status and clocks."""

    u: FloatArray
    blocked: BoolArray
    n_active: IntArray
    infeasible: BoolArray
    escaping: BoolArray
    started: BoolArray
    stall_s: FloatArray
    escape_left_s: FloatArray


@dataclass
class FleetFilter:
    """Every agent's filter, as each agent runs it alone: what the single-process simulator calls per substep.

    ``clearance`` (N, N) m per pair; ``v_max`` and ``lateral_max`` (m/s) the unicycles' box (see
    :func:`filter_velocity`); ``solver`` :func:`solve_qp` or a compilation of it. The deadlock clocks are state:
    :meth:`step` computes the next ones without changing anything, :meth:`commit` keeps them once the step is taken.
    """

    params: SafetyParams
    clearance: FloatArray
    v_max: float | None = None
    lateral_max: float | None = None
    solver: Solver = solve_qp
    stall_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    escape_left_s: FloatArray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        n = len(self.clearance)
        if len(self.stall_s) != n:
            self.stall_s = np.zeros(n)
            self.escape_left_s = np.zeros(n)

    def step(self, p: FloatArray, u_nom: FloatArray, h: float, heading: FloatArray | None = None) -> FleetStep:
        """Filter each agent's ``u_nom`` (N, 2) at control points ``p`` (N, 2) for a step of ``h`` seconds.

        An agent whose nominal velocity meets all its barrier rows keeps it exactly (``blocked`` False).
        """
        pr = self.params
        n = len(p)
        lx = p[:, None, 0] - p[None, :, 0]
        ly = p[:, None, 1] - p[None, :, 1]
        ax, ay, b = barrier_row(lx, ly, self.clearance, pr.gamma, pr.share)
        seen = (lx * lx + ly * ly <= pr.sensing_range_m**2) & ~np.eye(n, dtype=bool)
        blocked: BoolArray = np.asarray(
            (seen & (ax * u_nom[:, None, 0] + ay * u_nom[:, None, 1] < b - FEASIBILITY_TOL)).any(axis=1)
        )
        u = u_nom.copy()
        n_active = np.zeros(n, dtype=np.int64)
        infeasible = np.zeros(n, dtype=bool)
        escaping = np.zeros(n, dtype=bool)
        started = np.zeros(n, dtype=bool)
        stall = self.stall_s.copy()
        left = self.escape_left_s.copy()
        for i in np.flatnonzero(blocked | (stall > 0.0) | (left > 0.0)).tolist():
            js = seen[i]
            a = filter_agent_rows(
                u_nom[i],
                ax[i, js],
                ay[i, js],
                b[i, js],
                bool(blocked[i]),
                pr,
                float(stall[i]),
                float(left[i]),
                h,
                heading=None if heading is None else float(heading[i]),
                v_max=self.v_max,
                lateral_max=self.lateral_max,
                solver=self.solver,
            )
            u[i], stall[i], left[i], started[i] = a.u, a.stall_s, a.escape_left_s, a.started
            n_active[i], infeasible[i], escaping[i] = a.status
        return FleetStep(u, blocked, n_active, infeasible, escaping, started, stall, left)

    def commit(self, s: FleetStep) -> None:
        """Keep the deadlock clocks of a step that was taken."""
        self.stall_s = s.stall_s
        self.escape_left_s = s.escape_left_s


class AgentFilterStep(NamedTuple):
    """One agent's filter step: its velocity (2,) m/s, how the filter treated it, and its next deadlock clocks."""

    u: FloatArray
    status: FilterStatus
    blocked: bool
    stall_s: float
    escape_left_s: float
    started: bool


def filter_agent(
    u_nom: FloatArray | tuple[float, float],
    rel: Sequence[tuple[float, float]],
    clearance: Sequence[float],
    params: SafetyParams,
    stall_s: float,
    escape_left_s: float,
    h: float,
    *,
    heading: float | None = None,
    v_max: float | None = None,
    lateral_max: float | None = None,
) -> AgentFilterStep:
    """What :meth:`FleetFilter.step` does for one agent, for an agent that runs alone (the runtime's).

    ``rel`` (m, ``p_i - p_j``) and ``clearance`` (m) of the robots within sensing range; ``stall_s``,
    ``escape_left_s`` the deadlock clocks before a step of ``h`` seconds. The nominal velocity is kept exactly
    unless a barrier row binds it (``blocked``). The rows are :func:`barrier_row` on Python floats, one robot at a
    time (a handful: numpy's cost per call would be most of the work).
    """
    g, share = params.gamma, params.share
    rows = [
        _barrier_row_f(float(lx), float(ly), float(c), g, share) for (lx, ly), c in zip(rel, clearance, strict=True)
    ]
    ux, uy = float(u_nom[0]), float(u_nom[1])
    blocked = any(ax * ux + ay * uy < b - FEASIBILITY_TOL for ax, ay, b in rows)
    none = np.empty(0)  # the rows are read only where one binds
    ax, ay, b = (np.array(c, dtype=np.float64) for c in zip(*rows, strict=True)) if blocked else (none, none, none)
    return filter_agent_rows(
        np.array((ux, uy)), ax, ay, b, blocked, params, stall_s, escape_left_s, h, heading=heading, v_max=v_max,
        lateral_max=lateral_max,
    )  # fmt: skip


def filter_agent_rows(
    u_nom: FloatArray,
    ax: FloatArray,
    ay: FloatArray,
    b: FloatArray,
    blocked: bool,
    params: SafetyParams,
    stall_s: float,
    escape_left_s: float,
    h: float,
    *,
    heading: float | None = None,
    v_max: float | None = None,
    lateral_max: float | None = None,
    solver: Solver = solve_qp,
) -> AgentFilterStep:
    """:func:`filter_agent` from the barrier rows ``ax u_x + ay u_y >= b`` of the robots in range and whether they
    bind ``u_nom`` (``blocked``): the one step :meth:`FleetFilter.step` and an agent both take. The filter judges
    the unturned nominal velocity for the deadlock clocks and, while an escape runs, drives the turned one."""
    kw: dict[str, Any] = {"heading": heading, "v_max": v_max, "lateral_max": lateral_max, "solver": solver}
    u, st = np.array(u_nom, dtype=np.float64), FilterStatus(0, False, False)
    plain_speed = 0.0
    if blocked:
        u, st = filter_rows(u_nom, ax, ay, b, params, **kw)
        plain_speed = float(np.hypot(u[0], u[1]))
        if params.escape and escape_left_s > 0.0:
            u, st = filter_rows(u_nom, ax, ay, b, params, escaping=True, **kw)
    started = False
    if params.escape and (blocked or stall_s > 0.0 or escape_left_s > 0.0):
        stall_s, escape_left_s, started = escape_update(
            plain_speed,
            float(np.hypot(u_nom[0], u_nom[1])),
            blocked,
            stall_s,
            escape_left_s,
            h,
            params.stall_ratio,
            params.stall_speed_mps,
            params.stall_hold_s,
            params.escape_s,
            params.release_ratio,
        )
    return AgentFilterStep(u, st, blocked, stall_s, escape_left_s, started)
