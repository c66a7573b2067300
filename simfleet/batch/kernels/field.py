"""Compiled kernels of the batch simulator (numba): the law gathered over many fleets at once.

The law is not restated here. numba compiles ``agent.law``'s own elementwise functions (``pair_distance``,
``pair_sinh``, ``pair_coefficient_from_sinh``, ``pair_stiffness``, ``signed_area_xy``, ``area_coefficient``,
``area_stiffness``) and ``agent.kinematics``' (``control_point_xy``, ``body_velocity``). The law's one
transcendental, :func:`agent.law.sinh`, is plain arithmetic, so it vectorises here like the rest and gives the same
bits as numpy. These kernels only gather relative vectors and sum the terms per agent, as
:func:`agent.law.fleet_field` does.

A *round* evaluates the field at every active trial's current state: :func:`distances` (with each view's
``pair_sinh``), then :func:`field_block`; :mod:`simfleet.batch.kernels.step` then moves each trial's integrator on.
The data layout and the groups of arguments are in :mod:`simfleet.batch.kernels.layout`.
"""

from __future__ import annotations

import math

import numpy as np

from agent import kinematics
from agent import law as agent_law
from simfleet.batch.kernels.layout import (
    COS,
    DTH,
    DX,
    DY,
    FINITE,
    GAP,
    PX,
    PY,
    SIN,
    SPEED,
    STIFFNESS,
    STIFFNESS_MAX,
    TH,
    TRUE_GAP,
    TURN_RATE,
    UX,
    UY,
    X,
    Y,
    inline,
    jit,
)

pair_distance = inline(agent_law.pair_distance)
pair_sinh = inline(agent_law.pair_sinh)
pair_coefficient_from_sinh = inline(agent_law.pair_coefficient_from_sinh)
pair_stiffness = inline(agent_law.pair_stiffness)
signed_area_xy = inline(agent_law.signed_area_xy)
area_coefficient = inline(agent_law.area_coefficient)
area_stiffness = inline(agent_law.area_stiffness)
control_point_xy = inline(kinematics.control_point_xy)
body_velocity = inline(kinematics.body_velocity)
saturated_command = inline(kinematics.saturated_command)


@jit
def control_points(agents, b, robot):  # type: ignore[no-untyped-def]
    """Control points (and heading cosines and sines) of block ``b`` from its poses."""
    n, lanes = agents.shape[2], agents.shape[3]
    for i in range(n):
        if robot.unicycle:
            for t in range(lanes):
                c = math.cos(agents[b, TH, i, t])
                s = math.sin(agents[b, TH, i, t])
                agents[b, COS, i, t] = c
                agents[b, SIN, i, t] = s
                px, py = control_point_xy(agents[b, X, i, t], agents[b, Y, i, t], c, s, robot.L)  # type: ignore[arg-type]
                agents[b, PX, i, t] = px
                agents[b, PY, i, t] = py
        else:
            for t in range(lanes):
                agents[b, PX, i, t] = agents[b, X, i, t]
                agents[b, PY, i, t] = agents[b, Y, i, t]


