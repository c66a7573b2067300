"""Compiled integrator of the batch simulator: every trial's own bounded substeps, in lockstep rounds.

Each output step ``dt`` of a trial is covered by substeps chosen like ``simfleet.sim.engine``'s: ``h * lambda <=
STIFF_LIMIT`` with the law's Jacobian bound, no pair closing more than ``GAP_FRACTION`` of its gap to
``delta``, at most ``MAX_TURN_RAD`` of turn for unicycles. A substep is explicit Euler (``order`` 1) or
Heun's explicit trapezoid (``order`` 2, one more evaluation). A candidate landing outside the domain (or
non-finite) is retried at half the size; a trial whose substep would fall below ``MIN_SUBSTEP_S`` gets a
status code and is frozen at its last valid state, never written as NaN.

With the safety filter on (``Safety.enabled``), each substep is what the agents do each tick, as in
``simfleet.sim.engine``'s ``_held_step``: every agent filters its nominal velocity at the substep's start
(:mod:`simfleet.batch.kernels.safety`) and holds the result, so its control point moves by exactly ``h u`` (a
unicycle along the arc of ``agent.safety.held_command``). ``h`` is bounded by the stiffness (``h * lambda <= 1``),
a fifth of the gap to ``delta`` at the held speeds and 0.1 rad of turn (:func:`held_substep`); a candidate landing
outside the domain is retried at half the size as above, and the deadlock clocks move on when it is accepted.
``order`` does not apply (a held velocity has no second slope).

Trials move through rounds together (:func:`advance`: :func:`open_step`, then :func:`close_round` until no
block is active), but each lane's arithmetic depends on its own data only, so trial ``t`` of a batch is the
same trial run alone. The status codes a frozen trial gets are in :mod:`simfleet.batch.kernels.layout` (and
here under the same names).
"""

from __future__ import annotations

import math

from simfleet.batch.kernels.field import control_point_xy, control_points, distances, field_block, rates
from simfleet.batch.kernels.layout import (
    ACTION,
    BLOCKED,
    COS,
    DONE,
    DX,
    DX_START,
    FINITE,
    GAP,
    HELD_UX,
    HELD_UY,
    LEFT_AT,
    LEFT_DOMAIN,
    MEASURED_INSIDE,
    MIN_DIST2,
    MODE,
    NON_FINITE,
    OK,
    PADDING,
    PX,
    PY,
    REMAINING,
    SIN,
    SPEED,
    START_COS,
    START_PX,
    START_PY,
    START_SIN,
    STATUS,
    STATUS_NAMES,
    STEP,
    STEP_SUBSTEPS,
    STIFFNESS_MAX,
    SUBSTEP,
    SUBSTEP_LIMIT,
    SUBSTEPS,
    TH,
    TH_START,
    TRUE_GAP,
    TURN_RATE,
    X_START,
    Y_START,
    X,
    Y,
    inline,
    jit,
)
from simfleet.batch.kernels.net import receive
from simfleet.batch.kernels.safety import (
    commit_block,
    count_step,
    filter_agent,
    held_command,
    hold_nominal,
    nominal_and_blocked,
)

__all__ = [
    "LEFT_DOMAIN",
    "MEASURED_INSIDE",
    "NON_FINITE",
    "OK",
    "PADDING",
    "STATUS_NAMES",
    "SUBSTEP_LIMIT",
    "advance",
    "close_round",
    "open_step",
    "prepare",
]

MIN_SUBSTEP_S = 1e-9
STIFF_LIMIT = 1.0
"""Euler and Heun are stable for ``h * lambda < 2`` on real negative eigenvalues, free of overshoot below 1."""
GAP_FRACTION = 0.2
MAX_TURN_RAD = 0.1
REMAINING_EPS_S = 1e-15
MAX_SUBSTEPS_PER_STEP = 1000
MAX_BOUND_CUTS = 64
"""Held substeps: most cuts of ``h`` to the turn bound (it converges in a few, the bound growing as ``h`` shrinks)."""
SPEED2_ROUNDING = 1e-12
"""Relative margin within which two squared speeds may order otherwise than their ``hypot`` (a few ulp; generous)."""
# integrator modes: the evaluated state is unchecked, an end-of-substep candidate, accepted, or Heun's predictor
EVAL_NEEDED, CANDIDATE, READY, PREDICTOR = 0, 1, 2, 3
# what a lane's pose does after a decision: nothing, start a substep from here, retry the (predictor) step at
# the new size, restore the substep's start, or take Heun's corrected step
KEEP, START, RETRY, RESTORE, CORRECT = 0, 1, 2, 3, 4


