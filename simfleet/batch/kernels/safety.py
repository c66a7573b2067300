"""Compiled safety filter of the batch simulator: ``agent.safety``'s own functions over every agent of every trial.

The filter is not restated here. numba compiles ``agent.safety``'s hot functions (``barrier_row``, ``box_rows``,
``disc_rows``, ``solve_qp``, ``escape_nominal``, ``escape_update``, ``held_command``) and these kernels gather
their inputs as :class:`agent.safety.FleetFilter` does in the single-process simulator: at the start of each
substep, every agent takes its nominal velocity (the law's, a unicycle's saturated command's), checks it against
its share of every pair's constraint with the robots within sensing range (:func:`nominal_and_blocked`), and only
an agent that one of them binds solves its QP over those rows and its velocity limits (:func:`filter_agent`; the
others hold their nominal velocity, :func:`hold_nominal`). The deadlock clocks and the counts move on when the
substep is accepted (:func:`commit_block`, :func:`count_step`). What runs for every agent runs over all lanes of a
block at once and branch-free, so that it vectorises; only the bound agents' QPs run one by one.

The filter sees the true positions (it stands for each robot's own range sensing), also when the law sees positions
received over the network model. The integrator that holds the filtered velocities is in
:mod:`simfleet.batch.kernels.step`; the fields it uses are in :mod:`simfleet.batch.kernels.layout`.
"""

from __future__ import annotations

import math

from agent import kinematics
from agent import safety as agent_safety
from simfleet.batch.kernels.layout import (
    ACTION,
    ACTIVE_IN_STEP,
    BLOCKED,
    COS,
    ESCAPE_LEFT_S,
    ESCAPES,
    HELD_UX,
    HELD_UY,
    INFEASIBLE,
    INFEASIBLE_IN_STEP,
    NOMINAL_SPEED,
    NOMINAL_UX,
    NOMINAL_UY,
    PLAIN_SPEED,
    PX,
    PY,
    SAFETY_ACTIVE,
    SAFETY_INFEASIBLE,
    SIN,
    STALL_S,
    SUBSTEP,
    UX,
    UY,
    inline,
    jit,
)

barrier_row = inline(agent_safety.barrier_row)
box_rows = inline(agent_safety.box_rows)
disc_rows = inline(agent_safety.disc_rows)
solve_qp = jit(agent_safety.solve_qp)
escape_nominal = inline(agent_safety.escape_nominal)
escape_update = inline(agent_safety.escape_update)
held_command = inline(agent_safety.held_command)
driven_velocity_xy = inline(kinematics.driven_velocity_xy)

FEASIBILITY_TOL = agent_safety.FEASIBILITY_TOL
DISC_SIDES = agent_safety.DISC_SIDES


def row_capacity(n_agents: int) -> int:
    """Rows one agent's QP may need: a barrier row per other robot, then its velocity limits."""
    return max(n_agents - 1, 1) + max(4, DISC_SIDES)


@jit
def nominal_and_blocked(agents, guard, b, robot, safety, acc):  # type: ignore[no-untyped-def]
    """Every agent's nominal velocity in block ``b`` (all lanes), and whether a barrier row binds it (``BLOCKED``).

    Needs the block's field (``UX``, ``UY``) and control points at the substep's start; ``acc`` is a lane-long
    scratch row. Each agent's rows against every other robot are computed on its own (a pair's twice, once per
    end: agent ``j``'s row ``l_ji = -l_ij`` is bit for bit ``i``'s negated), so that the loop over lanes
    vectorises. ``NOMINAL_SPEED`` is left to :func:`filter_agent`: only a bound agent's is ever read.
    """
    n, lanes = agents.shape[2], agents.shape[3]
    saturated = robot.unicycle and safety.saturated
    for i in range(n):
        for t in range(lanes):
            ux = agents[b, UX, i, t]
            uy = agents[b, UY, i, t]
            if saturated:
                c = agents[b, COS, i, t]
                s = agents[b, SIN, i, t]
                ux, uy = driven_velocity_xy(ux, uy, c, s, robot.L, robot.v_max, robot.w_max)
            guard[b, NOMINAL_UX, i, t] = ux
            guard[b, NOMINAL_UY, i, t] = uy
    for i in range(n):
        for t in range(lanes):
            acc[t] = 0.0
        for j in range(n):
            if j == i:
                continue
            for t in range(lanes):
                lx = agents[b, PX, i, t] - agents[b, PX, j, t]
                ly = agents[b, PY, i, t] - agents[b, PY, j, t]
                seen = lx * lx + ly * ly <= safety.sensing_range2
                ax, ay, bb = barrier_row(lx, ly, safety.clearance, safety.gamma, safety.share)
                along = ax * guard[b, NOMINAL_UX, i, t] + ay * guard[b, NOMINAL_UY, i, t]
                acc[t] = 1.0 if seen & (along < bb - FEASIBILITY_TOL) else acc[t]
        for t in range(lanes):
            guard[b, BLOCKED, i, t] = acc[t]


