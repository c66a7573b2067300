"""Compiled integrator of the batch simulator: every trial's own bounded substeps, in lockstep rounds.

Each output step ``dt`` of a trial is covered by substeps chosen like ``simfleet.sim.engine``'s: ``h * lambda <=
STIFF_LIMIT`` with the law's Jacobian bound, no pair closing more than ``GAP_FRACTION`` of its gap to
``delta``, at most ``MAX_TURN_RAD`` of turn for unicycles. A substep is explicit Euler (``order`` 1) or
Heun's explicit trapezoid (``order`` 2, one more evaluation). A candidate landing outside the domain (or
non-finite) is retried at half the size; a trial whose substep would fall below ``MIN_SUBSTEP_S`` gets a
status code and is frozen at its last valid state, never written as NaN.

Trials move through rounds together (:func:`open_step`, then ``pair_sinh`` and :func:`close_round` until no
block is active), but each lane's arithmetic depends on its own data only, so trial ``t`` of a batch is the
same trial run alone.
"""

from __future__ import annotations

from simfleet.batch.kernels.field import (
    ACT,
    DONE,
    DX,
    DXO,
    FINITE,
    GAP,
    LAMMAX,
    LEFT,
    MIND2,
    MODE,
    NSUB,
    PX,
    PY,
    REM,
    SPEED,
    STATUS,
    STEP,
    SUBSTEPS,
    TGAP,
    WABS,
    XO,
    H,
    X,
    _jit,
    _points,
    _rates,
    distances,
    field_block,
)
from simfleet.batch.kernels.net import receive

MIN_SUBSTEP_S = 1e-9
STIFF_LIMIT = 1.0
"""Euler and Heun are stable for ``h * lambda < 2`` on real negative eigenvalues, free of overshoot below 1."""
GAP_FRACTION = 0.2
MAX_TURN_RAD = 0.1
REMAINING_EPS_S = 1e-15

# status codes (per trial)
OK = 0
LEFT_DOMAIN = 1
"""A connected pair reached ``delta`` (the substep would have to shrink below ``MIN_SUBSTEP_S``)."""
MEASURED_INSIDE = 2
"""An agent measured a neighbour at or inside ``delta`` (stale or noisy data): the law is undefined there."""
NON_FINITE = 3
PADDING = 4
"""A lane that holds no trial (the last block is padded)."""
SUBSTEP_LIMIT = 5
"""More than ``MAX_SUBSTEPS_PER_STEP`` substeps in one output step. Seen when a connected pair is held against
``delta`` (saturated unicycles that the law pushes apart faster than they can move: the bounded substeps would
approach the barrier forever), and when a start is so spread out that the field's speeds (the area term grows
like ``K |l|^3``) need microsecond steps."""
STATUS_NAMES = {
    OK: "ok",
    LEFT_DOMAIN: "left_domain",
    MEASURED_INSIDE: "measured_inside",
    NON_FINITE: "non_finite",
    SUBSTEP_LIMIT: "substep_limit",
}
MAX_SUBSTEPS_PER_STEP = 1000
# integrator modes: the evaluated state is unchecked, an end-of-substep candidate, accepted, or Heun's predictor
EVAL_NEEDED, CANDIDATE, READY, PREDICTOR = 0, 1, 2, 3
# what a lane's pose does after a decision: nothing, start a substep from here, retry the (predictor) step at
# the new size, restore the substep's start, or take Heun's corrected step
KEEP, START, RETRY, RESTORE, CORRECT = 0, 1, 2, 3, 4


@_jit
def _substep(rem, lam, gap, speed, w_abs, unicycle):  # type: ignore[no-untyped-def]
    """The substep (s) allowed at an accepted state by the stiffness, gap and turn bounds (branch-free)."""
    h = min(rem, STIFF_LIMIT / lam if lam > 0.0 else rem)
    h = min(h, GAP_FRACTION * gap / (2.0 * speed + 1e-12))
    return min(h, MAX_TURN_RAD / (w_abs + 1e-12)) if unicycle else h


@_jit
def _start_substep(sc, b, t, unicycle, order):  # type: ignore[no-untyped-def]
    """Pick the substep at the accepted state; :func:`_apply` places the Euler step (Heun's predictor)."""
    sc[b, H, t] = _substep(sc[b, REM, t], sc[b, LAMMAX, t], sc[b, GAP, t], sc[b, SPEED, t], sc[b, WABS, t], unicycle)
    sc[b, MODE, t] = PREDICTOR if order == 2 else CANDIDATE
    sc[b, ACT, t] = START


@_jit
def _freeze(sc, b, t, code, restore):  # type: ignore[no-untyped-def]
    sc[b, STATUS, t] = code
    sc[b, LEFT, t] = sc[b, STEP, t]
    sc[b, DONE, t] = 1.0
    sc[b, MODE, t] = EVAL_NEEDED
    sc[b, ACT, t] = RESTORE if restore else KEEP


