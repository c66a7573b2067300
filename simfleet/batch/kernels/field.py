"""Compiled kernels of the batch simulator (numba): the law gathered over many fleets at once.

The law is not restated here. numba compiles ``agent.law``'s own elementwise functions (``pair_distance``,
``pair_coefficient_from_sinh``, ``pair_stiffness``, ``signed_area_xy``, ``area_coefficient``,
``area_stiffness``) and ``agent.kinematics``' (``control_point_xy``, ``body_velocity``); the one
transcendental, :func:`agent.law.pair_sinh`, is called by the driver as the numpy function it is, on a
whole round's distances at once (numpy evaluates it with SIMD; a compiled scalar ``sinh`` costs about ten
times more). These kernels only gather relative vectors and sum the terms per agent, as
:func:`agent.law.fleet_field` does.

Layout: trials are cut into blocks of ``B`` lanes; per-agent values live in ``st[block, field, agent, lane]``
and per-trial ones in ``sc[block, scalar, lane]``, so the innermost loops run over trials and vectorise. A
*round* evaluates the field at every active trial's current state: :func:`distances`, then ``pair_sinh``
(numpy), then :func:`field_block`; :mod:`simfleet.batch.kernels.step` then moves each trial's integrator on.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numba as nb
import numpy as np

from agent import kinematics, law

# per-agent fields of st[block, field, agent, lane]: pose, substep start, pose rate, rate at the substep start,
# control point, field, Jacobian bound, heading cosine and sine
X, Y, TH, XO, YO, THO, DX, DY, DTH, DXO, DYO, DTHO, PX, PY, UX, UY, LAM, COS, SIN = range(19)
N_FIELDS = 19
POSE_FIELDS = (X, Y, TH)
# per-trial scalars of sc[block, scalar, lane]
H, REM, STATUS, SUBSTEPS, MODE, DONE, MIND2, SPEED, GAP, TGAP, LAMMAX, WABS, FINITE, ACT, STEP, LEFT, NSUB = range(17)
N_SCALARS = 17

_jit = nb.njit(cache=True, nogil=True, error_model="numpy")
_inline = nb.njit(cache=True, inline="always", error_model="numpy")

pair_distance = _inline(law.pair_distance)
pair_coefficient_from_sinh = _inline(law.pair_coefficient_from_sinh)
pair_stiffness = _inline(law.pair_stiffness)
signed_area_xy = _inline(law.signed_area_xy)
area_coefficient = _inline(law.area_coefficient)
area_stiffness = _inline(law.area_stiffness)
control_point_xy = _inline(kinematics.control_point_xy)
body_velocity = _inline(kinematics.body_velocity)


def _purge_stale_cache() -> None:
    """Drop the kernels' compiled cache when ``agent/law.py`` or ``agent/kinematics.py`` changed.

    numba checks only a cached function's own source file, while these kernels inline the law's functions.
    """
    stamp = hashlib.sha256(b"".join(Path(str(m.__file__)).read_bytes() for m in (law, kinematics))).hexdigest()
    cache_dir = getattr(getattr(_points, "_cache", None), "_cache_path", None)
    if cache_dir is None:
        return
    folder = Path(cache_dir)
    marker = folder / "kernels.law-stamp"
    try:
        if marker.read_text() == stamp:
            return
    except OSError:
        pass
    for f in (*folder.glob("kernels*.nbi"), *folder.glob("kernels*.nbc")):
        f.unlink(missing_ok=True)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        marker.write_text(stamp)
    except OSError:
        pass


@_jit
def _points(st, b, unicycle, L):  # type: ignore[no-untyped-def]
    """Control points (and heading cosines/sines) of block ``b`` from its poses."""
    n, lanes = st.shape[2], st.shape[3]
    for i in range(n):
        if unicycle:
            for t in range(lanes):
                c = math.cos(st[b, TH, i, t])
                s = math.sin(st[b, TH, i, t])
                st[b, COS, i, t] = c
                st[b, SIN, i, t] = s
                px, py = control_point_xy(st[b, X, i, t], st[b, Y, i, t], c, s, L)  # type: ignore[arg-type]
                st[b, PX, i, t] = px
                st[b, PY, i, t] = py
        else:
            for t in range(lanes):
                st[b, PX, i, t] = st[b, X, i, t]
                st[b, PY, i, t] = st[b, Y, i, t]


@_jit
def distances(st, sc, q, blocks, e0, e1, delta, measured, unicycle, L, dist):  # type: ignore[no-untyped-def]
    """Phase 1 of a round: control points, each view's distance ``dist[j, view, lane]`` (m), the gap to delta.

    A view is one agent's measurement of one neighbour: one per edge when positions are exact (both ends see
    the same distance), two per edge (``2e``: a sees b, ``2e+1``: b sees a) when ``measured``.
    """
    for j in range(blocks.shape[0]):
        b = blocks[j]
        _points(st, b, unicycle, L)
        lanes = st.shape[3]
        for t in range(lanes):
            sc[b, GAP, t] = np.inf
            sc[b, TGAP, t] = np.inf
        for e in range(e0.shape[0]):
            a = e0[e]
            c = e1[e]
            if measured:
                for t in range(lanes):
                    ax = st[b, PX, a, t]
                    ay = st[b, PY, a, t]
                    cx = st[b, PX, c, t]
                    cy = st[b, PY, c, t]
                    dist[j, 2 * e, t] = pair_distance(ax - q[b, a, c, 0, t], ay - q[b, a, c, 1, t])
                    dist[j, 2 * e + 1, t] = pair_distance(cx - q[b, c, a, 0, t], cy - q[b, c, a, 1, t])
            else:
                for t in range(lanes):
                    lx = st[b, PX, a, t] - st[b, PX, c, t]
                    ly = st[b, PY, a, t] - st[b, PY, c, t]
                    dist[j, e, t] = pair_distance(lx, ly)
        for v in range(dist.shape[1]):
            for t in range(lanes):
                sc[b, GAP, t] = min(sc[b, GAP, t], dist[j, v, t] - delta)
        if not measured:
            for t in range(lanes):
                sc[b, TGAP, t] = sc[b, GAP, t]


@_jit
def _pair_terms(st, b, j, dist, sh, e0, e1, ek, ea):  # type: ignore[no-untyped-def]
    """Exact positions: each edge's term on both ends and its Jacobian bound."""
    lanes = st.shape[3]
    for e in range(e0.shape[0]):
        a = e0[e]
        c = e1[e]
        k = ek[e]
        al = ea[e]
        for t in range(lanes):
            lx = st[b, PX, a, t] - st[b, PX, c, t]
            ly = st[b, PY, a, t] - st[b, PY, c, t]
            d = dist[j, e, t]
            s = sh[j, e, t]
            w = pair_coefficient_from_sinh(s, d, k, al)
            st[b, UX, a, t] -= w * lx
            st[b, UY, a, t] -= w * ly
            st[b, UX, c, t] += w * lx
            st[b, UY, c, t] += w * ly
            stiff = pair_stiffness(s, w, k, al)
            st[b, LAM, a, t] += stiff
            st[b, LAM, c, t] += stiff


