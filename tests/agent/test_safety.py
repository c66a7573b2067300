"""The safety filter: its QP against scipy, its constraints, symmetry, limits, infeasibility, escapes, numba."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from agent import safety
from agent.defaults import ROBOT_MODELS
from agent.kinematics import control_point, control_point_velocity, integrate_unicycle, unicycle_command
from agent.safety import FleetFilter, SafetyParams, filter_velocity, solve_qp

PARAMS = SafetyParams()


def random_rows(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ang = rng.uniform(-np.pi, np.pi, m)
    return np.cos(ang), np.sin(ang), rng.uniform(-1.0, 0.2, m)


def scipy_qp(u0: np.ndarray, ax: np.ndarray, ay: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    from scipy.optimize import minimize

    a = np.column_stack((ax, ay))
    res = minimize(
        lambda u: float(((u - u0) ** 2).sum()),
        np.zeros(2),
        jac=lambda u: 2.0 * (u - u0),
        constraints=[{"type": "ineq", "fun": lambda u: a @ u - b, "jac": lambda u: a}],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    return (
        res.x if (a @ res.x >= b - 1e-9).all() else None
    )  # at ftol 1e-15 it may stop "without success" at the optimum


def test_the_qp_optimum_matches_scipy_and_meets_every_row() -> None:
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(60):
        m = int(rng.integers(1, 9))
        ax, ay, b = random_rows(rng, m)
        u0 = rng.normal(scale=1.5, size=2)
        x, y, n_active, infeasible = solve_qp(u0[0], u0[1], ax, ay, b, m, m)
        if infeasible:
            continue
        assert (ax * x + ay * y >= b - 1e-10).all()
        ref = scipy_qp(u0, ax, ay, b)
        assert ref is not None
        np.testing.assert_allclose([x, y], ref, atol=1e-7)
        assert (x - u0[0]) ** 2 + (y - u0[1]) ** 2 <= ((ref - u0) ** 2).sum() + 1e-9
        assert n_active == int((ax * x + ay * y - b <= 1e-9).sum())
        compared += 1
    assert compared > 30


def test_no_feasible_point_of_a_fine_grid_is_nearer_to_the_nominal_velocity() -> None:
    rng = np.random.default_rng(4)
    g = np.linspace(-2.5, 2.5, 501)
    gx, gy = np.meshgrid(g, g)
    for _ in range(20):
        m = int(rng.integers(2, 7))
        ax, ay, b = random_rows(rng, m)
        u0 = rng.normal(scale=1.5, size=2)
        x, y, _, infeasible = solve_qp(u0[0], u0[1], ax, ay, b, m, m)
        assert not infeasible  # rows with b <= 0.2 around the origin: u = 0 is never far off, and b < 0 mostly
        ok = (ax[:, None, None] * gx + ay[:, None, None] * gy >= b[:, None, None]).all(axis=0)
        best = ((gx[ok] - u0[0]) ** 2 + (gy[ok] - u0[1]) ** 2).min()
        assert (x - u0[0]) ** 2 + (y - u0[1]) ** 2 <= best + 1e-12


def test_a_velocity_that_meets_every_row_is_kept_exactly() -> None:
    u, st = filter_velocity(np.array([0.3, -0.1]), np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([0.4, 0.4]), PARAMS)
    assert u.tolist() == [0.3, -0.1] and st == (0, False, False)


def test_two_robots_head_on_both_yield_alike_and_close_at_exactly_the_barrier_rate() -> None:
    p = np.array([[-0.5, 0.0], [0.5, 0.0]])
    u_nom = np.array([[5.0, 0.0], [-5.0, 0.0]])
    d_clear = 0.4
    f = FleetFilter(PARAMS, np.full((2, 2), d_clear))
    s = f.step(p, u_nom, 0.01)
    assert s.blocked.all() and (s.n_active == 1).all()
    np.testing.assert_allclose(s.u[0], -s.u[1], atol=1e-15)
    assert 0.0 < s.u[0, 0] < 5.0 and s.u[0, 1] == 0.0
    rel = p[0] - p[1]
    h = rel @ rel - (d_clear + safety.CLEARANCE_SLACK_M) ** 2
    np.testing.assert_allclose(2.0 * rel @ (s.u[0] - s.u[1]), -PARAMS.gamma * h, rtol=1e-12)


def test_unicycle_limits_without_neighbours_are_eq4_saturation() -> None:
    rng = np.random.default_rng(5)
    spec = ROBOT_MODELS["burger"]
    L = 0.05
    for _ in range(50):
        th = float(rng.uniform(-np.pi, np.pi))
        u_nom = rng.normal(scale=0.4, size=2)
        u, st = filter_velocity(
            u_nom, np.zeros((0, 2)), np.zeros(0), PARAMS, heading=th, v_max=spec.v_max, lateral_max=L * spec.w_max
        )
        assert not st.infeasible
        v, w = unicycle_command(u_nom, np.float64(th), L, spec.v_max, spec.w_max)
        np.testing.assert_allclose(u, control_point_velocity(v, w, np.float64(th), L), atol=1e-12)
        e = np.array([np.cos(th), np.sin(th)])
        assert abs(u @ e) <= spec.v_max + 1e-12
        assert abs(u @ np.array([-e[1], e[0]])) <= L * spec.w_max + 1e-12


def test_a_unicycle_boxed_in_by_its_limits_still_keeps_the_barrier() -> None:
    th, L, v_max, w_max = 0.0, 0.05, 0.2, 0.9
    rel = np.array([[-0.45, 0.05]])
    u, st = filter_velocity(
        np.array([-0.5, 0.3]), rel, np.array([0.4]), PARAMS, heading=th, v_max=v_max, lateral_max=L * w_max
    )
    ax, ay, b = safety.barrier_row(rel[:, 0], rel[:, 1], np.array([0.4]), PARAMS.gamma, PARAMS.share)
    assert ax[0] * u[0] + ay[0] * u[1] >= b[0] - 1e-12
    assert abs(u[0]) <= v_max + 1e-12 and abs(u[1]) <= L * w_max + 1e-12
    assert not st.infeasible and st.n_active >= 2


def test_a_holonomic_speed_limit_is_a_polygon_inside_the_disc() -> None:
    u, _ = filter_velocity(np.array([3.0, 4.0]), np.zeros((0, 2)), np.zeros(0), PARAMS, v_max=0.5)
    assert np.hypot(*u) <= 0.5 + 1e-12 and np.hypot(*u) >= 0.5 * np.cos(np.pi / safety.DISC_SIDES) - 1e-12


def test_squeezed_inside_the_clearance_the_agent_reports_it_and_closes_in_on_no_one() -> None:
    l_two = np.array([[-0.1, 0.0], [0.1, 0.0]])
    u, st = filter_velocity(np.array([1.0, 0.5]), l_two, np.full(2, 0.3), PARAMS)
    assert st.infeasible
    np.testing.assert_allclose(u, [0.0, 0.5], atol=1e-12)
    l_four = np.array([[-0.1, 0.0], [0.1, 0.0], [0.0, -0.1], [0.0, 0.1]])
    u, st = filter_velocity(np.array([1.0, 0.5]), l_four, np.full(4, 0.3), PARAMS)
    assert st.infeasible and u.tolist() == [0.0, 0.0]


def test_one_pair_inside_its_clearance_is_pushed_back_out() -> None:
    u, st = filter_velocity(np.array([0.0, 0.0]), np.array([[0.3, 0.0]]), np.array([0.4]), PARAMS)
    assert not st.infeasible and u[0] > 0.0


def test_held_steps_never_take_a_pair_inside_its_clearance() -> None:
    rng = np.random.default_rng(6)
    dt, d_clear = 0.01, 0.3
    for _ in range(5):
        p = rng.uniform(-1.0, 1.0, (8, 2))
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) + np.eye(8) * 9
        if d.min() <= d_clear:
            continue
        goal = -p[rng.permutation(8)]
        f = FleetFilter(SafetyParams(gamma=50.0), np.full((8, 8), d_clear))
        h_prev = None
        for _ in range(300):
            s = f.step(p, 2.0 * (goal - p), dt)
            f.commit(s)
            p = p + dt * s.u
            rel = p[:, None] - p[None]
            h = (rel**2).sum(-1) - d_clear**2 + np.eye(8) * 9
            assert h.min() >= 0.0
            if h_prev is not None:
                assert (h >= (1.0 - 50.0 * dt) * h_prev - 1e-12).all()
            h_prev = h


def head_on(params: SafetyParams, steps: int) -> tuple[np.ndarray, int]:
    """Two robots each heading for the other's start, their nominal velocity pointing straight through it."""
    p = np.array([[-1.0, 0.0], [1.0, 0.0]])
    goal = -p.copy()
    f = FleetFilter(params, np.full((2, 2), 0.4))
    dt, escapes = 0.01, 0
    for _ in range(steps):
        to_goal = goal - p
        dist = np.hypot(to_goal[:, 0], to_goal[:, 1])[:, None]
        s = f.step(p, 0.3 * to_goal / np.maximum(dist, 0.3), dt)
        f.commit(s)
        escapes += int(s.started.sum())
        p = p + dt * s.u
        assert np.hypot(*(p[0] - p[1])) >= 0.4
    return p, escapes


