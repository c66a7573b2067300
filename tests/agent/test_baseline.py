"""The conventional baseline (a reconstruction): relabeling and its edge-only field."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agent.baseline import angular_order, conventional_field, relabel
from agent.formation import load_formation
from agent.law import fleet_field, plan

HEX = Path(__file__).resolve().parents[2] / "configs" / "formations" / "hexagon.yaml"


def test_relabel_recovers_a_permuted_formation() -> None:
    f = load_formation(HEX)
    perm = np.array([3, 1, 5, 4, 2, 0])
    p = np.empty_like(f.targets)
    p[perm] = f.targets
    slot_of = relabel(p, f.targets)
    np.testing.assert_array_equal(slot_of, np.argsort(perm))


def test_identity_labels_give_the_plain_edge_field() -> None:
    f = load_formation(HEX)
    fp = plan(f.law_graph(), use_area=False)
    p = f.targets * 1.4
    np.testing.assert_allclose(conventional_field(p, fp, np.arange(6)), fleet_field(p, fp))


def test_angular_order_is_anticlockwise() -> None:
    pts = np.array([[1.0, 0.0], [0.0, -1.0], [-1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(angular_order(pts), [1, 0, 3, 2])