@jit
def substep_bound(remaining, stiffness, gap, speed, turn_rate, unicycle):  # type: ignore[no-untyped-def]
    """The substep (s) allowed at an accepted state by the stiffness, gap and turn bounds (branch-free)."""
    h = min(remaining, STIFF_LIMIT / stiffness if stiffness > 0.0 else remaining)
    h = min(h, GAP_FRACTION * gap / (2.0 * speed + 1e-12))
    return min(h, MAX_TURN_RAD / (turn_rate + 1e-12)) if unicycle else h


@jit
def _start_substep(trials, b, t, unicycle, order):  # type: ignore[no-untyped-def]
    """Pick the substep at the accepted state; :func:`_apply` places the Euler step (Heun's predictor)."""
    trials[b, SUBSTEP, t] = substep_bound(
        trials[b, REMAINING, t], trials[b, STIFFNESS_MAX, t], trials[b, GAP, t], trials[b, SPEED, t],
        trials[b, TURN_RATE, t], unicycle,
    )  # fmt: skip
    trials[b, MODE, t] = PREDICTOR if order == 2 else CANDIDATE
    trials[b, ACTION, t] = START


@jit
def _freeze(trials, b, t, code, restore):  # type: ignore[no-untyped-def]
    trials[b, STATUS, t] = code
    trials[b, LEFT_AT, t] = trials[b, STEP, t]
    trials[b, DONE, t] = 1.0
    trials[b, MODE, t] = EVAL_NEEDED
    trials[b, ACTION, t] = RESTORE if restore else KEEP


@jit
def _decide(trials, b, t, unicycle, order):  # type: ignore[no-untyped-def]
    """One move of a trial's integrator after its evaluation (sets ``ACTION``); returns whether it needs more rounds."""
    trials[b, ACTION, t] = KEEP
    if trials[b, STATUS, t] != OK or trials[b, DONE, t] != 0.0:
        return False
    finite = trials[b, FINITE, t] != 0.0
    if trials[b, MODE, t] == EVAL_NEEDED:
        if not trials[b, TRUE_GAP, t] > 0.0:
            _freeze(trials, b, t, LEFT_DOMAIN, False)
        elif not trials[b, GAP, t] > 0.0:
            _freeze(trials, b, t, MEASURED_INSIDE, False)
        elif not finite:
            _freeze(trials, b, t, NON_FINITE, False)
        else:
            _start_substep(trials, b, t, unicycle, order)
            return True
        return False
    valid = finite and trials[b, GAP, t] > 0.0 and trials[b, TRUE_GAP, t] > 0.0
    if valid and trials[b, MODE, t] == PREDICTOR:
        trials[b, ACTION, t] = CORRECT
        trials[b, MODE, t] = CANDIDATE
        return True
    if valid:
        trials[b, REMAINING, t] -= trials[b, SUBSTEP, t]
        trials[b, SUBSTEPS, t] += 1.0
        trials[b, STEP_SUBSTEPS, t] += 1.0
        if trials[b, REMAINING, t] <= REMAINING_EPS_S:
            trials[b, DONE, t] = 1.0
            trials[b, MODE, t] = READY
            return False
        if trials[b, STEP_SUBSTEPS, t] >= MAX_SUBSTEPS_PER_STEP:
            _freeze(trials, b, t, SUBSTEP_LIMIT, False)
            return False
        _start_substep(trials, b, t, unicycle, order)
        return True
    h = 0.5 * trials[b, SUBSTEP, t]
    if h < MIN_SUBSTEP_S:
        code = LEFT_DOMAIN if not trials[b, TRUE_GAP, t] > 0.0 else (NON_FINITE if not finite else MEASURED_INSIDE)
        _freeze(trials, b, t, code, True)
        return False
    trials[b, SUBSTEP, t] = h
    trials[b, ACTION, t] = RETRY
    trials[b, MODE, t] = PREDICTOR if order == 2 else CANDIDATE
    return True