@jit
def distances(batch, m):  # type: ignore[no-untyped-def]
    """Phase 1 of a round on blocks ``round.blocks[:m]``: control points, each view's distance, the gaps to delta.

    Sets ``round.dist``, its ``round.sinh`` and each trial's ``GAP`` (and ``TRUE_GAP`` with exact positions;
    measured ones get it in :func:`field_block`).
    """
    agents, trials, heard = batch.state.agents, batch.state.trials, batch.state.heard
    edge_a, edge_b, delta = batch.law.edge_a, batch.law.edge_b, batch.law.delta
    measured = batch.network.measured
    dist, sinh, view_k = batch.round.dist, batch.round.sinh, batch.round.view_k
    lanes = agents.shape[3]
    for j in range(m):
        b = batch.round.blocks[j]
        control_points(agents, b, batch.robot)
        for t in range(lanes):
            trials[b, GAP, t] = np.inf
            trials[b, TRUE_GAP, t] = np.inf
        for e in range(edge_a.shape[0]):
            a = edge_a[e]
            c = edge_b[e]
            if measured:
                for t in range(lanes):
                    ax = agents[b, PX, a, t]
                    ay = agents[b, PY, a, t]
                    cx = agents[b, PX, c, t]
                    cy = agents[b, PY, c, t]
                    dist[j, 2 * e, t] = pair_distance(ax - heard[b, a, c, 0, t], ay - heard[b, a, c, 1, t])
                    dist[j, 2 * e + 1, t] = pair_distance(cx - heard[b, c, a, 0, t], cy - heard[b, c, a, 1, t])
            else:
                for t in range(lanes):
                    lx = agents[b, PX, a, t] - agents[b, PX, c, t]
                    ly = agents[b, PY, a, t] - agents[b, PY, c, t]
                    dist[j, e, t] = pair_distance(lx, ly)
        for v in range(dist.shape[1]):
            for t in range(lanes):
                trials[b, GAP, t] = min(trials[b, GAP, t], dist[j, v, t] - delta)
            for t in range(lanes):
                sinh[j, v, t] = pair_sinh(dist[j, v, t], view_k[j, v, t], delta)
        if not measured:
            for t in range(lanes):
                trials[b, TRUE_GAP, t] = trials[b, GAP, t]


@jit
def _pair_terms(agents, b, j, dist, sinh, law):  # type: ignore[no-untyped-def]
    """Exact positions: each edge's term on both ends and its Jacobian bound."""
    lanes = agents.shape[3]
    for e in range(law.edge_a.shape[0]):
        a = law.edge_a[e]
        c = law.edge_b[e]
        k = law.edge_k[e]
        alpha = law.edge_alpha[e]
        for t in range(lanes):
            lx = agents[b, PX, a, t] - agents[b, PX, c, t]
            ly = agents[b, PY, a, t] - agents[b, PY, c, t]
            d = dist[j, e, t]
            s = sinh[j, e, t]
            w = pair_coefficient_from_sinh(s, d, k, alpha)
            agents[b, UX, a, t] -= w * lx
            agents[b, UY, a, t] -= w * ly
            agents[b, UX, c, t] += w * lx
            agents[b, UY, c, t] += w * ly
            stiff = pair_stiffness(s, w, k, alpha)
            agents[b, STIFFNESS, a, t] += stiff
            agents[b, STIFFNESS, c, t] += stiff


@jit
def _area_terms(agents, b, law):  # type: ignore[no-untyped-def]
    """Exact positions: each triplet's term on its three vertices (Z is the same from each)."""
    lanes = agents.shape[3]
    for m in range(law.tri_i.shape[0]):
        i = law.tri_i[m]
        j = law.tri_j[m]
        k = law.tri_k[m]
        gain = law.tri_gain[m]
        z_star = law.tri_area[m]
        for t in range(lanes):
            lijx = agents[b, PX, i, t] - agents[b, PX, j, t]
            lijy = agents[b, PY, i, t] - agents[b, PY, j, t]
            lkix = agents[b, PX, k, t] - agents[b, PX, i, t]
            lkiy = agents[b, PY, k, t] - agents[b, PY, i, t]
            ljkx = agents[b, PX, j, t] - agents[b, PX, k, t]
            ljky = agents[b, PY, j, t] - agents[b, PY, k, t]
            cf = area_coefficient(signed_area_xy(lijx, lijy, -lkix, -lkiy), gain, z_star)
            agents[b, UX, i, t] -= cf * ljky
            agents[b, UY, i, t] += cf * ljkx
            agents[b, UX, j, t] -= cf * lkiy
            agents[b, UY, j, t] += cf * lkix
            agents[b, UX, k, t] -= cf * lijy
            agents[b, UY, k, t] += cf * lijx
            agents[b, STIFFNESS, i, t] += area_stiffness(ljkx, ljky, gain)
            agents[b, STIFFNESS, j, t] += area_stiffness(lkix, lkiy, gain)
            agents[b, STIFFNESS, k, t] += area_stiffness(lijx, lijy, gain)