def test_robots_that_block_each_other_stop_without_the_escape_and_pass_with_it() -> None:
    stuck, n = head_on(SafetyParams(escape=False), 3000)
    assert n == 0 and np.hypot(*(stuck[0] - [1.0, 0.0])) > 1.0
    done, n = head_on(SafetyParams(), 3000)
    assert 1 <= n <= 4
    np.testing.assert_allclose(done, [[1.0, 0.0], [-1.0, 0.0]], atol=0.02)


def test_the_escape_turns_clockwise_and_is_bounded_in_time() -> None:
    np.testing.assert_allclose(
        safety.escape_nominal(np.float64(1.0), np.float64(0.0), np.pi / 2), (0.0, -1.0), atol=1e-15
    )
    stall, left, started = 0.0, 0.0, False
    for _ in range(49):
        stall, left, started = safety.escape_update(0.0, 0.3, True, stall, left, 0.01, 0.1, 0.02, 0.5, 2.0, 0.9)
        assert not started
    stall, left, started = safety.escape_update(0.0, 0.3, True, stall, left, 0.0100001, 0.1, 0.02, 0.5, 2.0, 0.9)
    assert started and left == 2.0
    steps = 0
    while left > 0.0:
        stall, left, started = safety.escape_update(0.0, 0.3, True, stall, left, 0.01, 0.1, 0.02, 0.5, 2.0, 0.9)
        steps += 1
        assert stall == 0.0 and not started
    assert steps in (200, 201)
    assert safety.escape_update(0.0, 0.3, False, 0.0, 1.5, 0.01, 0.1, 0.02, 0.5, 2.0, 0.9) == (0.0, 0.0, False)
    # the escape ends once the filter would let most of the unturned nominal velocity through
    assert safety.escape_update(0.28, 0.3, True, 0.0, 1.5, 0.01, 0.1, 0.02, 0.5, 2.0, 0.9) == (0.0, 0.0, False)
    assert safety.escape_update(0.2, 0.3, True, 0.0, 1.5, 0.01, 0.1, 0.02, 0.5, 2.0, 0.9) == (0.0, 1.49, False)


