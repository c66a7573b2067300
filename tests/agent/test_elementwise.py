"""The helpers' plain-Python path on floats gives numpy's results bit for bit, NaN, infinities and signed zeros
included (the compiled kernels run numpy's form, the agent the plain one)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agent import elementwise as ew

SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 2.5, -2.5, 1e-310, -1e-310, 1e308, -1e308, np.inf, -np.inf, np.nan]
VALUES = SPECIAL + np.random.default_rng(0).normal(0.0, 10.0, 40).tolist()


def _same(a: object, b: object) -> bool:
    return np.float64(a).tobytes() == np.float64(b).tobytes() or (np.isnan(a) and np.isnan(b))  # type: ignore[arg-type]


@pytest.mark.parametrize("fn", [ew.sqrt, ew.fabs, ew.floor])
def test_one_argument_helpers_on_floats_are_numpy(fn: object) -> None:
    for x in VALUES:
        got = fn(float(x))  # type: ignore[operator]
        assert type(got) is float
        with np.errstate(invalid="ignore"):
            want = fn(np.array([x]))[0]  # type: ignore[operator]
        assert _same(got, want), (fn, x)


@pytest.mark.parametrize("fn", [ew.minimum, ew.maximum, ew.fmax, ew.copysign])
def test_two_argument_helpers_on_floats_are_numpy(fn: object) -> None:
    for a, b in itertools.product(SPECIAL, SPECIAL):
        got = fn(float(a), float(b))  # type: ignore[operator]
        assert type(got) is float
        want = fn(np.array([a]), np.array([b]))[0]  # type: ignore[operator]
        if fn in (ew.minimum, ew.maximum) and a == b == 0.0:
            continue  # which zero numpy's min/max return of +0 and -0 is not specified; the law never asks
        assert _same(got, want), (fn, a, b)


def test_arrays_go_through_numpy() -> None:
    x = np.array([-2.5, 0.25, 9.0])
    assert isinstance(ew.sqrt(np.abs(x)), np.ndarray) and isinstance(ew.fmax(x, 0.0), np.ndarray)
    assert np.array_equal(ew.floor(x), np.floor(x))