@_jit
def _decide(sc, b, t, unicycle, order):  # type: ignore[no-untyped-def]
    """One move of a trial's integrator after its evaluation (sets ``ACT``); returns whether it needs more rounds."""
    sc[b, ACT, t] = KEEP
    if sc[b, STATUS, t] != OK or sc[b, DONE, t] != 0.0:
        return False
    finite = sc[b, FINITE, t] != 0.0
    if sc[b, MODE, t] == EVAL_NEEDED:
        if not sc[b, TGAP, t] > 0.0:
            _freeze(sc, b, t, LEFT_DOMAIN, False)
        elif not sc[b, GAP, t] > 0.0:
            _freeze(sc, b, t, MEASURED_INSIDE, False)
        elif not finite:
            _freeze(sc, b, t, NON_FINITE, False)
        else:
            _start_substep(sc, b, t, unicycle, order)
            return True
        return False
    valid = finite and sc[b, GAP, t] > 0.0 and sc[b, TGAP, t] > 0.0
    if valid and sc[b, MODE, t] == PREDICTOR:
        sc[b, ACT, t] = CORRECT
        sc[b, MODE, t] = CANDIDATE
        return True
    if valid:
        sc[b, REM, t] -= sc[b, H, t]
        sc[b, SUBSTEPS, t] += 1.0
        sc[b, NSUB, t] += 1.0
        if sc[b, REM, t] <= REMAINING_EPS_S:
            sc[b, DONE, t] = 1.0
            sc[b, MODE, t] = READY
            return False
        if sc[b, NSUB, t] >= MAX_SUBSTEPS_PER_STEP:
            _freeze(sc, b, t, SUBSTEP_LIMIT, False)
            return False
        _start_substep(sc, b, t, unicycle, order)
        return True
    h = 0.5 * sc[b, H, t]
    if h < MIN_SUBSTEP_S:
        code = LEFT_DOMAIN if not sc[b, TGAP, t] > 0.0 else (NON_FINITE if not finite else MEASURED_INSIDE)
        _freeze(sc, b, t, code, True)
        return False
    sc[b, H, t] = h
    sc[b, ACT, t] = RETRY
    sc[b, MODE, t] = PREDICTOR if order == 2 else CANDIDATE
    return True


@_jit
def _apply(st, sc, b, unicycle):  # type: ignore[no-untyped-def]
    """Carry out every lane's ``ACT`` on its pose (values loaded before selecting, so the lane loop vectorises)."""
    n, lanes = st.shape[2], st.shape[3]
    for f in range(3 if unicycle else 2):
        for i in range(n):
            for t in range(lanes):
                act = sc[b, ACT, t]
                h = sc[b, H, t]
                x = st[b, X + f, i, t]
                xo = st[b, XO + f, i, t]
                dx = st[b, DX + f, i, t]
                dxo = st[b, DXO + f, i, t]
                start = act == START
                xo = x if start else xo
                dxo = dx if start else dxo
                moved = xo + h * dxo
                corrected = xo + 0.5 * h * (dxo + dx)
                st[b, XO + f, i, t] = xo
                st[b, DXO + f, i, t] = dxo
                keep = xo if act == RESTORE else (corrected if act == CORRECT else x)
                st[b, X + f, i, t] = moved if (start or act == RETRY) else keep


@_jit
def field_and_step(  # type: ignore[no-untyped-def]
    st, sc, q, blocks, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, measured, unicycle, L, v_max,
    w_max, order, active,
):  # fmt: skip
    """Phase 2 of a round: the field from the distances and their ``pair_sinh``, the rates, one integrator move.

    ``active[block]`` is set to whether any trial of the block still needs rounds in this output step.
    """
    for j in range(blocks.shape[0]):
        b = blocks[j]
        lanes = st.shape[3]
        field_block(st, sc, q, b, j, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, measured)
        _rates(st, b, unicycle, L, v_max, w_max, sc)
        moves = False
        for t in range(lanes):
            # the common cases, branch-free: a valid candidate that ends the output step, a valid predictor
            running = sc[b, STATUS, t] == OK and sc[b, DONE, t] == 0.0
            valid = running and sc[b, FINITE, t] != 0.0 and sc[b, GAP, t] > 0.0 and sc[b, TGAP, t] > 0.0
            ends = valid and sc[b, MODE, t] == CANDIDATE and sc[b, REM, t] - sc[b, H, t] <= REMAINING_EPS_S
            corrects = valid and sc[b, MODE, t] == PREDICTOR
            sc[b, REM, t] = sc[b, REM, t] - sc[b, H, t] if ends else sc[b, REM, t]
            sc[b, SUBSTEPS, t] = sc[b, SUBSTEPS, t] + 1.0 if ends else sc[b, SUBSTEPS, t]
            sc[b, DONE, t] = 1.0 if ends else sc[b, DONE, t]
            sc[b, MODE, t] = READY if ends else (CANDIDATE if corrects else sc[b, MODE, t])
            sc[b, ACT, t] = CORRECT if corrects else KEEP
            moves = moves or corrects
        more = False
        for t in range(lanes):
            if sc[b, STATUS, t] == OK and sc[b, DONE, t] == 0.0:
                if sc[b, ACT, t] != CORRECT:
                    _decide(sc, b, t, unicycle, order)
                    moves = moves or sc[b, ACT, t] != KEEP
                more = more or sc[b, DONE, t] == 0.0
        if moves:
            _apply(st, sc, b, unicycle)
            for t in range(lanes):
                if sc[b, ACT, t] == RESTORE:
                    _points(st, b, unicycle, L)
                    break
        active[b] = more