def test_the_held_command_moves_the_control_point_by_exactly_the_filtered_velocity() -> None:
    rng = np.random.default_rng(7)
    pose = np.column_stack((rng.normal(size=(40, 2)), rng.uniform(-np.pi, np.pi, 40)))
    u = rng.normal(scale=0.2, size=(40, 2))
    L, h = 0.05, 0.01
    v, w = safety.held_command(u[:, 0], u[:, 1], np.cos(pose[:, 2]), np.sin(pose[:, 2]), L, h)
    moved = control_point(integrate_unicycle(pose, v, w, h), L) - control_point(pose, L)
    np.testing.assert_allclose(moved, h * u, atol=1e-14)


def test_gamma_times_dt_and_the_sensing_range_are_checked() -> None:
    assert SafetyParams().problems(0.01, 0.39) == []
    probs = SafetyParams(gamma=25.0, sensing_range_m=0.3).problems(0.05, 0.39)
    assert [p.split(":")[0] for p in probs] == ["gamma", "sensing_range_m"]


_JIT: dict[Callable[..., Any], Any] = {}


def _same(f: Callable[..., Any], *args: Any) -> None:
    """``f`` and numba's compilation of that very function agree on ``args`` (outputs and written buffers)."""
    numba = pytest.importorskip("numba")
    import simfleet.batch.kernels.layout  # noqa: F401  (numba's form of agent.elementwise, as the kernels compile it)

    jit = _JIT.setdefault(f, numba.njit(f))
    a = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
    b = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
    np.testing.assert_array_equal(np.asarray(f(*a), dtype=float), np.asarray(jit(*b), dtype=float))
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)


