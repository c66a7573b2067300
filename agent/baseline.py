"""The conventional method the paper compares with: edge tension only, plus virtual relabeling.

This is a **reconstruction** of reference [6] (Falconi et al.), whose exact formulas are not public
here: the same pair-tension term on the edges with no area term, and virtual relabeling, a global
broadcast step that reassigns agents to formation slots by their anticlockwise angular order about
the centroid (the cyclic shift chosen to fit the targets best). It needs global state, which the
proposed method does not.
"""

from __future__ import annotations

import numpy as np

from agent.law import FieldPlan, FloatArray, IntArray, fleet_field
from agent.metrics import shape_error


def angular_order(p: FloatArray) -> IntArray:
    """Indices of ``p`` (N, 2) sorted anticlockwise by angle about their centroid (stable on ties)."""
    c = p - p.mean(axis=0)
    return np.argsort(np.arctan2(c[:, 1], c[:, 0]), kind="stable").astype(np.int64)


def relabel(p: FloatArray, targets: FloatArray) -> IntArray:
    """Virtual relabeling: ``slot_of[a]`` is the formation slot agent ``a`` plays.

    Agents and slots are both ordered anticlockwise about their centroids; of the N cyclic
    matchings between the two orders, the one with the smallest shape error is taken.
    """
    n = p.shape[0]
    agents = angular_order(p)
    slots = angular_order(targets)
    best: IntArray | None = None
    best_err = np.inf
    for shift in range(n):
        slot_of = np.empty(n, dtype=np.int64)
        slot_of[agents] = np.roll(slots, -shift)
        agent_in = np.empty(n, dtype=np.int64)
        agent_in[slot_of] = np.arange(n)
        err = float(shape_error(p[agent_in], targets))
        if err < best_err:
            best, best_err = slot_of, err
    assert best is not None
    return best


def conventional_field(p: FloatArray, fp_edges: FieldPlan, slot_of: IntArray) -> FloatArray:
    """Edge-tension field (no area term) with agent ``a`` playing slot ``slot_of[a]``; ``p`` is (N, 2)."""
    agent_in = np.empty_like(slot_of)
    agent_in[slot_of] = np.arange(slot_of.size)
    return fleet_field(p[agent_in], fp_edges)[slot_of]