@jit
def hold_nominal(guard, trials, b, start_code):  # type: ignore[no-untyped-def]
    """Every agent of every lane of block ``b`` whose ``ACTION`` is ``start_code`` (it starts a substep) holds its
    nominal velocity (branch-free), as one that no barrier row binds does; :func:`filter_agent` then replaces the
    bound ones'."""
    n, lanes = guard.shape[2], guard.shape[3]
    for i in range(n):
        for t in range(lanes):
            start = trials[b, ACTION, t] == start_code
            guard[b, HELD_UX, i, t] = guard[b, NOMINAL_UX, i, t] if start else guard[b, HELD_UX, i, t]
            guard[b, HELD_UY, i, t] = guard[b, NOMINAL_UY, i, t] if start else guard[b, HELD_UY, i, t]
            guard[b, PLAIN_SPEED, i, t] = 0.0 if start else guard[b, PLAIN_SPEED, i, t]
            guard[b, INFEASIBLE, i, t] = 0.0 if start else guard[b, INFEASIBLE, i, t]


@inline
def filter_agent(batch, b, i, t):  # type: ignore[no-untyped-def]
    """The velocity agent ``i`` of lane ``t`` holds over the substep (``HELD_UX``, ``HELD_UY``) when a barrier row
    binds its nominal one: the QP's over its rows and velocity limits (turned first while it escapes a deadlock),
    as :meth:`agent.safety.FleetFilter.step` gives it."""
    agents, guard = batch.state.agents, batch.state.guard
    robot, safety = batch.robot, batch.safety
    rows = batch.round.rows
    ax, ay, bb = rows[0], rows[1], rows[2]
    n = agents.shape[2]
    nx = guard[b, NOMINAL_UX, i, t]
    ny = guard[b, NOMINAL_UY, i, t]
    guard[b, NOMINAL_SPEED, i, t] = math.hypot(nx, ny)
    pxi = agents[b, PX, i, t]
    pyi = agents[b, PY, i, t]
    m = 0
    for j in range(n):
        lx = pxi - agents[b, PX, j, t]
        ly = pyi - agents[b, PY, j, t]
        if j != i and lx * lx + ly * ly <= safety.sensing_range2:
            ax[m], ay[m], bb[m] = barrier_row(lx, ly, safety.clearance, safety.gamma, safety.share)
            m += 1
    m_bar = m
    if robot.unicycle:
        m += box_rows(agents[b, COS, i, t], agents[b, SIN, i, t], robot.v_max, safety.lateral_max, ax, ay, bb, m)
    elif math.isfinite(safety.disc_v_max):
        m += disc_rows(safety.disc_v_max, DISC_SIDES, ax, ay, bb, m)
    ux, uy, _, infeasible = solve_qp(nx, ny, ax, ay, bb, m, m_bar)
    guard[b, PLAIN_SPEED, i, t] = math.hypot(ux, uy)
    if safety.escape and guard[b, ESCAPE_LEFT_S, i, t] > 0.0:
        ex, ey = escape_nominal(nx, ny, safety.escape_angle)
        ux, uy, _, infeasible = solve_qp(float(ex), float(ey), ax, ay, bb, m, m_bar)
    guard[b, HELD_UX, i, t] = ux
    guard[b, HELD_UY, i, t] = uy
    guard[b, INFEASIBLE, i, t] = 1.0 if infeasible else 0.0


@jit
def commit_block(batch, b, accepted):  # type: ignore[no-untyped-def]
    """The deadlock clocks and counts of every lane of block ``b`` whose ``accepted[t]`` is 1, after a substep of
    ``SUBSTEP`` seconds (``agent.safety``'s ``escape_update``, as :meth:`agent.safety.FleetFilter.commit` keeps
    them); the other lanes keep theirs."""
    guard, trials, safety = batch.state.guard, batch.state.trials, batch.safety
    n, lanes = guard.shape[2], guard.shape[3]
    for i in range(n):
        for t in range(lanes):
            acc = accepted[t] != 0.0
            blocked = guard[b, BLOCKED, i, t] != 0.0
            if safety.escape:
                stall, left, started = escape_update(
                    guard[b, PLAIN_SPEED, i, t],
                    guard[b, NOMINAL_SPEED, i, t],
                    blocked,
                    guard[b, STALL_S, i, t],
                    guard[b, ESCAPE_LEFT_S, i, t],
                    trials[b, SUBSTEP, t],
                    safety.stall_ratio,
                    safety.stall_speed,
                    safety.stall_hold_s,
                    safety.escape_s,
                    safety.release_ratio,
                )
                guard[b, STALL_S, i, t] = stall if acc else guard[b, STALL_S, i, t]
                guard[b, ESCAPE_LEFT_S, i, t] = left if acc else guard[b, ESCAPE_LEFT_S, i, t]
                trials[b, ESCAPES, t] += 1.0 if acc and started else 0.0
            guard[b, ACTIVE_IN_STEP, i, t] = 1.0 if acc and blocked else guard[b, ACTIVE_IN_STEP, i, t]
            infeasible = guard[b, INFEASIBLE, i, t] != 0.0
            guard[b, INFEASIBLE_IN_STEP, i, t] = 1.0 if acc and infeasible else guard[b, INFEASIBLE_IN_STEP, i, t]


@jit
def count_step(guard, trials, b):  # type: ignore[no-untyped-def]
    """At the end of an output step: add its agent-steps with the filter active (or infeasible) to the counts."""
    n, lanes = guard.shape[2], guard.shape[3]
    for i in range(n):
        for t in range(lanes):
            trials[b, SAFETY_ACTIVE, t] += guard[b, ACTIVE_IN_STEP, i, t]
            trials[b, SAFETY_INFEASIBLE, t] += guard[b, INFEASIBLE_IN_STEP, i, t]
            guard[b, ACTIVE_IN_STEP, i, t] = 0.0
            guard[b, INFEASIBLE_IN_STEP, i, t] = 0.0