@jit
def _apply(agents, trials, b, unicycle):  # type: ignore[no-untyped-def]
    """Carry out every lane's ``ACTION`` on its pose (values loaded before selecting, so the lane loop vectorises)."""
    n, lanes = agents.shape[2], agents.shape[3]
    for f in range(3 if unicycle else 2):
        for i in range(n):
            for t in range(lanes):
                act = trials[b, ACTION, t]
                h = trials[b, SUBSTEP, t]
                x = agents[b, X + f, i, t]
                x_start = agents[b, X_START + f, i, t]
                dx = agents[b, DX + f, i, t]
                dx_start = agents[b, DX_START + f, i, t]
                start = act == START
                x_start = x if start else x_start
                dx_start = dx if start else dx_start
                moved = x_start + h * dx_start
                corrected = x_start + 0.5 * h * (dx_start + dx)
                agents[b, X_START + f, i, t] = x_start
                agents[b, DX_START + f, i, t] = dx_start
                keep = x_start if act == RESTORE else (corrected if act == CORRECT else x)
                agents[b, X + f, i, t] = moved if (start or act == RETRY) else keep


@jit
def held_speed2(guard, b, best2):  # type: ignore[no-untyped-def]
    """``best2[t]``: the largest squared held speed (m^2/s^2) over lane ``t``'s agents (all lanes, vectorised)."""
    n, lanes = guard.shape[2], guard.shape[3]
    for t in range(lanes):
        best2[t] = 0.0
    for i in range(n):
        for t in range(lanes):
            ux = guard[b, HELD_UX, i, t]
            uy = guard[b, HELD_UY, i, t]
            s2 = ux * ux + uy * uy
            best2[t] = s2 if s2 > best2[t] else best2[t]


@inline
def held_substep(batch, b, t, best2):  # type: ignore[no-untyped-def]
    """The substep (s) over which lane ``t``'s agents hold their filtered velocities (``simfleet.sim.engine``'s
    ``_held_step`` bounds): the time left and the stiffness (``h * lambda <= STIFF_LIMIT``), then a fifth of the
    gap to ``delta`` at the held speeds and, for unicycles, ``MAX_TURN_RAD`` of turn at the held commands, each
    overshoot cut to 0.9 of the bound.

    The held speed is the largest ``hypot`` of the agents' velocities; :func:`held_speed2` found the largest
    square, so only the agents within rounding of it need their ``hypot`` (the others' are smaller for certain)."""
    agents, trials, guard = batch.state.agents, batch.state.trials, batch.state.guard
    robot = batch.robot
    n = agents.shape[2]
    remaining = trials[b, REMAINING, t]
    stiffness = trials[b, STIFFNESS_MAX, t]
    h = min(remaining, STIFF_LIMIT / stiffness if stiffness > 0.0 else remaining)
    near = best2 * (1.0 - SPEED2_ROUNDING)
    speed = 0.0
    for i in range(n):
        ux = guard[b, HELD_UX, i, t]
        uy = guard[b, HELD_UY, i, t]
        if ux * ux + uy * uy >= near:
            speed = max(speed, math.hypot(ux, uy))
    h_gap = GAP_FRACTION * trials[b, GAP, t] / (2.0 * speed + 1e-12)
    if not robot.unicycle:
        return 0.9 * h_gap if h > h_gap else h
    for _ in range(MAX_BOUND_CUTS):
        turn = 0.0
        for i in range(n):
            _, w = held_command(
                guard[b, HELD_UX, i, t], guard[b, HELD_UY, i, t], agents[b, COS, i, t], agents[b, SIN, i, t],
                robot.L, h,
            )  # fmt: skip
            turn = max(turn, abs(float(w)))
        bound = min(h_gap, MAX_TURN_RAD / (turn + 1e-12))
        if h <= bound:
            break
        h = 0.9 * bound
    return h