@_jit
def _area_terms(st, b, t0, t1, t2, tg, tz):  # type: ignore[no-untyped-def]
    """Exact positions: each triplet's term on its three vertices (Z is the same from each)."""
    lanes = st.shape[3]
    for m in range(t0.shape[0]):
        i = t0[m]
        j = t1[m]
        k = t2[m]
        g = tg[m]
        zs = tz[m]
        for t in range(lanes):
            lijx = st[b, PX, i, t] - st[b, PX, j, t]
            lijy = st[b, PY, i, t] - st[b, PY, j, t]
            lkix = st[b, PX, k, t] - st[b, PX, i, t]
            lkiy = st[b, PY, k, t] - st[b, PY, i, t]
            ljkx = st[b, PX, j, t] - st[b, PX, k, t]
            ljky = st[b, PY, j, t] - st[b, PY, k, t]
            cf = area_coefficient(signed_area_xy(lijx, lijy, -lkix, -lkiy), g, zs)
            st[b, UX, i, t] -= cf * ljky
            st[b, UY, i, t] += cf * ljkx
            st[b, UX, j, t] -= cf * lkiy
            st[b, UY, j, t] += cf * lkix
            st[b, UX, k, t] -= cf * lijy
            st[b, UY, k, t] += cf * lijx
            st[b, LAM, i, t] += area_stiffness(ljkx, ljky, g)
            st[b, LAM, j, t] += area_stiffness(lkix, lkiy, g)
            st[b, LAM, k, t] += area_stiffness(lijx, lijy, g)


@_jit
def _view_term(st, q, b, j, v, a, c, t, dist, sh, k, al):  # type: ignore[no-untyped-def]
    """Measured positions: agent ``a``'s term for its measurement of ``c`` (view ``v``), in lane ``t``."""
    lx = st[b, PX, a, t] - q[b, a, c, 0, t]
    ly = st[b, PY, a, t] - q[b, a, c, 1, t]
    d = dist[j, v, t]
    s = sh[j, v, t]
    w = pair_coefficient_from_sinh(s, d, k, al)
    st[b, UX, a, t] -= w * lx
    st[b, UY, a, t] -= w * ly
    st[b, LAM, a, t] += pair_stiffness(s, w, k, al)


@_jit
def _rotation_term(st, q, b, x, y, z, t, g, zs):  # type: ignore[no-untyped-def]
    """Measured positions: agent ``x``'s term of triplet (x, y, z), gathered as :func:`agent.law.area_term` does."""
    lxyx = st[b, PX, x, t] - q[b, x, y, 0, t]
    lxyy = st[b, PY, x, t] - q[b, x, y, 1, t]
    lxzx = st[b, PX, x, t] - q[b, x, z, 0, t]
    lxzy = st[b, PY, x, t] - q[b, x, z, 1, t]
    cf = area_coefficient(signed_area_xy(lxyx, lxyy, lxzx, lxzy), g, zs)
    ljkx = lxzx - lxyx
    ljky = lxzy - lxyy
    st[b, UX, x, t] -= cf * ljky
    st[b, UY, x, t] += cf * ljkx
    st[b, LAM, x, t] += area_stiffness(ljkx, ljky, g)


