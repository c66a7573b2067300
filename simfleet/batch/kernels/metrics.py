"""The batch's shape-error samples compiled over the blocked state: :func:`agent.metrics.shape_error` of every
trial's control points, without gathering them into (trials, N, 2) first.

The same fit as :func:`agent.metrics.shape_error` (centre, best rotation by ``atan2`` of the summed dot and cross
products, the RMS miss), compiling its elementwise functions (``rotated_xy``, ``squared_miss``); its sums run in
another order than numpy's, so the two agree to a few ulp, not bit for bit (tested).
"""

from __future__ import annotations

import math

import numpy as np

from agent import metrics as agent_metrics
from simfleet.batch.kernels.layout import PX, PY, inline, jit

rotated_xy = inline(agent_metrics.rotated_xy)
squared_miss = inline(agent_metrics.squared_miss)


@jit
def shape_errors(agents, n_trials, qx, qy, agent_in, out):  # type: ignore[no-untyped-def]
    """``out[trial]``: the shape error (m) of each trial's control points against the centred targets ``(qx, qy)``
    (N,), slot ``j`` of trial ``tr`` played by agent ``agent_in[tr, j]``."""
    n_blocks, n, lanes = agents.shape[0], agents.shape[2], agents.shape[3]
    mx = np.empty(lanes)
    my = np.empty(lanes)
    dot = np.empty(lanes)
    cross = np.empty(lanes)
    c = np.empty(lanes)
    s = np.empty(lanes)
    e = np.empty(lanes)
    for b in range(n_blocks):
        used = min(lanes, n_trials - b * lanes)
        if used <= 0:
            break
        for t in range(used):
            mx[t] = 0.0
            my[t] = 0.0
            dot[t] = 0.0
            cross[t] = 0.0
            e[t] = 0.0
        for j in range(n):
            for t in range(used):
                mx[t] += agents[b, PX, j, t]
                my[t] += agents[b, PY, j, t]
        for t in range(used):
            mx[t] /= n
            my[t] /= n
        for j in range(n):
            for t in range(used):
                a = agent_in[b * lanes + t, j]
                px = agents[b, PX, j, t] - mx[t]
                py = agents[b, PY, j, t] - my[t]
                dot[t] += qx[a] * px + qy[a] * py
                cross[t] += qx[a] * py - qy[a] * px
        for t in range(used):
            th = math.atan2(cross[t], dot[t])
            c[t] = math.cos(th)
            s[t] = math.sin(th)
        for j in range(n):
            for t in range(used):
                a = agent_in[b * lanes + t, j]
                rx, ry = rotated_xy(c[t], s[t], qx[a], qy[a])
                e[t] += squared_miss(rx, ry, agents[b, PX, j, t] - mx[t], agents[b, PY, j, t] - my[t])
        for t in range(used):
            out[b * lanes + t] = math.sqrt(e[t] / n)
