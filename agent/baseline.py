"""The conventional method the paper compares with: edge tension only, plus virtual relabeling.

This is a **reconstruction** of reference [6] (Falconi et al.), whose exact formulas are not public
here: the same pair-tension term on the edges with no area term, and virtual relabeling, a global
broadcast step that reassigns agents to formation slots by their anticlockwise angular order about
the centroid (the cyclic shift chosen to fit the targets best). It needs global state, which the
proposed method does not.
"""

from __future__ import annotations

import numpy as np

from agent.law import FieldPlan, fleet_field
from agent.metrics import shape_error
from agent.types import FloatArray, IntArray


def angular_order(p: FloatArray) -> IntArray:
    """Indices of ``p`` (N, 2) sorted anticlockwise by angle about their centroid (stable on ties)."""
    c = p - p.mean(axis=0)
    return np.argsort(np.arctan2(c[:, 1], c[:, 0]), kind="stable").astype(np.int64)


def relabel(p: FloatArray, targets: FloatArray) -> IntArray:
    """Virtual relabeling: ``slot_of[a]`` is the formation slot agent ``a`` plays.

    Agents and slots are both ordered anticlockwise about their centroids; of the N cyclic
    matchings between the two orders, the one with the smallest shape error is taken.
    """
    out: IntArray = relabel_batch(p[None], targets)[0]
    return out


def relabel_batch(p: FloatArray, targets: FloatArray) -> IntArray:
    """:func:`relabel` for many fleets at once: ``p`` (..., N, 2) -> ``slot_of`` (..., N).

    Ties between cyclic shifts go to the first one, as in a loop over shifts.
    """
    n = p.shape[-2]
    lead = p.shape[:-2]
    flat = p.reshape(-1, n, 2)
    c = flat - flat.mean(axis=-2, keepdims=True)
    agents = np.argsort(np.arctan2(c[..., 1], c[..., 0]), axis=-1, kind="stable")
    slots = angular_order(targets)
    shifts = np.arange(n)
    rolled = slots[(np.arange(n)[None, :] + shifts[:, None]) % n]
    rows = np.arange(flat.shape[0])[:, None]
    slot_of = np.empty((n, flat.shape[0], n), dtype=np.int64)
    errs = np.empty((n, flat.shape[0]))
    for shift in range(n):
        slot_of[shift][rows, agents] = rolled[shift][None, :]
        agent_in = np.empty_like(slot_of[shift])
        agent_in[rows, slot_of[shift]] = np.arange(n)[None, :]
        errs[shift] = shape_error(np.take_along_axis(flat, agent_in[..., None], axis=1), targets)
    best = np.argmin(np.where(np.isnan(errs), np.inf, errs), axis=0)
    out: IntArray = slot_of[best, np.arange(flat.shape[0])].reshape(*lead, n)
    return out


def conventional_field(p: FloatArray, fp_edges: FieldPlan, slot_of: IntArray) -> FloatArray:
    """Edge-tension field (no area term) with agent ``a`` playing slot ``slot_of[a]``; ``p`` is (N, 2)."""
    agent_in = np.empty_like(slot_of)
    agent_in[slot_of] = np.arange(slot_of.size)
    return fleet_field(p[agent_in], fp_edges)[slot_of]
