"""The law against its potential, the tables' distances, and its symmetries."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.formation import load_formation
from agent.law import (
    SINH_CAP_X,
    agent_velocity,
    agent_velocity_floats,
    distance_from_k,
    fleet_field,
    k_from_distance,
    pair_sinh,
    pair_term,
    plan,
    potential,
    sinh,
)

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "formations"
PAPER = ["hexagon", "rectangle", "square", "two-triangles"]


def _ulps(got: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``got``'s error in units of the last place of the true ``sinh(x)`` (the C library's ``sinhl`` in 80 bits)."""
    ref = np.sinh(x.astype(np.longdouble))
    return np.asarray(np.abs(got.astype(np.longdouble) - ref) / np.spacing(np.abs(ref.astype(np.float64))))


@pytest.mark.skipif(np.finfo(np.longdouble).nmant < 63, reason="needs 80-bit long double as the reference")
def test_the_laws_sinh_is_within_three_ulp_everywhere_it_is_finite() -> None:
    rng = np.random.default_rng(0)
    x = np.concatenate([
        rng.uniform(-1.0, 1.0, 200_000),
        rng.uniform(-0.35, 0.35, 100_000),
        rng.uniform(-40.0, 40.0, 200_000),
        np.copysign(10.0 ** rng.uniform(-300.0, np.log10(SINH_CAP_X), 200_000), rng.uniform(-1, 1, 200_000)),
        np.arange(-1023, 1024) * np.log(2.0) / 2.0,  # the reduction's boundaries
    ])  # fmt: skip
    err = _ulps(sinh(x), x)
    assert err.max() <= 3.0
    assert err.mean() < 0.5  # the C library's own mean error on these is about 0.25 ulp


def test_the_laws_sinh_is_odd_keeps_signed_zeros_and_nan_and_saturates_past_its_cap() -> None:
    x = np.random.default_rng(1).uniform(0.0, 50.0, 10_000)
    assert np.array_equal(sinh(-x), -sinh(x))
    assert np.signbit(sinh(-0.0)) and sinh(0.0) == 0.0 and not np.signbit(sinh(0.0))
    assert np.isnan(sinh(np.nan))
    cap = sinh(SINH_CAP_X)
    assert np.isfinite(cap) and cap > 1e307
    assert sinh(np.inf) == cap and sinh(-np.inf) == -cap and sinh(1e6) == cap
    assert sinh(1e-320) == 1e-320  # subnormal: exact


def test_the_laws_sinh_gives_the_same_bits_on_scalars_and_arrays() -> None:
    rng = np.random.default_rng(2)
    x = np.concatenate([
        rng.uniform(-30.0, 30.0, 3000),
        np.copysign(10.0 ** rng.uniform(-320.0, 3.0, 3000), rng.uniform(-1, 1, 3000)),
        np.arange(-1100, 1100) * np.log(2.0) / 2.0,
        [0.0, -0.0, np.nan, np.inf, -np.inf, SINH_CAP_X, -SINH_CAP_X, np.nextafter(SINH_CAP_X, np.inf), 5e-324],
    ])  # fmt: skip
    floats = np.array([sinh(float(v)) for v in x])  # Python floats: the plain-Python path
    assert all(type(sinh(float(v))) is float for v in x[:10])
    assert floats.tobytes() == sinh(x).tobytes()
    d = np.random.default_rng(3).uniform(0.2, 3.0, (7, 9))
    assert np.array_equal(pair_sinh(d, 0.1123, 0.2), sinh((d - 0.2) / 0.1123))


def test_one_agents_law_on_python_floats_is_the_array_law_to_the_last_bit() -> None:
    rng = np.random.default_rng(4)
    for _ in range(2000):
        n, m = int(rng.integers(1, 13)), int(rng.integers(0, 9))
        lv = rng.normal(0.0, 1.0, (n, 2)) * rng.choice([1e-3, 1.0, 30.0])
        k, alpha = rng.uniform(0.05, 1.0, n), rng.uniform(0.1, 2.0, n)
        tj, tk = rng.integers(0, n, m), rng.integers(0, n, m)
        gain, area = rng.uniform(0.0, 5.0, m), rng.normal(0.0, 1.0, m)
        with np.errstate(over="ignore"):  # far pairs: sinh^2 overflows to inf either way (a zero term)
            want = agent_velocity(lv, k, alpha, 0.1, lv[tj], lv[tk], gain, area)
        got = agent_velocity_floats(
            [(x, y) for x, y in lv.tolist()], k.tolist(), alpha.tolist(), 0.1, tj.tolist(), tk.tolist(),
            gain.tolist(), area.tolist(),
        )  # fmt: skip
        assert np.array(got).tobytes() == want.tobytes(), (n, m)