@jit
def _view_term(agents, heard, b, j, v, a, c, t, dist, sinh, k, alpha):  # type: ignore[no-untyped-def]
    """Measured positions: agent ``a``'s term for its measurement of ``c`` (view ``v``), in lane ``t``."""
    lx = agents[b, PX, a, t] - heard[b, a, c, 0, t]
    ly = agents[b, PY, a, t] - heard[b, a, c, 1, t]
    d = dist[j, v, t]
    s = sinh[j, v, t]
    w = pair_coefficient_from_sinh(s, d, k, alpha)
    agents[b, UX, a, t] -= w * lx
    agents[b, UY, a, t] -= w * ly
    agents[b, STIFFNESS, a, t] += pair_stiffness(s, w, k, alpha)


@jit
def _rotation_term(agents, heard, b, x, y, z, t, gain, z_star):  # type: ignore[no-untyped-def]
    """Measured positions: agent ``x``'s term of triplet (x, y, z), gathered as :func:`agent.law.area_term` does."""
    lxyx = agents[b, PX, x, t] - heard[b, x, y, 0, t]
    lxyy = agents[b, PY, x, t] - heard[b, x, y, 1, t]
    lxzx = agents[b, PX, x, t] - heard[b, x, z, 0, t]
    lxzy = agents[b, PY, x, t] - heard[b, x, z, 1, t]
    cf = area_coefficient(signed_area_xy(lxyx, lxyy, lxzx, lxzy), gain, z_star)
    ljkx = lxzx - lxyx
    ljky = lxzy - lxyy
    agents[b, UX, x, t] -= cf * ljky
    agents[b, UY, x, t] += cf * ljkx
    agents[b, STIFFNESS, x, t] += area_stiffness(ljkx, ljky, gain)


@jit
def _measured_terms(state, b, j, dist, sinh, law):  # type: ignore[no-untyped-def]
    """Measured positions: every agent's terms from its own measurements, and the true gap into ``TRUE_GAP``."""
    agents, heard, trials = state.agents, state.heard, state.trials
    lanes = agents.shape[3]
    for e in range(law.edge_a.shape[0]):
        a = law.edge_a[e]
        c = law.edge_b[e]
        for t in range(lanes):
            _view_term(agents, heard, b, j, 2 * e, a, c, t, dist, sinh, law.edge_k[e], law.edge_alpha[e])
            _view_term(agents, heard, b, j, 2 * e + 1, c, a, t, dist, sinh, law.edge_k[e], law.edge_alpha[e])
            d = pair_distance(agents[b, PX, a, t] - agents[b, PX, c, t], agents[b, PY, a, t] - agents[b, PY, c, t])
            trials[b, TRUE_GAP, t] = min(trials[b, TRUE_GAP, t], d - law.delta)
    if law.use_area:
        for m in range(law.tri_i.shape[0]):
            i = law.tri_i[m]
            jj = law.tri_j[m]
            k = law.tri_k[m]
            for t in range(lanes):
                _rotation_term(agents, heard, b, i, jj, k, t, law.tri_gain[m], law.tri_area[m])
                _rotation_term(agents, heard, b, jj, k, i, t, law.tri_gain[m], law.tri_area[m])
                _rotation_term(agents, heard, b, k, i, jj, t, law.tri_gain[m], law.tri_area[m])


