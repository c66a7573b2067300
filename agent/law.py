"""The control law of Hernandez-Venegas et al. (Algorithms 2025, 18(1), 45), eq. 5-16.

Everything here is pure numpy over arrays of *relative* vectors ``l_ij = p_i - p_j`` and has no I/O.
One agent, a whole fleet and a batch of fleets all go through the same two primitives,
:func:`pair_term` and :func:`area_term`; :func:`fleet_field` only gathers the relative vectors each
agent would measure and sums the primitives per agent, exactly as an agent does alone. Their formulas
live in the elementwise functions :func:`pair_distance`, :func:`pair_sinh`, :func:`pair_coefficient_from_sinh`,
:func:`signed_area_xy` and :func:`area_coefficient`, which take scalars or arrays alike, so the compiled batch
kernels (``simfleet.batch.kernels.field``) compile these very functions instead of restating them.

Units: positions in metres, velocities in m/s (the law is a velocity field), ``delta`` and ``k`` in m,
areas in m^2.

Note on eq. 15: the extracted text shows ``U_Ci = -sum K (Z - Z*) S l_jk`` without the factor 1/2
that the appendix carries. This module uses the exact gradient ``dZ_ijk/dp_i = 1/2 S l_jk`` so that
the field is precisely ``-grad Phi`` (checked by finite differences in the tests).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from agent import elementwise as ew
from agent.roots import brentq
from agent.types import FloatArray, IntArray

SINH_CAP_X = 709.0
"""Largest ``|x|`` :func:`pair_sinh` evaluates; beyond it returns ``sinh(709) ~ 4.1e307`` with the sign of ``x``.
The law only uses ``1 / sinh^2``, which is 0 from ``|x| ~ 355`` on either way."""
_LN2_HI = 6.93147180369123816490e-01
"""ln 2 in two parts (fdlibm's): the first has 32 significant bits, so ``n * _LN2_HI`` is exact for the ``n`` here."""
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00
_POW2 = np.ldexp(1.0, np.arange(1024))
"""``2**n`` for ``n = 0 .. 1023``."""
_EXPM1_TAYLOR = tuple(1.0 / math.factorial(m) for m in range(13, 1, -1))
"""``1/13!, 1/12!, ..., 1/2!``: the Taylor coefficients of ``expm1`` on ``|r| <= ln2 / 2`` (the next term is below
half an ulp)."""


def _pow2(n: FloatArray | float) -> FloatArray | float:
    """``2**n`` (exact) for whole ``n`` in ``0 .. 1023`` (a table; compiled kernels get its numpy form)."""
    if type(n) is float:
        return math.ldexp(1.0, int(n))
    out: FloatArray = _POW2[np.int64(n)]
    return out


def pair_sinh(dist: FloatArray | float, k: FloatArray | float, delta: float) -> FloatArray:
    """``sinh(x)``, ``x = (|l| - delta) / k``: the one transcendental of the pair term, in plain arithmetic within a
    few ulp; elementwise, on scalars and arrays alike (on Python floats in plain Python, a few microseconds: what an
    agent with a handful of neighbours runs, see :func:`agent_velocity_floats`).

    The C library's ``sinh`` (numpy's, and numba's compilation of it) is a call per element that no compiler
    vectorises, and on some CPUs numpy swaps in another library for it. This one is the same few dozen additions
    and multiplications everywhere, so it gives the same bits in numpy and in the compiled kernels on every machine,
    and they run it four to a SIMD register. With ``a = |x| = n ln2 + r``: ``t = expm1(a) = 2^n expm1(r) + (2^n - 1)``
    (``expm1(r)`` by Taylor, ``2^n`` from a table), then ``sinh(a) = (t + t / (t + 1)) / 2``, a sum of two positive
    terms (no cancellation for small ``a``). NaN stays NaN; ``|x|`` above :data:`SINH_CAP_X` counts as that.
    """
    x = (dist - delta) / k
    a = ew.minimum(ew.fabs(x), SINH_CAP_X)
    n = ew.fmax(ew.floor(a * _INV_LN2 + 0.5), 0.0)
    r = (a - n * _LN2_HI) - n * _LN2_LO
    q: FloatArray | float = _EXPM1_TAYLOR[0]
    for c in _EXPM1_TAYLOR[1:]:
        q = c + r * q
    em = r + r * (r * q)
    p = _pow2(n)
    t = p * em + (p - 1.0)
    out: FloatArray = ew.copysign(0.5 * (t + t / (t + 1.0)), x)  # type: ignore[assignment]
    return out


def sinh(x: FloatArray | float) -> FloatArray:
    """``sinh(x)`` as the law computes it (:func:`pair_sinh`, whose ``(x - 0) / 1`` is ``x`` exactly)."""
    return pair_sinh(x, 1.0, 0.0)


def pair_coefficient_from_sinh(s: FloatArray, dist: FloatArray, k: FloatArray, alpha: FloatArray) -> FloatArray:
    """:func:`pair_coefficient` given ``s = pair_sinh(dist, k, delta)``; elementwise."""
    return alpha * (1.0 - 1.0 / (s * s * k * dist))


def pair_coefficient(dist: FloatArray, k: FloatArray, delta: float, alpha: FloatArray) -> FloatArray:
    """Scalar weight ``w`` of the vertex-tension term, so that its velocity is ``-w * l_ij``.

    ``w = alpha (1 - csch^2((|l| - delta)/k) / (k |l|))`` (eq. 14). Negative below the desired
    distance (repulsion), positive above it (attraction). Elementwise; valid for ``|l| > delta``.
    """
    return pair_coefficient_from_sinh(pair_sinh(dist, k, delta), dist, k, alpha)


def pair_stiffness(s: FloatArray, w: FloatArray, k: FloatArray, alpha: FloatArray) -> FloatArray:
    """Bound (1/s) on the pair term's Jacobian: ``|alpha (1 + 2 cosh x / (k^2 sinh^3 x))| + |w|``; elementwise.

    Along the edge the pair potential's second derivative, across it the coefficient ``w``; ``s`` is
    :func:`pair_sinh` and ``w`` :func:`pair_coefficient`. Integrators bound their steps with it
    (``h * lambda`` inside their stability interval) because the term is stiff near ``delta``.
    """
    return np.abs(alpha * (1.0 + 2.0 * np.sqrt(1.0 + s * s) / (s * s * s * k * k))) + np.abs(w)


def area_stiffness(ljk_x: FloatArray, ljk_y: FloatArray, gain: FloatArray) -> FloatArray:
    """Bound (1/s) on one triplet rotation's Jacobian seen from i: ``K |l_jk|^2 / 4``; elementwise."""
    return 0.25 * gain * (ljk_x * ljk_x + ljk_y * ljk_y)


def pair_distance(x: FloatArray, y: FloatArray) -> FloatArray:
    """Length ``|l|`` (m) of relative vectors given by their components; elementwise.

    ``sqrt(x^2 + y^2)`` rather than ``hypot``: equal to within an ulp at any distance a fleet sees,
    and it compiles to a vector instruction in the batch kernels.
    """
    return ew.sqrt(x * x + y * y)  # type: ignore[return-value]


def pair_term(l_ij: FloatArray, k: FloatArray, delta: float, alpha: FloatArray) -> FloatArray:
    """Velocity contribution ``-dV_i/dp_i`` of neighbours at relative vectors ``l_ij`` (shape (..., 2))."""
    dist = pair_distance(l_ij[..., 0], l_ij[..., 1])
    return -pair_coefficient(dist, k, delta, alpha)[..., None] * l_ij


def signed_area_xy(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    """``1/2 a^T S b`` from the components of ``a = l_ij`` and ``b = l_ik``; elementwise (scalars too)."""
    return 0.5 * (ax * by - ay * bx)


def signed_area(l_ij: FloatArray, l_ik: FloatArray) -> FloatArray:
    """Signed area ``Z_ijk = 1/2 l_ij^T S l_ik`` (eq. 16); positive when i, j, k run anticlockwise."""
    return signed_area_xy(l_ij[..., 0], l_ij[..., 1], l_ik[..., 0], l_ik[..., 1])


def area_coefficient(z: FloatArray, gain: FloatArray, z_star: FloatArray) -> FloatArray:
    """Scalar weight ``c = K (Z - Z*) / 2`` of the triplet term, whose velocity is ``-c * S l_jk``; elementwise."""
    return 0.5 * gain * (z - z_star)


def area_term(l_ij: FloatArray, l_ik: FloatArray, gain: FloatArray, z_star: FloatArray) -> FloatArray:
    """Velocity contribution ``-dV_Ci/dp_i`` of triplets (i, j, k) seen from i (eq. 15, exact gradient).

    ``-K (Z - Z*) 1/2 S l_jk`` with ``l_jk = l_ik - l_ij`` and ``S v = (v_y, -v_x)``.
    """
    coef = area_coefficient(signed_area(l_ij, l_ik), gain, z_star)
    l_jk = l_ik - l_ij
    s_ljk = np.stack((l_jk[..., 1], -l_jk[..., 0]), axis=-1)
    out: FloatArray = -coef[..., None] * s_ljk
    return out


def agent_velocity(
    l_nbr: FloatArray,
    k: FloatArray,
    alpha: FloatArray,
    delta: float,
    l_ij: FloatArray,
    l_ik: FloatArray,
    gain: FloatArray,
    z_star: FloatArray,
) -> FloatArray:
    """``pdot_i = U_Ni + U_Ci`` (eq. 13) for one agent, from what it measures.

    ``l_nbr`` (n, 2): ``p_i - p_j`` for each neighbour; ``l_ij``, ``l_ik`` (m, 2): the two relative
    vectors of each triplet in ``C_i``. Works in any frame (the field is rotation-equivariant).
    Returns the control point's desired velocity (2,) in m/s, in the frame of the inputs.
    """
    u: FloatArray = pair_term(l_nbr, k, delta, alpha).sum(axis=-2)
    if l_ij.shape[-2]:
        u = u + area_term(l_ij, l_ik, gain, z_star).sum(axis=-2)
    return u


_pair_distance_f = cast(Callable[[float, float], float], pair_distance)
_pair_coefficient_f = cast(Callable[[float, float, float, float], float], pair_coefficient)
_signed_area_f = cast(Callable[[float, float, float, float], float], signed_area_xy)
_area_coefficient_f = cast(Callable[[float, float, float], float], area_coefficient)


def agent_velocity_floats(
    l_nbr: Sequence[tuple[float, float]],
    k: Sequence[float],
    alpha: Sequence[float],
    delta: float,
    tri_j: Sequence[int],
    tri_k: Sequence[int],
    gain: Sequence[float],
    z_star: Sequence[float],
) -> tuple[float, float]:
    """:func:`agent_velocity` on Python floats, bit for bit: what an agent with a handful of neighbours runs.

    numpy costs about a microsecond a call whatever the array's size, and the law is some eighty calls, so for a
    few neighbours plain Python over the same elementwise functions (:func:`pair_sinh` and the rest) is several
    times faster. ``l_nbr``: ``p_i - p_j`` per neighbour; triplet ``m`` is seen through neighbours ``tri_j[m]`` and
    ``tri_k[m]`` (indices into ``l_nbr``). The sums run in :func:`agent_velocity`'s order (row by row, the pair
    terms' total plus the triplet terms'), so the result is the same to the last bit (tested).
    """
    ux = uy = 0.0
    for m, (lx, ly) in enumerate(l_nbr):
        w = _pair_coefficient_f(_pair_distance_f(lx, ly), k[m], delta, alpha[m])
        ux += -w * lx
        uy += -w * ly
    if tri_j:
        ax = ay = 0.0
        for m, (j, kk) in enumerate(zip(tri_j, tri_k, strict=True)):
            (ijx, ijy), (ikx, iky) = l_nbr[j], l_nbr[kk]
            c = _area_coefficient_f(_signed_area_f(ijx, ijy, ikx, iky), gain[m], z_star[m])
            ax += -c * (iky - ijy)
            ay += -c * -(ikx - ijx)
        ux, uy = ux + ax, uy + ay
    return ux, uy


@dataclass(frozen=True)
class LawGraph:
    """The law's parameters as flat arrays, built once from a formation.

    ``pair_src``/``pair_dst`` list each edge in both directions (an agent's view of each neighbour);
    ``tri_i, tri_j, tri_k`` list each triplet in its three cyclic rotations (each vertex's view).
    """

    n_agents: int
    delta: float
    edges: IntArray
    edge_k: FloatArray
    edge_alpha: FloatArray
    triplets: IntArray
    tri_gain: FloatArray
    tri_area: FloatArray

    @property
    def pair_src(self) -> IntArray:
        return np.concatenate((self.edges[:, 0], self.edges[:, 1]))

    @property
    def pair_dst(self) -> IntArray:
        return np.concatenate((self.edges[:, 1], self.edges[:, 0]))

    def rotations(self) -> tuple[IntArray, IntArray, IntArray]:
        t = self.triplets
        return (
            np.concatenate((t[:, 0], t[:, 1], t[:, 2])),
            np.concatenate((t[:, 1], t[:, 2], t[:, 0])),
            np.concatenate((t[:, 2], t[:, 0], t[:, 1])),
        )


@dataclass(frozen=True)
class FieldPlan:
    """Precomputed gather/scatter arrays for :func:`fleet_field` (build with :func:`plan`)."""

    graph: LawGraph
    pair_src: IntArray
    pair_dst: IntArray
    pair_k: FloatArray
    pair_alpha: FloatArray
    rot_i: IntArray
    rot_j: IntArray
    rot_k: IntArray
    rot_gain: FloatArray
    rot_area: FloatArray
    pair_scatter: FloatArray
    rot_scatter: FloatArray
    use_area: bool


def plan(graph: LawGraph, *, use_area: bool = True) -> FieldPlan:
    """Precompute what :func:`fleet_field` needs; ``use_area=False`` drops the triplet terms (baseline)."""
    n = graph.n_agents
    src, dst = graph.pair_src, graph.pair_dst
    ri, rj, rk = graph.rotations()
    pair_scatter = np.zeros((n, src.size))
    pair_scatter[src, np.arange(src.size)] = 1.0
    rot_scatter = np.zeros((n, ri.size))
    rot_scatter[ri, np.arange(ri.size)] = 1.0
    return FieldPlan(
        graph=graph,
        pair_src=src,
        pair_dst=dst,
        pair_k=np.concatenate((graph.edge_k, graph.edge_k)),
        pair_alpha=np.concatenate((graph.edge_alpha, graph.edge_alpha)),
        rot_i=ri,
        rot_j=rj,
        rot_k=rk,
        rot_gain=np.tile(graph.tri_gain, 3),
        rot_area=np.tile(graph.tri_area, 3),
        pair_scatter=pair_scatter,
        rot_scatter=rot_scatter,
        use_area=use_area,
    )


def fleet_field(p: FloatArray, fp: FieldPlan) -> FloatArray:
    """Every agent's ``pdot_i`` for positions ``p`` of shape (..., N, 2) (any leading batch shape).

    Each agent's value is :func:`pair_term` and :func:`area_term` on the relative vectors it would
    measure, summed per agent: the same computation an agent process does alone.
    """
    l_pair = p[..., fp.pair_src, :] - p[..., fp.pair_dst, :]
    u = fp.pair_scatter @ pair_term(l_pair, fp.pair_k, fp.graph.delta, fp.pair_alpha)
    if fp.use_area and fp.rot_i.size:
        pi = p[..., fp.rot_i, :]
        l_ij = pi - p[..., fp.rot_j, :]
        l_ik = pi - p[..., fp.rot_k, :]
        u = u + fp.rot_scatter @ area_term(l_ij, l_ik, fp.rot_gain, fp.rot_area)
    return u


def edge_lengths(p: FloatArray, graph: LawGraph) -> FloatArray:
    """Lengths |l_ij| of every edge, shape (..., M)."""
    d = p[..., graph.edges[:, 0], :] - p[..., graph.edges[:, 1], :]
    return np.hypot(d[..., 0], d[..., 1])


def potential(p: FloatArray, graph: LawGraph, *, use_area: bool = True) -> FloatArray:
    """Phi: each edge's ``alpha [coth((|l|-delta)/k) + |l|^2/2]`` and each triplet's ``K/2 (Z-Z*)^2``, once.

    The constant ``V^min`` offsets are omitted (they do not enter the gradient). Shape (...,).
    """
    d = edge_lengths(p, graph)
    phi = (graph.edge_alpha * (1.0 / np.tanh((d - graph.delta) / graph.edge_k) + 0.5 * d * d)).sum(-1)
    if use_area and graph.triplets.size:
        t = graph.triplets
        pi = p[..., t[:, 0], :]
        z = signed_area(pi - p[..., t[:, 1], :], pi - p[..., t[:, 2], :])
        phi = phi + (0.5 * graph.tri_gain * (z - graph.tri_area) ** 2).sum(-1)
    return np.asarray(phi)


def min_edge_gap(p: FloatArray, graph: LawGraph) -> FloatArray:
    """Smallest ``|l_ij| - delta`` over edges, shape (...,): positive inside the law's domain."""
    return np.asarray(edge_lengths(p, graph).min(axis=-1) - graph.delta)


SINH_OVERFLOW_X = 350.0
"""Above this argument ``sinh(x)**2`` overflows float64 (``sinh(355) ~ 1e154``); the residual is then infinite."""


def _pair_min_residual(dist: float, k: float, delta: float) -> float:
    """Zero at the pair term's minimum: ``k |l| sinh^2((|l|-delta)/k) - 1``."""
    x = (dist - delta) / k
    if x > SINH_OVERFLOW_X:
        return float("inf")
    return float(k * dist * sinh(x) ** 2 - 1.0)


def distance_from_k(k: float, delta: float) -> float:
    """Desired distance (m) encoded by ``k``: where ``|l| = csch^2((|l|-delta)/k) / k``."""
    if not k > 0.0:
        raise ValueError(f"k must be positive, got {k}")
    lo, hi = delta * (1.0 + 1e-12) + 1e-15, delta + max(k, 1e-3)
    while _pair_min_residual(hi, k, delta) < 0.0:
        hi = delta + 2.0 * (hi - delta)
    return brentq(lambda x: _pair_min_residual(x, k, delta), lo, hi, xtol=1e-14, rtol=1e-13)


def k_from_distance(dist: float, delta: float) -> float:
    """The ``k`` whose pair term is minimal at ``dist`` (m); ``dist`` must exceed ``delta``."""
    if not dist > delta:
        raise ValueError(f"distance {dist} must exceed delta {delta}")

    def f(log_k: float) -> float:
        return _pair_min_residual(dist, float(np.exp(log_k)), delta)

    lo, hi = np.log(1e-6), np.log(1.0)
    while f(hi) > 0.0:
        hi += 2.0
    while f(lo) < 0.0:
        lo -= 2.0
    return float(np.exp(brentq(f, float(lo), float(hi), xtol=1e-15, rtol=1e-14)))