@pytest.mark.parametrize(
    ("k", "distance"),
    [
        (0.8517, 1.0000),
        (2.2881, 1.4142),
        (0.852, 1.0001),
        (0.1123, 0.4472),
        (0.1493, 0.4999),
        (0.4858, 0.8062),
        (0.4764, 0.8000),
        (0.08322, 0.4000),
        (0.0832, 0.3999),
        (0.2027, 0.5656),
    ],
)
def test_k_encodes_the_tables_distances(k: float, distance: float) -> None:
    np.testing.assert_allclose(distance_from_k(k, 0.2), distance, atol=5e-5)
    np.testing.assert_allclose(k_from_distance(distance_from_k(k, 0.2), 0.2), k, rtol=1e-9)


def test_pair_term_vanishes_at_the_desired_distance_and_repels_inside_it() -> None:
    d = distance_from_k(0.8517, 0.2)
    for r, sign in ((d, 0.0), (0.5 * (d + 0.2), -1.0), (1.5 * d, 1.0)):
        u = pair_term(np.array([[r, 0.0]]), np.array([0.8517]), 0.2, np.array([0.7]))[0]
        if sign == 0.0:
            np.testing.assert_allclose(u, 0.0, atol=1e-9)
        else:
            assert np.sign(-u[0]) == sign


@pytest.mark.parametrize("name", PAPER)
def test_field_is_the_negative_gradient_of_phi(name: str) -> None:
    f = load_formation(CONFIGS / f"{name}.yaml")
    g = f.law_graph()
    rng = np.random.default_rng(1)
    p = f.targets * 1.3 + rng.normal(scale=0.03, size=f.targets.shape)
    u = fleet_field(p, plan(g))
    h = 1e-6
    grad = np.zeros_like(p)
    for i in range(p.shape[0]):
        for c in range(2):
            e = np.zeros_like(p)
            e[i, c] = h
            grad[i, c] = (potential(p + e, g) - potential(p - e, g)) / (2 * h)
    np.testing.assert_allclose(u, -grad, rtol=1e-6, atol=1e-7)
    u_edges = fleet_field(p, plan(g, use_area=False))
    assert not np.allclose(u, u_edges)


def test_one_agent_from_relative_vectors_equals_the_fleet_field() -> None:
    f = load_formation(CONFIGS / "hexagon.yaml")
    p = f.targets + np.random.default_rng(2).normal(scale=0.05, size=f.targets.shape)
    u_fleet = fleet_field(p, plan(f.law_graph()))
    edge_index = {frozenset(e): n for n, e in enumerate(f.edges.tolist())}
    for i in range(f.n_agents):
        nb = f.neighbours(i)
        idx = [edge_index[frozenset((i, j))] for j in nb]
        l_nbr = p[i] - p[nb]
        rows = []
        for t, (a, b, c) in enumerate(f.triplets.tolist()):
            for x, y, z in ((a, b, c), (b, c, a), (c, a, b)):
                if x == i:
                    rows.append((y, z, t))
        l_ij = np.array([p[i] - p[y] for y, _, _ in rows])
        l_ik = np.array([p[i] - p[z] for _, z, _ in rows])
        tri = [t for _, _, t in rows]
        u = agent_velocity(
            l_nbr, f.edge_k[idx], f.edge_alpha[idx], f.delta, l_ij, l_ik, f.tri_gain[tri], f.tri_area[tri]
        )
        np.testing.assert_allclose(u, u_fleet[i], rtol=1e-12, atol=1e-14)


def test_field_is_rotation_equivariant_and_translation_invariant() -> None:
    f = load_formation(CONFIGS / "rectangle.yaml")
    fp = plan(f.law_graph())
    p = f.targets * 1.2 + np.random.default_rng(3).normal(scale=0.04, size=f.targets.shape)
    th = 0.7
    r = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    np.testing.assert_allclose(fleet_field(p @ r.T + [3.0, -2.0], fp), fleet_field(p, fp) @ r.T, atol=1e-12)


def test_batches_of_fleets_match_fleet_by_fleet() -> None:
    f = load_formation(CONFIGS / "square.yaml")
    fp = plan(f.law_graph())
    batch = f.targets + np.random.default_rng(4).normal(scale=0.05, size=(7, 3, *f.targets.shape))
    out = fleet_field(batch, fp)
    assert out.shape == batch.shape
    np.testing.assert_allclose(out[5, 2], fleet_field(batch[5, 2], fp), rtol=1e-13)


def test_the_targets_are_an_equilibrium() -> None:
    for name in PAPER:
        f = load_formation(CONFIGS / f"{name}.yaml")
        np.testing.assert_allclose(fleet_field(f.targets, plan(f.law_graph())), 0.0, atol=2e-3)