@jit
def _start_held(batch, b):  # type: ignore[no-untyped-def]
    """Filter the agents of every lane of block ``b`` whose ``ACTION`` is ``START`` and pick their substeps."""
    agents, trials, guard = batch.state.agents, batch.state.trials, batch.state.guard
    lane = batch.round.lane
    n, lanes = agents.shape[2], agents.shape[3]
    nominal_and_blocked(agents, guard, b, batch.robot, batch.safety, lane)
    hold_nominal(guard, trials, b, START)
    for t in range(lanes):
        if trials[b, ACTION, t] == START:
            for i in range(n):
                if guard[b, BLOCKED, i, t] != 0.0:
                    filter_agent(batch, b, i, t)
    held_speed2(guard, b, lane)
    for t in range(lanes):
        if trials[b, ACTION, t] == START:
            trials[b, SUBSTEP, t] = held_substep(batch, b, t, lane[t])


@jit
def _apply_held(batch, b):  # type: ignore[no-untyped-def]
    """Carry out every lane's ``ACTION`` on its pose: from the substep's start, each control point moves by ``h u``
    (``u`` held); a unicycle's heading turns by ``h w`` of :func:`agent.safety.held_command`, its axle lies ``L``
    behind the new control point."""
    agents, trials, guard = batch.state.agents, batch.state.trials, batch.state.guard
    unicycle, L = batch.robot.unicycle, batch.robot.L
    n, lanes = agents.shape[2], agents.shape[3]
    for i in range(n):
        for t in range(lanes):
            act = trials[b, ACTION, t]
            if act == START:
                agents[b, X_START, i, t] = agents[b, X, i, t]
                agents[b, Y_START, i, t] = agents[b, Y, i, t]
                agents[b, TH_START, i, t] = agents[b, TH, i, t]
                guard[b, START_PX, i, t] = agents[b, PX, i, t]
                guard[b, START_PY, i, t] = agents[b, PY, i, t]
                guard[b, START_COS, i, t] = agents[b, COS, i, t]
                guard[b, START_SIN, i, t] = agents[b, SIN, i, t]
            if act in (START, RETRY):
                h = trials[b, SUBSTEP, t]
                ux = guard[b, HELD_UX, i, t]
                uy = guard[b, HELD_UY, i, t]
                if unicycle:
                    _, w = held_command(ux, uy, guard[b, START_COS, i, t], guard[b, START_SIN, i, t], L, h)
                    th = agents[b, TH_START, i, t] + h * w
                    px = guard[b, START_PX, i, t] + h * ux
                    py = guard[b, START_PY, i, t] + h * uy
                    x, y = control_point_xy(px, py, math.cos(th), math.sin(th), -L)  # type: ignore[arg-type]
                    agents[b, X, i, t] = x
                    agents[b, Y, i, t] = y
                    agents[b, TH, i, t] = th
                else:
                    agents[b, X, i, t] = agents[b, X_START, i, t] + h * ux
                    agents[b, Y, i, t] = agents[b, Y_START, i, t] + h * uy
            elif act == RESTORE:
                agents[b, X, i, t] = agents[b, X_START, i, t]
                agents[b, Y, i, t] = agents[b, Y_START, i, t]
                agents[b, TH, i, t] = agents[b, TH_START, i, t]


@jit
def _accept_held(batch, b, accepted):  # type: ignore[no-untyped-def]
    """The common move of held-step trials after their evaluation, over all lanes of block ``b`` at once and
    branch-free: a running lane whose candidate is valid (finite, outside ``delta`` as measured and in truth) accepts
    it (``accepted[t] = 1``): its deadlock clocks move on (:func:`commit_block`), its time left shrinks by the
    substep, and if that ends the output step it is done. :func:`_decide_held` makes every other move."""
    trials = batch.state.trials
    lanes = trials.shape[2]
    for t in range(lanes):
        ok = (
            (trials[b, STATUS, t] == OK) & (trials[b, DONE, t] == 0.0) & (trials[b, MODE, t] == CANDIDATE)
            & (trials[b, FINITE, t] != 0.0) & (trials[b, GAP, t] > 0.0) & (trials[b, TRUE_GAP, t] > 0.0)
        )  # fmt: skip
        accepted[t] = 1.0 if ok else 0.0
    commit_block(batch, b, accepted)
    for t in range(lanes):
        acc = accepted[t] != 0.0
        rem = trials[b, REMAINING, t] - trials[b, SUBSTEP, t]
        ends = acc & (rem <= REMAINING_EPS_S)
        trials[b, REMAINING, t] = rem if acc else trials[b, REMAINING, t]
        trials[b, SUBSTEPS, t] += 1.0 if acc else 0.0
        trials[b, STEP_SUBSTEPS, t] += 1.0 if acc else 0.0
        trials[b, DONE, t] = 1.0 if ends else trials[b, DONE, t]
        trials[b, MODE, t] = READY if ends else trials[b, MODE, t]
        trials[b, ACTION, t] = KEEP


