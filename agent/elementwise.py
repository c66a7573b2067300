"""The few numpy functions the law, the kinematics and the safety filter need, for Python floats and arrays alike.

numpy costs about a microsecond a call whatever its input, and one robot's law and filter are a few dozen calls
on a handful of numbers, so on Python floats these take plain Python (``math`` and comparisons, the same IEEE
results) and on anything else numpy's function. The batch kernels compile the elementwise functions that use them
with numpy's form (:mod:`simfleet.batch.kernels.layout` registers it with numba, which cannot branch on a type:
import that module before compiling a function that calls these), so their code is what it would be with numpy's
calls written out.
"""

from __future__ import annotations

import math

import numpy as np

from agent.types import FloatArray

Real = FloatArray | float
"""A Python float, a numpy scalar or an array."""


def sqrt(v: Real) -> Real:
    """``sqrt(v)`` (NaN below 0), correctly rounded either way."""
    if type(v) is float:
        return math.sqrt(v) if v >= 0.0 else math.nan
    return np.sqrt(v)


def fabs(x: Real) -> Real:
    """``|x|``."""
    if type(x) is float:
        return abs(x)
    return np.abs(x)


def minimum(a: Real, b: Real) -> Real:
    """The smaller of ``a`` and ``b``, NaN if either is (numpy's ``minimum``)."""
    if type(a) is float and type(b) is float:
        return a if a <= b or a != a else b
    return np.minimum(a, b)


def maximum(a: Real, b: Real) -> Real:
    """The larger of ``a`` and ``b``, NaN if either is (numpy's ``maximum``)."""
    if type(a) is float and type(b) is float:
        return a if a >= b or a != a else b
    return np.maximum(a, b)


def fmax(a: Real, b: Real) -> Real:
    """The larger of ``a`` and ``b``, the other if one is NaN (numpy's ``fmax``)."""
    if type(a) is float and type(b) is float:
        if a != a:
            return b
        return a if a >= b or b != b else b
    return np.fmax(a, b)


def floor(x: Real) -> Real:
    """The largest whole number ``<= x``, as a float (NaN, infinities and -0 as they are)."""
    if type(x) is float:
        return math.copysign(float(math.floor(x)), x) if math.isfinite(x) else x
    return np.floor(x)


def copysign(y: Real, x: Real) -> Real:
    """``|y|`` with the sign of ``x``."""
    if type(y) is float and type(x) is float:
        return math.copysign(y, x)
    return np.copysign(y, x)