def test_numba_compiles_the_hot_functions_and_gives_the_same_numbers() -> None:
    rng = np.random.default_rng(8)
    for _ in range(20):
        m = int(rng.integers(1, 12))
        ax, ay, b = random_rows(rng, m)
        buf = np.zeros(m + 16)
        ux, uy = (float(x) for x in rng.normal(size=2))
        _same(solve_qp, ux, uy, ax, ay, b, m, m // 2)
        _same(safety.barrier_row, float(rng.normal()), float(rng.normal()), 0.39, 5.0, 0.5)
        _same(safety.box_rows, 0.6, 0.8, 0.2, 0.045, buf, buf.copy(), buf.copy(), 2)
        _same(safety.disc_rows, 0.3, 16, buf, buf.copy(), buf.copy(), 0)
        _same(safety.escape_nominal, ux, uy, 1.2)
        _same(safety.escape_update, 0.01, 0.3, True, float(rng.uniform(0, 0.6)), 0.0, 0.01, 0.1, 0.02, 0.5, 2.0, 0.9)
        _same(safety.held_command, ux, uy, 0.6, -0.8, 0.05, 0.01)
        _same(safety.pair_clearance, 0.135, 0.05, 0.255, 0.05, 0.02)


@pytest.mark.parametrize("robot", ["holonomic", "burger"])
def test_two_agents_meeting_head_on_pass_each_other_and_reach_their_goals(robot: str) -> None:
    """Exactly symmetric: without a tie-breaker both would stop for good; the right-hand rule lets them pass."""
    L, dt, d_clear = 0.05, 0.01, 0.4
    unicycle = robot != "holonomic"
    spec = ROBOT_MODELS["burger"]
    pose = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, np.pi]])
    goal = np.array([[1.0, 0.0], [-1.0, 0.0]])
    f = FleetFilter(
        PARAMS,
        np.full((2, 2), d_clear),
        v_max=spec.v_max if unicycle else None,
        lateral_max=L * spec.w_max if unicycle else None,
    )
    escapes = 0
    for _ in range(4000):
        p = control_point(pose, L) if unicycle else pose[:, :2]
        to_goal = goal - p
        u_nom = 0.2 * to_goal / np.maximum(np.hypot(to_goal[:, 0], to_goal[:, 1]), 0.2)[:, None]
        s = f.step(p, u_nom, dt, pose[:, 2] if unicycle else None)
        f.commit(s)
        escapes += int(s.started.sum())
        if unicycle:
            v, w = safety.held_command(s.u[:, 0], s.u[:, 1], np.cos(pose[:, 2]), np.sin(pose[:, 2]), L, dt)
            pose = integrate_unicycle(pose, v, w, dt)
        else:
            pose = pose.copy()
            pose[:, :2] += dt * s.u
        p = control_point(pose, L) if unicycle else pose[:, :2]
        assert np.hypot(*(p[0] - p[1])) >= d_clear
    assert 1 <= escapes <= 4
    np.testing.assert_allclose(p, goal, atol=0.02)