@_jit
def begin_step(  # type: ignore[no-untyped-def]
    st, sc, q, hist, seeds, step, dt, measured, unicycle, order, links_r, links_s, delay, loss, noise, active,
):  # fmt: skip
    """Start output step ``step``: deliver messages (``measured``), reset the time left, start the first substep."""
    n_blocks, n, lanes = st.shape[0], st.shape[2], st.shape[3]
    for b in range(n_blocks):
        more = False
        for t in range(lanes):
            ok = sc[b, STATUS, t] == OK
            ready = ok and not measured and sc[b, MODE, t] == READY
            h = _substep(dt, sc[b, LAMMAX, t], sc[b, GAP, t], sc[b, SPEED, t], sc[b, WABS, t], unicycle)
            sc[b, H, t] = h if ready else sc[b, H, t]
            sc[b, MODE, t] = (
                (PREDICTOR if order == 2 else CANDIDATE) if ready else (EVAL_NEEDED if ok else sc[b, MODE, t])
            )
            sc[b, ACT, t] = START if ready else KEEP
            sc[b, REM, t] = dt if ok else sc[b, REM, t]
            sc[b, DONE, t] = 0.0 if ok else sc[b, DONE, t]
            sc[b, STEP, t] = step if ok else sc[b, STEP, t]
            sc[b, NSUB, t] = 0.0
            more = more or ok
        if measured:
            for t in range(lanes):
                if sc[b, STATUS, t] == OK:
                    receive(st, q, hist, seeds, b, t, step, links_r, links_s, delay, loss, noise, n)
        else:
            _apply(st, sc, b, unicycle)
        active[b] = more


@_jit
def end_step(st, sc):  # type: ignore[no-untyped-def]
    """After an output step: the smallest squared distance between any two agents so far (m^2)."""
    n_blocks, n, lanes = st.shape[0], st.shape[2], st.shape[3]
    for b in range(n_blocks):
        for i in range(n):
            for k in range(i + 1, n):
                for t in range(lanes):
                    dx = st[b, PX, i, t] - st[b, PX, k, t]
                    dy = st[b, PY, i, t] - st[b, PY, k, t]
                    sc[b, MIND2, t] = min(sc[b, MIND2, t], dx * dx + dy * dy)


@_jit
def open_step(  # type: ignore[no-untyped-def]
    st, sc, q, hist, seeds, step, dt, measured, unicycle, order, links_r, links_s, delay, loss, noise, e0, e1,
    delta, L, active, blocks, dist,
):  # fmt: skip
    """:func:`begin_step`, then the first round's :func:`distances`; returns how many blocks are active.

    ``blocks[:m]`` lists them; when none is, the step is closed with :func:`end_step` at once.
    """
    begin_step(
        st, sc, q, hist, seeds, step, dt, measured, unicycle, order, links_r, links_s, delay, loss, noise, active
    )
    m = 0
    for b in range(st.shape[0]):
        if active[b]:
            blocks[m] = b
            m += 1
    if m:
        distances(st, sc, q, blocks[:m], e0, e1, delta, measured, unicycle, L, dist)
    else:
        end_step(st, sc)
    return m


@_jit
def close_round(  # type: ignore[no-untyped-def]
    st, sc, q, blocks, m, dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, measured, unicycle, L,
    v_max, w_max, order, active,
):  # fmt: skip
    """:func:`field_and_step` on ``blocks[:m]``, then the next round's :func:`distances` (or :func:`end_step`).

    Returns how many blocks still need a round; ``blocks`` is compacted in place.
    """
    field_and_step(
        st, sc, q, blocks[:m], dist, sh, e0, e1, ek, ea, delta, t0, t1, t2, tg, tz, use_area, measured, unicycle, L,
        v_max, w_max, order, active,
    )  # fmt: skip
    k = 0
    for j in range(m):
        b = blocks[j]
        if active[b]:
            blocks[k] = b
            k += 1
    if k:
        distances(st, sc, q, blocks[:k], e0, e1, delta, measured, unicycle, L, dist)
    else:
        end_step(st, sc)
    return k