@_jit
def _measured_terms(st, q, b, j, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, sc):  # type: ignore[no-untyped-def]  # fmt: skip
    """Measured positions: every agent's terms from its own measurements, and the true gap into ``sc[TGAP]``."""
    lanes = st.shape[3]
    for e in range(e0.shape[0]):
        a = e0[e]
        c = e1[e]
        for t in range(lanes):
            _view_term(st, q, b, j, 2 * e, a, c, t, dist, sh, ek[e], ea[e])
            _view_term(st, q, b, j, 2 * e + 1, c, a, t, dist, sh, ek[e], ea[e])
            d = pair_distance(st[b, PX, a, t] - st[b, PX, c, t], st[b, PY, a, t] - st[b, PY, c, t])
            sc[b, TGAP, t] = min(sc[b, TGAP, t], d - delta)
    if use_area:
        for m in range(t0.shape[0]):
            i = t0[m]
            jj = t1[m]
            k = t2[m]
            for t in range(lanes):
                _rotation_term(st, q, b, i, jj, k, t, tg[m], tz[m])
                _rotation_term(st, q, b, jj, k, i, t, tg[m], tz[m])
                _rotation_term(st, q, b, k, i, jj, t, tg[m], tz[m])


@_jit
def _rates(st, b, unicycle, L, v_max, w_max, sc):  # type: ignore[no-untyped-def]
    """Pose rates from the field (saturated unicycle commands, eq. 4), and the per-trial step bounds."""
    n, lanes = st.shape[2], st.shape[3]
    for t in range(lanes):
        sc[b, LAMMAX, t] = 0.0
        sc[b, SPEED, t] = 0.0
        sc[b, WABS, t] = 0.0
        sc[b, FINITE, t] = 0.0
    for i in range(n):
        for t in range(lanes):
            ux = st[b, UX, i, t]
            uy = st[b, UY, i, t]
            sc[b, LAMMAX, t] = max(sc[b, LAMMAX, t], st[b, LAM, i, t])
            if unicycle:
                c = st[b, COS, i, t]
                s = st[b, SIN, i, t]
                v, w = body_velocity(ux, uy, c, s, L)
                v = min(max(v, -v_max), v_max)
                w = min(max(w, -w_max), w_max)
                st[b, DX, i, t] = v * c
                st[b, DY, i, t] = v * s
                st[b, DTH, i, t] = w
                sc[b, SPEED, t] = max(sc[b, SPEED, t], abs(v))
                sc[b, WABS, t] = max(sc[b, WABS, t], abs(w))
                sc[b, FINITE, t] += ux + uy
            else:
                st[b, DX, i, t] = ux
                st[b, DY, i, t] = uy
                st[b, DTH, i, t] = 0.0
                sc[b, SPEED, t] = max(sc[b, SPEED, t], math.sqrt(ux * ux + uy * uy))
                sc[b, FINITE, t] += ux + uy
    for t in range(lanes):
        if unicycle:
            sc[b, SPEED, t] += L * sc[b, WABS, t]
        ok = math.isfinite(sc[b, FINITE, t]) and math.isfinite(sc[b, LAMMAX, t])
        sc[b, FINITE, t] = 1.0 if ok else 0.0


@_jit
def field_block(st, sc, q, b, j, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, measured):  # type: ignore[no-untyped-def]  # fmt: skip
    """Every agent's ``pdot`` (``UX``, ``UY``) and Jacobian bound (``LAM``) in block ``b`` from round row ``j``."""
    n, lanes = st.shape[2], st.shape[3]
    for i in range(n):
        for t in range(lanes):
            st[b, UX, i, t] = 0.0
            st[b, UY, i, t] = 0.0
            st[b, LAM, i, t] = 0.0
    if measured:
        _measured_terms(st, q, b, j, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, sc)
    else:
        _pair_terms(st, b, j, dist, sh, e0, e1, ek, ea)
        if use_area:
            _area_terms(st, b, t0, t1, t2, tg, tz)


@_jit
def field_only(st, sc, q, blocks, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, measured):  # type: ignore[no-untyped-def]  # fmt: skip
    """:func:`field_block` for ``blocks`` (no stepping): the batch's field at its current state."""
    for j in range(blocks.shape[0]):
        field_block(st, sc, q, blocks[j], j, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, measured)


@_jit
def control_points(st, unicycle, L):  # type: ignore[no-untyped-def]
    """Control points of every block from its poses."""
    for b in range(st.shape[0]):
        _points(st, b, unicycle, L)


_purge_stale_cache()