@inline
def _decide_held(batch, b, t, accepted):  # type: ignore[no-untyped-def]
    """One move of a running held-step trial after :func:`_accept_held` (sets ``ACTION``; ``START`` lanes get
    their substep in :func:`_start_held`): the next substep of an accepted one that has time left (or the substep
    limit), the checks of a fresh evaluation, a retry at half the size, a freeze."""
    trials = batch.state.trials
    if accepted:
        if trials[b, STEP_SUBSTEPS, t] >= MAX_SUBSTEPS_PER_STEP:
            _freeze(trials, b, t, SUBSTEP_LIMIT, False)
        else:
            trials[b, ACTION, t] = START
        return
    finite = trials[b, FINITE, t] != 0.0
    if trials[b, MODE, t] == EVAL_NEEDED:
        if not trials[b, TRUE_GAP, t] > 0.0:
            _freeze(trials, b, t, LEFT_DOMAIN, False)
        elif not trials[b, GAP, t] > 0.0:
            _freeze(trials, b, t, MEASURED_INSIDE, False)
        elif not finite:
            _freeze(trials, b, t, NON_FINITE, False)
        else:
            trials[b, MODE, t] = CANDIDATE
            trials[b, ACTION, t] = START
        return
    h = 0.5 * trials[b, SUBSTEP, t]
    if h < MIN_SUBSTEP_S:
        code = LEFT_DOMAIN if not trials[b, TRUE_GAP, t] > 0.0 else (NON_FINITE if not finite else MEASURED_INSIDE)
        _freeze(trials, b, t, code, True)
        return
    trials[b, SUBSTEP, t] = h
    trials[b, ACTION, t] = RETRY


@jit
def _held_field_and_step(batch, m):  # type: ignore[no-untyped-def]
    """:func:`field_and_step` with the safety filter: the field, then each lane's held-step move."""
    agents, trials = batch.state.agents, batch.state.trials
    accepted = batch.round.lane
    lanes = agents.shape[3]
    for j in range(m):
        b = batch.round.blocks[j]
        field_block(batch, j)
        rates(batch.state, b, batch.robot)
        _accept_held(batch, b, accepted)
        moves = False
        starts = False
        more = False
        for t in range(lanes):
            if trials[b, STATUS, t] == OK and trials[b, DONE, t] == 0.0:
                _decide_held(batch, b, t, accepted[t] != 0.0)
                moves = moves or trials[b, ACTION, t] != KEEP
                starts = starts or trials[b, ACTION, t] == START
                more = more or trials[b, DONE, t] == 0.0
        if starts:
            _start_held(batch, b)
        if moves:
            _apply_held(batch, b)
            for t in range(lanes):
                if trials[b, ACTION, t] == RESTORE:
                    control_points(agents, b, batch.robot)
                    break
        batch.round.active[b] = more


@jit
def _begin_held_step(batch, step):  # type: ignore[no-untyped-def]
    """:func:`begin_step` with the safety filter: a trial whose state was accepted and evaluated at the end of the
    last output step (exact positions) starts its first held substep at once; the others are evaluated first."""
    agents, trials = batch.state.agents, batch.state.trials
    measured = batch.network.measured
    n_blocks, lanes = agents.shape[0], agents.shape[3]
    for b in range(n_blocks):
        more = False
        starts = False
        for t in range(lanes):
            ok = trials[b, STATUS, t] == OK
            ready = ok and not measured and trials[b, MODE, t] == READY
            trials[b, ACTION, t] = START if ready else KEEP
            trials[b, MODE, t] = CANDIDATE if ready else (EVAL_NEEDED if ok else trials[b, MODE, t])
            trials[b, REMAINING, t] = batch.integrator.dt if ok else trials[b, REMAINING, t]
            trials[b, DONE, t] = 0.0 if ok else trials[b, DONE, t]
            trials[b, STEP, t] = step if ok else trials[b, STEP, t]
            trials[b, STEP_SUBSTEPS, t] = 0.0
            more = more or ok
            starts = starts or ready
        if measured:
            receive(batch.state, batch.network, b, step)
        elif starts:
            _start_held(batch, b)
            _apply_held(batch, b)
        batch.round.active[b] = more


