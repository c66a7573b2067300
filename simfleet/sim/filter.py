"""The single-process simulator's safety filter, compiled: :meth:`agent.safety.FleetFilter.step` over every agent.

:class:`agent.safety.FleetFilter` gathers each agent's rows with numpy and calls the filter agent by agent from
Python, which is what the runtime's agents do one at a time; for 30 robots that loop is most of a run. Here
``agent.safety``'s own hot functions, as the batch kernels compile them (:mod:`simfleet.batch.kernels.safety`),
run in one compiled loop over the agents of one fleet, and :class:`CompiledFleetFilter` is a
:class:`~agent.safety.FleetFilter` whose :meth:`step` runs it. The results equal the numpy path's (tested on
random states, to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent import safety as agent_safety
from agent.safety import FleetFilter, FleetStep
from agent.types import FloatArray
from simfleet.batch.kernels.layout import jit
from simfleet.batch.kernels.safety import barrier_row as _barrier_row
from simfleet.batch.kernels.safety import box_rows as _box_rows
from simfleet.batch.kernels.safety import disc_rows as _disc_rows
from simfleet.batch.kernels.safety import escape_nominal as _escape_nominal
from simfleet.batch.kernels.safety import escape_update as _escape_update
from simfleet.batch.kernels.safety import solve_qp as _solve_qp

_TOL = agent_safety.FEASIBILITY_TOL
_SIDES = agent_safety.DISC_SIDES
_NO_LIMIT, _BOX, _DISC = 0, 1, 2


@jit
def _fleet_step(  # type: ignore[no-untyped-def]
    p, u_nom, cos_th, sin_th, limits, v_max, lateral_max, clearance, gamma, share, range2, escape, escape_angle,
    stall_ratio, stall_speed, stall_hold_s, escape_s, release_ratio, stall, left, h,
    u, blocked, n_active, infeasible, escaping, started,
):  # fmt: skip
    """:meth:`FleetFilter.step`'s loop; writes ``u`` .. ``started`` and updates ``stall`` and ``left`` in place."""
    n = p.shape[0]
    rows = n + max(4, _SIDES)
    ax = np.empty(rows)
    ay = np.empty(rows)
    bb = np.empty(rows)
    for i in range(n):
        nx = u_nom[i, 0]
        ny = u_nom[i, 1]
        m = 0
        bound = False
        for j in range(n):
            lx = p[i, 0] - p[j, 0]
            ly = p[i, 1] - p[j, 1]
            if j != i and lx * lx + ly * ly <= range2:
                ax[m], ay[m], bb[m] = _barrier_row(lx, ly, clearance[i, j], gamma, share)
                if ax[m] * nx + ay[m] * ny < bb[m] - _TOL:
                    bound = True
                m += 1
        blocked[i] = bound
        u[i, 0] = nx
        u[i, 1] = ny
        n_active[i] = 0
        infeasible[i] = False
        escaping[i] = False
        started[i] = False
        if not (bound or stall[i] > 0.0 or left[i] > 0.0):
            continue
        plain_speed = 0.0
        if bound:
            m_bar = m
            if limits == _BOX:
                m += _box_rows(cos_th[i], sin_th[i], v_max, lateral_max, ax, ay, bb, m)
            elif limits == _DISC:
                m += _disc_rows(v_max, _SIDES, ax, ay, bb, m)
            x, y, act, inf = _solve_qp(nx, ny, ax, ay, bb, m, m_bar)
            plain_speed = math.hypot(x, y)
            if escape and left[i] > 0.0:
                ex, ey = _escape_nominal(nx, ny, escape_angle)
                x, y, act, inf = _solve_qp(float(ex), float(ey), ax, ay, bb, m, m_bar)
                escaping[i] = True
            u[i, 0] = x
            u[i, 1] = y
            n_active[i] = act
            infeasible[i] = inf
        if escape:
            stall[i], left[i], started[i] = _escape_update(
                plain_speed, math.hypot(nx, ny), bound, stall[i], left[i], h, stall_ratio, stall_speed,
                stall_hold_s, escape_s, release_ratio,
            )  # fmt: skip


@dataclass
class CompiledFleetFilter(FleetFilter):
    """:class:`~agent.safety.FleetFilter` with :meth:`step` compiled (the same settings, state and results)."""

    def step(self, p: FloatArray, u_nom: FloatArray, h: float, heading: FloatArray | None = None) -> FleetStep:
        """As :meth:`agent.safety.FleetFilter.step`."""
        pr = self.params
        n = len(p)
        inf = math.inf
        if heading is not None:
            limits, v_max = _BOX, inf if self.v_max is None else self.v_max
            cos_th, sin_th = np.cos(heading), np.sin(heading)
        else:
            limits = _NO_LIMIT if self.v_max is None else _DISC
            v_max = inf if self.v_max is None else self.v_max
            cos_th = sin_th = np.zeros(n)
        lateral = inf if self.lateral_max is None else self.lateral_max
        stall, left = self.stall_s.copy(), self.escape_left_s.copy()
        u = np.empty((n, 2))
        blocked, infeasible = np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        escaping, started = np.empty(n, dtype=bool), np.empty(n, dtype=bool)
        n_active = np.empty(n, dtype=np.int64)
        _fleet_step(
            np.ascontiguousarray(p, dtype=np.float64), np.ascontiguousarray(u_nom, dtype=np.float64),
            np.ascontiguousarray(cos_th), np.ascontiguousarray(sin_th), limits, float(v_max), float(lateral),
            np.ascontiguousarray(self.clearance, dtype=np.float64), pr.gamma, pr.share, pr.sensing_range_m**2,
            pr.escape, float(np.radians(pr.escape_angle_deg)), pr.stall_ratio, pr.stall_speed_mps, pr.stall_hold_s,
            pr.escape_s, pr.release_ratio, stall, left, float(h), u, blocked, n_active, infeasible, escaping, started,
        )  # fmt: skip
        return FleetStep(u, blocked, n_active, infeasible, escaping, started, stall, left)