@jit
def rates(state, b, robot):  # type: ignore[no-untyped-def]
    """Pose rates from the field (saturated unicycle commands, eq. 4), and the per-trial step bounds."""
    agents, trials = state.agents, state.trials
    unicycle, L, v_max, w_max = robot.unicycle, robot.L, robot.v_max, robot.w_max
    n, lanes = agents.shape[2], agents.shape[3]
    for t in range(lanes):
        trials[b, STIFFNESS_MAX, t] = 0.0
        trials[b, SPEED, t] = 0.0
        trials[b, TURN_RATE, t] = 0.0
        trials[b, FINITE, t] = 0.0
    for i in range(n):
        for t in range(lanes):
            ux = agents[b, UX, i, t]
            uy = agents[b, UY, i, t]
            trials[b, STIFFNESS_MAX, t] = max(trials[b, STIFFNESS_MAX, t], agents[b, STIFFNESS, i, t])
            if unicycle:
                c = agents[b, COS, i, t]
                s = agents[b, SIN, i, t]
                v, w = saturated_command(ux, uy, c, s, L, v_max, w_max)
                agents[b, DX, i, t] = v * c
                agents[b, DY, i, t] = v * s
                agents[b, DTH, i, t] = w
                trials[b, SPEED, t] = max(trials[b, SPEED, t], abs(v))
                trials[b, TURN_RATE, t] = max(trials[b, TURN_RATE, t], abs(w))
                trials[b, FINITE, t] += ux + uy
            else:
                agents[b, DX, i, t] = ux
                agents[b, DY, i, t] = uy
                agents[b, DTH, i, t] = 0.0
                trials[b, SPEED, t] = max(trials[b, SPEED, t], math.sqrt(ux * ux + uy * uy))
                trials[b, FINITE, t] += ux + uy
    for t in range(lanes):
        if unicycle:
            trials[b, SPEED, t] += L * trials[b, TURN_RATE, t]
        ok = math.isfinite(trials[b, FINITE, t]) and math.isfinite(trials[b, STIFFNESS_MAX, t])
        trials[b, FINITE, t] = 1.0 if ok else 0.0


@jit
def field_block(batch, j):  # type: ignore[no-untyped-def]
    """Every agent's ``pdot`` (``UX``, ``UY``) and Jacobian bound in block ``round.blocks[j]``, from round row ``j``
    (``round.dist`` and ``round.sinh``)."""
    state, law, dist, sinh = batch.state, batch.law, batch.round.dist, batch.round.sinh
    agents = state.agents
    b = batch.round.blocks[j]
    n, lanes = agents.shape[2], agents.shape[3]
    for i in range(n):
        for t in range(lanes):
            agents[b, UX, i, t] = 0.0
            agents[b, UY, i, t] = 0.0
            agents[b, STIFFNESS, i, t] = 0.0
    if batch.network.measured:
        _measured_terms(state, b, j, dist, sinh, law)
    else:
        _pair_terms(agents, b, j, dist, sinh, law)
        if law.use_area:
            _area_terms(agents, b, law)
    fx, fy = batch.integrator.feed[0], batch.integrator.feed[1]
    if fx != 0.0 or fy != 0.0:  # a moving formation: the leader's velocity on top of the law's
        for i in range(n):
            for t in range(lanes):
                agents[b, UX, i, t] += fx
                agents[b, UY, i, t] += fy


@jit
def open_field(handle):  # type: ignore[no-untyped-def]
    """The batch's field at its current state (no stepping), phase 1: every block's :func:`distances`.

    ``handle``: the batch's :class:`simfleet.batch.kernels.layout.BatchHandle`. Returns how many blocks the round
    has.
    """
    batch = handle.batch
    n_blocks = batch.state.agents.shape[0]
    for b in range(n_blocks):
        batch.round.blocks[b] = b
    distances(batch, n_blocks)
    return n_blocks


@jit
def close_field(handle, m):  # type: ignore[no-untyped-def]
    """Phase 2 after :func:`open_field`: :func:`field_block` of each of its ``m`` blocks."""
    batch = handle.batch
    for j in range(m):
        field_block(batch, j)