@jit
def field_and_step(batch, m):  # type: ignore[no-untyped-def]
    """Phase 2 of a round on ``round.blocks[:m]``: the field from the distances and their ``sinh``, the rates, one
    integrator move.

    ``round.active[block]`` is set to whether any trial of the block still needs rounds in this output step.
    """
    if batch.safety.enabled:
        _held_field_and_step(batch, m)
        return
    agents, trials = batch.state.agents, batch.state.trials
    unicycle, order = batch.robot.unicycle, batch.integrator.order
    lanes = agents.shape[3]
    for j in range(m):
        b = batch.round.blocks[j]
        field_block(batch, j)
        rates(batch.state, b, batch.robot)
        moves = False
        for t in range(lanes):
            # the common cases, branch-free: a valid candidate that ends the output step, a valid predictor
            running = trials[b, STATUS, t] == OK and trials[b, DONE, t] == 0.0
            valid = running and trials[b, FINITE, t] != 0.0 and trials[b, GAP, t] > 0.0 and trials[b, TRUE_GAP, t] > 0.0
            ends = (
                valid and trials[b, MODE, t] == CANDIDATE
                and trials[b, REMAINING, t] - trials[b, SUBSTEP, t] <= REMAINING_EPS_S
            )  # fmt: skip
            corrects = valid and trials[b, MODE, t] == PREDICTOR
            trials[b, REMAINING, t] = (
                trials[b, REMAINING, t] - trials[b, SUBSTEP, t] if ends else trials[b, REMAINING, t]
            )
            trials[b, SUBSTEPS, t] = trials[b, SUBSTEPS, t] + 1.0 if ends else trials[b, SUBSTEPS, t]
            trials[b, DONE, t] = 1.0 if ends else trials[b, DONE, t]
            trials[b, MODE, t] = READY if ends else (CANDIDATE if corrects else trials[b, MODE, t])
            trials[b, ACTION, t] = CORRECT if corrects else KEEP
            moves = moves or corrects
        more = False
        for t in range(lanes):
            if trials[b, STATUS, t] == OK and trials[b, DONE, t] == 0.0:
                if trials[b, ACTION, t] != CORRECT:
                    _decide(trials, b, t, unicycle, order)
                    moves = moves or trials[b, ACTION, t] != KEEP
                more = more or trials[b, DONE, t] == 0.0
        if moves:
            _apply(agents, trials, b, unicycle)
            for t in range(lanes):
                if trials[b, ACTION, t] == RESTORE:
                    control_points(agents, b, batch.robot)
                    break
        batch.round.active[b] = more


@jit
def begin_step(batch, step):  # type: ignore[no-untyped-def]
    """Start output step ``step``: deliver messages (measured), reset the time left, start the first substep."""
    if batch.safety.enabled:
        _begin_held_step(batch, step)
        return
    agents, trials = batch.state.agents, batch.state.trials
    unicycle, measured = batch.robot.unicycle, batch.network.measured
    dt, order = batch.integrator.dt, batch.integrator.order
    n_blocks, lanes = agents.shape[0], agents.shape[3]
    for b in range(n_blocks):
        more = False
        for t in range(lanes):
            ok = trials[b, STATUS, t] == OK
            ready = ok and not measured and trials[b, MODE, t] == READY
            h = substep_bound(
                dt, trials[b, STIFFNESS_MAX, t], trials[b, GAP, t], trials[b, SPEED, t], trials[b, TURN_RATE, t],
                unicycle,
            )  # fmt: skip
            trials[b, SUBSTEP, t] = h if ready else trials[b, SUBSTEP, t]
            trials[b, MODE, t] = (
                (PREDICTOR if order == 2 else CANDIDATE) if ready else (EVAL_NEEDED if ok else trials[b, MODE, t])
            )
            trials[b, ACTION, t] = START if ready else KEEP
            trials[b, REMAINING, t] = dt if ok else trials[b, REMAINING, t]
            trials[b, DONE, t] = 0.0 if ok else trials[b, DONE, t]
            trials[b, STEP, t] = step if ok else trials[b, STEP, t]
            trials[b, STEP_SUBSTEPS, t] = 0.0
            more = more or ok
        if measured:
            receive(batch.state, batch.network, b, step)
        else:
            _apply(agents, trials, b, unicycle)
        batch.round.active[b] = more


