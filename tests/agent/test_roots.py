"""Brent's method against SciPy's: the same float for the same function, bracket and tolerances."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq as scipy_brentq

from agent.law import _pair_min_residual, distance_from_k, k_from_distance
from agent.roots import RootError, brentq


def test_the_law_s_roots_equal_scipy_s_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    for k, delta in zip(rng.uniform(0.005, 2.0, 300), rng.uniform(0.05, 0.5, 300), strict=True):
        k, delta = float(k), float(delta)
        lo, hi = delta * (1.0 + 1e-12) + 1e-15, delta + max(k, 1e-3)
        while _pair_min_residual(hi, k, delta) < 0.0:
            hi = delta + 2.0 * (hi - delta)
        want = scipy_brentq(_pair_min_residual, lo, hi, args=(k, delta), xtol=1e-14, rtol=1e-13)
        assert distance_from_k(k, delta) == want
        d = want
        assert math.isclose(k_from_distance(d, delta), k, rel_tol=1e-9)


@pytest.mark.parametrize(
    ("f", "a", "b"),
    [
        (lambda x: x**3 - 2.0 * x - 5.0, 2.0, 3.0),
        (lambda x: math.cos(x) - x, 0.0, 1.0),
        (lambda x: math.exp(x) - 10.0, -5.0, 5.0),
        (lambda x: math.tanh(50.0 * (x - 0.3)), 0.0, 1.0),  # a step: mostly bisection
        (lambda x: x, -1.0, 0.0),  # a root at an end
    ],
)
def test_other_functions_equal_scipy_s_bit_for_bit(f, a: float, b: float) -> None:  # type: ignore[no-untyped-def]
    for xtol, rtol in ((1e-12, 4 * np.finfo(float).eps), (1e-6, 1e-10)):
        assert brentq(f, a, b, xtol, rtol) == scipy_brentq(f, a, b, xtol=xtol, rtol=rtol)


def test_a_bracket_without_a_sign_change_is_refused() -> None:
    with pytest.raises(RootError, match="same sign"):
        brentq(lambda x: x * x + 1.0, -1.0, 1.0, 1e-12, 1e-12)