@jit
def end_step(batch):  # type: ignore[no-untyped-def]
    """After an output step: the smallest squared distance between any two agents so far (m^2), each pair's
    between their bodies (``State.body_min2``), and the safety filter's counts of the step."""
    state = batch.state
    agents, trials, body_min2 = state.agents, state.trials, state.body_min2
    pair_a, pair_b = batch.safety.pair_a, batch.safety.pair_b
    bx, by = (X, Y) if batch.safety.axle_bodies else (PX, PY)
    n_blocks, n, lanes = agents.shape[0], agents.shape[2], agents.shape[3]
    for b in range(n_blocks):
        for i in range(n):
            for k in range(i + 1, n):
                for t in range(lanes):
                    dx = agents[b, PX, i, t] - agents[b, PX, k, t]
                    dy = agents[b, PY, i, t] - agents[b, PY, k, t]
                    trials[b, MIN_DIST2, t] = min(trials[b, MIN_DIST2, t], dx * dx + dy * dy)
        for q in range(pair_a.shape[0]):
            i = pair_a[q]
            k = pair_b[q]
            for t in range(lanes):
                dx = agents[b, bx, i, t] - agents[b, bx, k, t]
                dy = agents[b, by, i, t] - agents[b, by, k, t]
                body_min2[b, q, t] = min(body_min2[b, q, t], dx * dx + dy * dy)
        if batch.safety.enabled:
            count_step(state.guard, trials, b)


@jit
def prepare(handle):  # type: ignore[no-untyped-def]
    """Prepare a new batch whose poses are set: control points, every received position the true one (measured),
    the smallest pair distance at the start. ``handle``: the batch's :class:`simfleet.batch.kernels.layout.BatchHandle`.
    """
    batch = handle.batch
    agents, heard = batch.state.agents, batch.state.heard
    n_blocks, n, lanes = agents.shape[0], agents.shape[2], agents.shape[3]
    for b in range(n_blocks):
        control_points(agents, b, batch.robot)
        if batch.network.measured:
            for r in range(n):
                for s in range(n):
                    for t in range(lanes):
                        heard[b, r, s, 0, t] = agents[b, PX, s, t]
                        heard[b, r, s, 1, t] = agents[b, PY, s, t]
        if batch.network.predict != 0:
            batch.state.heard_msg[b, :, :, 4, :] = -1.0
    end_step(batch)


@jit
def open_step(handle, step):  # type: ignore[no-untyped-def]
    """:func:`begin_step`, then the first round's :func:`distances`; returns how many blocks are active.

    ``round.blocks[:m]`` lists them; when none is, the step is closed with :func:`end_step` at once.
    ``handle``: the batch's :class:`simfleet.batch.kernels.layout.BatchHandle`.
    """
    batch = handle.batch
    begin_step(batch, step)
    m = 0
    for b in range(batch.state.agents.shape[0]):
        if batch.round.active[b]:
            batch.round.blocks[m] = b
            m += 1
    if m:
        distances(batch, m)
    else:
        end_step(batch)
    return m


@jit
def close_round(handle, m):  # type: ignore[no-untyped-def]
    """:func:`field_and_step` on ``round.blocks[:m]``, then the next round's :func:`distances` (or :func:`end_step`).

    Returns how many blocks still need a round; ``round.blocks`` is compacted in place.
    """
    batch = handle.batch
    field_and_step(batch, m)
    blocks, active = batch.round.blocks, batch.round.active
    k = 0
    for j in range(m):
        b = blocks[j]
        if active[b]:
            blocks[k] = b
            k += 1
    if k:
        distances(batch, k)
    else:
        end_step(batch)
    return k


@jit
def advance(handle, step):  # type: ignore[no-untyped-def]
    """Output step ``step`` of every running trial: :func:`open_step`, then :func:`close_round` until no block needs
    another round. ``handle``: the batch's :class:`simfleet.batch.kernels.layout.BatchHandle`."""
    m = open_step(handle, step)
    while m:
        m = close_round(handle, m)
