"""The batch simulator's compiled kernels on their own: the field (``kernels.field``) against ``agent.law`` and
``agent.kinematics`` on random states, one output step of the integrator (``kernels.step``) against Euler and Heun
on the law's field, its guards, and the network model's delay, loss and noise (``kernels.net``) on small cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.formation import Formation, load_formation
from agent.kinematics import control_point, unicycle_command
from agent.law import (
    agent_velocity,
    area_stiffness,
    edge_lengths,
    fleet_field,
    min_edge_gap,
    pair_coefficient_from_sinh,
    pair_sinh,
    pair_stiffness,
    plan,
)
from agent.safetyspec import SafetySpec
from simfleet.batch.engine import BatchSpec, NetworkSpec, kernel_batch
from simfleet.batch.kernels import field as kn
from simfleet.batch.kernels import layout
from simfleet.batch.kernels import net as knet
from simfleet.batch.kernels import step as ks
from simfleet.world.scenario import RobotSpec
from simfleet.world.starts import start_poses, trial_seeds

FORMATIONS = Path(__file__).resolve().parents[3] / "configs" / "formations"
ALL = ("hexagon", "rectangle", "square", "two-triangles", "pentagon")
UNICYCLE = RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)


def _formation(name: str) -> Formation:
    return load_formation(FORMATIONS / f"{name}.yaml")


def _starts(f: Formation, n: int, seed: int, near: int = 0) -> np.ndarray:
    """``n`` random start poses (pairs 1.5 delta apart at least), the first ``near`` of them close to the targets."""
    pose = start_poses("random", f, trial_seeds(seed, np.arange(n)))
    rng = np.random.default_rng(seed)
    pose[:near, :, :2] = f.targets + rng.normal(0.0, 0.02, (near, f.n_agents, 2))
    assert (min_edge_gap(pose[..., :2], f.law_graph()) > 0.2 * f.delta).all()
    return pose


def _batch(
    f: Formation, pose: np.ndarray, lanes: int = 16, seeds: np.ndarray | None = None, **spec: object
) -> layout.Batch:
    """The kernels' data of ``pose``; the law alone unless ``spec`` turns the safety filter on."""
    spec.setdefault("safety", SafetySpec(enabled=False))
    return kernel_batch(BatchSpec(formation=f, **spec), pose, seeds, lanes)  # type: ignore[arg-type]


def _agents(batch: layout.Batch, fld: int, n_trials: int) -> np.ndarray:
    """Per-agent field ``fld`` as (trials, N)."""
    a = batch.state.agents
    return a[:, fld].transpose(0, 2, 1).reshape(-1, a.shape[2])[:n_trials]


def _trials(batch: layout.Batch, scalar: int, n_trials: int) -> np.ndarray:
    return batch.state.trials[:, scalar].reshape(-1)[:n_trials]


def _evaluate(batch: layout.Batch) -> None:
    """One round of every block at its current state (as ``BatchSim.field``)."""
    h = layout.handle(batch)
    m = kn.open_field(h)
    kn.close_field(h, m)


def _output_step(batch: layout.Batch, step: int) -> None:
    """One output step of every running trial (as ``BatchSim.step``)."""
    h = layout.handle(batch)
    ks.advance(h, step)


def _stiffness(f: Formation, pts: np.ndarray, use_area: bool) -> np.ndarray:
    """Each agent's Jacobian bound (T, N): ``pair_stiffness`` of its edges and ``area_stiffness`` of its triplets."""
    g = f.law_graph()
    d = edge_lengths(pts, g)
    s = pair_sinh(d, g.edge_k, g.delta)
    per_edge = pair_stiffness(s, pair_coefficient_from_sinh(s, d, g.edge_k, g.edge_alpha), g.edge_k, g.edge_alpha)
    lam = np.zeros(pts.shape[:2])
    for e, (a, b) in enumerate(g.edges):
        lam[:, a] += per_edge[:, e]
        lam[:, b] += per_edge[:, e]
    if use_area:
        for m, tri in enumerate(g.triplets):
            for r in range(3):
                i, j, k = tri[r], tri[(r + 1) % 3], tri[(r + 2) % 3]
                ljk = pts[:, j] - pts[:, k]
                lam[:, i] += area_stiffness(ljk[:, 0], ljk[:, 1], g.tri_gain[m])
    return lam


def test_batches_of_any_size_and_formation_share_the_compiled_kernels() -> None:
    """The kernels see one type per model (robot, method, network), whatever the trials, lanes and formation."""

    def kernel_type(name: str, trials: int, lanes: int, **spec: object) -> object:
        f = _formation(name)
        return layout.handle(_batch(f, _starts(f, trials, seed=trials), lanes=lanes, **spec))._numba_type_

    for spec in ({}, {"method": "conventional"}, {"robot": UNICYCLE, "network": NetworkSpec(loss=0.1)}):
        want = kernel_type("hexagon", 64, 64, **spec)
        for name, trials, lanes in (("hexagon", 1, 1), ("square", 3, 2), ("pentagon", 100, 64)):
            assert kernel_type(name, trials, lanes, **spec) == want


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("method", ["proposed", "conventional"])
def test_field_equals_the_laws_fleet_field_on_random_states(name: str, method: str) -> None:
    f = _formation(name)
    pose = _starts(f, 50, seed=len(name), near=12)
    pts = pose[..., :2]
    batch = _batch(f, pose, method=method)
    ks.prepare(layout.handle(batch))
    _evaluate(batch)
    r = batch.round
    # the compiled law's sinh gives numpy's bits
    assert np.array_equal(r.sinh, pair_sinh(r.dist, r.view_k, f.law_graph().delta))
    got = np.stack((_agents(batch, layout.UX, 50), _agents(batch, layout.UY, 50)), axis=-1)
    want = fleet_field(pts, plan(f.law_graph(), use_area=method == "proposed"))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * float(np.abs(want).max()))
    np.testing.assert_allclose(
        _agents(batch, layout.STIFFNESS, 50), _stiffness(f, pts, method == "proposed"), rtol=1e-12, atol=0
    )
    gap = min_edge_gap(pts, f.law_graph())
    np.testing.assert_allclose(_trials(batch, layout.GAP, 50), gap, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(_trials(batch, layout.TRUE_GAP, 50), _trials(batch, layout.GAP, 50))


def _own_view(f: Formation, i: int, use_area: bool) -> tuple[list[int], list[tuple[int, int, int]]]:
    """Agent ``i``'s neighbours (edge indices) and its rotations (j, k, triplet index) of the triplets."""
    edges = [e for e, (a, b) in enumerate(f.edges.tolist()) if i in (a, b)]
    rots = []
    for m, tri in enumerate(f.triplets.tolist() if use_area else []):
        if i in tri:
            r = tri.index(i)
            rots.append((tri[(r + 1) % 3], tri[(r + 2) % 3], m))
    return edges, rots


@pytest.mark.parametrize("name", ["hexagon", "rectangle", "two-triangles"])
@pytest.mark.parametrize("method", ["proposed", "conventional"])
def test_measured_field_is_each_agents_law_on_what_it_received(name: str, method: str) -> None:
    f = _formation(name)
    n, trials = f.n_agents, 40
    pose = _starts(f, trials, seed=3 + len(name), near=10)
    pts = pose[..., :2]
    batch = _batch(f, pose, method=method, network=NetworkSpec(measured=True))
    ks.prepare(layout.handle(batch))
    heard = batch.state.heard
    np.testing.assert_array_equal(heard[0, 2, 1, :, 0], pts[0, 1])
    heard += np.random.default_rng(5).normal(0.0, 0.01, heard.shape)
    _evaluate(batch)
    got = np.stack((_agents(batch, layout.UX, trials), _agents(batch, layout.UY, trials)), axis=-1)
    # received[t, i, j]: what agent i holds of agent j in trial t
    received = heard.transpose(0, 4, 1, 2, 3).reshape(-1, n, n, 2)[:trials]
    use_area = method == "proposed"
    want = np.empty_like(got)
    view_gap = np.full(trials, np.inf)
    for i in range(n):
        edges, rots = _own_view(f, i, use_area)
        nbrs = [b if a == i else a for a, b in f.edges[edges].tolist()]
        tj, tk, tm = (np.array([r[c] for r in rots], dtype=int) for c in range(3))
        for t in range(trials):
            p, q = pts[t, i], received[t, i]
            want[t, i] = agent_velocity(
                p - q[nbrs], f.edge_k[edges], f.edge_alpha[edges], f.delta, p - q[tj], p - q[tk],
                f.tri_gain[tm], f.tri_area[tm],
            )  # fmt: skip
        d = np.hypot(*(pts[:, i, None] - received[:, i, nbrs]).transpose(2, 0, 1))
        view_gap = np.minimum(view_gap, d.min(axis=1) - f.delta)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * float(np.abs(want).max()))
    np.testing.assert_allclose(_trials(batch, layout.GAP, trials), view_gap, rtol=0, atol=1e-14)
    np.testing.assert_allclose(_trials(batch, layout.TRUE_GAP, trials), min_edge_gap(pts, f.law_graph()), atol=1e-14)


@pytest.mark.parametrize("robot", [RobotSpec(), UNICYCLE])
def test_rates_are_the_control_points_field_through_the_robots_kinematics(robot: RobotSpec) -> None:
    f = _formation("rectangle")
    trials = 40
    pose = _starts(f, trials, seed=11, near=10)
    batch = _batch(f, pose, robot=robot)
    ks.prepare(layout.handle(batch))
    _evaluate(batch)
    for b in range(batch.state.agents.shape[0]):
        kn.rates(batch.state, b, batch.robot)
    unicycle = robot.model == "unicycle"
    pts = control_point(pose, robot.L) if unicycle else pose[..., :2]
    np.testing.assert_allclose(_agents(batch, layout.PX, trials), pts[..., 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(_agents(batch, layout.PY, trials), pts[..., 1], rtol=0, atol=1e-15)
    u = np.stack((_agents(batch, layout.UX, trials), _agents(batch, layout.UY, trials)), axis=-1)
    np.testing.assert_allclose(u, fleet_field(pts, plan(f.law_graph())), rtol=1e-12, atol=1e-12)
    rate = np.stack([_agents(batch, c, trials) for c in (layout.DX, layout.DY, layout.DTH)], axis=-1)
    speed = _trials(batch, layout.SPEED, trials)
    if unicycle:
        th = pose[..., 2]
        v, w = unicycle_command(u, th, robot.L, robot.v_max, robot.w_max)
        np.testing.assert_allclose(rate, np.stack((v * np.cos(th), v * np.sin(th), w), axis=-1), rtol=1e-14, atol=1e-15)
        assert (np.abs(v) <= robot.v_max).all() and np.isclose(np.abs(v).max(), robot.v_max)
        np.testing.assert_allclose(_trials(batch, layout.TURN_RATE, trials), np.abs(w).max(axis=1), rtol=1e-15)
        np.testing.assert_allclose(speed, np.abs(v).max(axis=1) + robot.L * np.abs(w).max(axis=1), rtol=1e-14)
    else:
        np.testing.assert_array_equal(rate[..., :2], u)
        np.testing.assert_array_equal(rate[..., 2], 0.0)
        np.testing.assert_allclose(speed, np.hypot(u[..., 0], u[..., 1]).max(axis=1), rtol=1e-14)
    np.testing.assert_array_equal(
        _trials(batch, layout.STIFFNESS_MAX, trials), _agents(batch, layout.STIFFNESS, trials).max(axis=1)
    )
    np.testing.assert_array_equal(_trials(batch, layout.FINITE, trials), 1.0)


@pytest.mark.parametrize("order", [1, 2])
def test_one_output_step_is_an_euler_or_heun_step_of_the_laws_field(order: int) -> None:
    f = _formation("hexagon")
    trials, dt = 40, 0.01
    pose = _starts(f, trials, seed=2, near=trials)
    p0 = pose[..., :2]
    batch = _batch(f, pose, order=order, dt=dt)
    ks.prepare(layout.handle(batch))
    _output_step(batch, 0)
    fp = plan(f.law_graph())
    u0 = fleet_field(p0, fp)
    want = p0 + dt * u0 if order == 1 else p0 + 0.5 * dt * (u0 + fleet_field(p0 + dt * u0, fp))
    got = np.stack((_agents(batch, layout.X, trials), _agents(batch, layout.Y, trials)), axis=-1)
    one = _trials(batch, layout.SUBSTEPS, trials) == 1
    assert one.mean() > 0.8
    np.testing.assert_allclose(got[one], want[one], rtol=0, atol=1e-12)
    # the others took several bounded substeps of the same output step
    assert (_trials(batch, layout.SUBSTEPS, trials)[~one] > 1).all()
    np.testing.assert_allclose(got[~one], want[~one], rtol=0, atol=1e-3)
    np.testing.assert_array_equal(_trials(batch, layout.STATUS, trials), layout.OK)
    np.testing.assert_array_equal(_trials(batch, layout.MODE, trials), ks.READY)
    assert (_trials(batch, layout.REMAINING, trials) <= ks.REMAINING_EPS_S).all()
    # the smallest pair distance so far covers the start and the end of the step
    start = ((p0[:, :, None] - p0[:, None]) ** 2).sum(-1)
    end = ((got[:, :, None] - got[:, None]) ** 2).sum(-1)
    both = np.minimum(start, end) + np.where(np.eye(f.n_agents, dtype=bool), np.inf, 0.0)
    np.testing.assert_allclose(_trials(batch, layout.MIN_DIST2, trials), both.min(axis=(1, 2)), rtol=1e-12)


def test_substep_bound_is_the_tightest_of_stiffness_gap_and_turn() -> None:
    rem = 0.01
    assert ks.substep_bound(rem, 0.0, 1.0, 0.0, 0.0, False) == rem
    assert ks.substep_bound(rem, 400.0, 1.0, 0.0, 0.0, False) == ks.STIFF_LIMIT / 400.0
    h = ks.substep_bound(rem, 1.0, 1e-3, 1.0, 0.0, False)
    assert h == pytest.approx(ks.GAP_FRACTION * 1e-3 / 2.0, rel=1e-9)
    assert ks.substep_bound(rem, 1.0, 1.0, 0.0, 50.0, True) == pytest.approx(ks.MAX_TURN_RAD / 50.0, rel=1e-9)
    assert ks.substep_bound(rem, 1.0, 1.0, 0.0, 50.0, False) == rem


def test_a_trial_outside_the_domain_is_frozen_where_it_is_and_the_others_go_on() -> None:
    f = _formation("square")
    pose = _starts(f, 3, seed=4, near=3)
    a, b = f.edges[0]
    pose[1, b, :2] = pose[1, a, :2] + [0.5 * f.delta, 0.0]
    batch = _batch(f, pose, lanes=2)
    ks.prepare(layout.handle(batch))
    _output_step(batch, 0)
    status = _trials(batch, layout.STATUS, 3)
    np.testing.assert_array_equal(status, [layout.OK, layout.LEFT_DOMAIN, layout.OK])
    assert _trials(batch, layout.LEFT_AT, 3)[1] == 0
    x = _agents(batch, layout.X, 3)
    np.testing.assert_array_equal(x[1], pose[1, :, 0])
    assert (x[[0, 2]] != pose[[0, 2], :, 0]).any(axis=1).all()
    assert _trials(batch, layout.STATUS, 4)[3] == layout.PADDING
    _output_step(batch, 1)
    np.testing.assert_array_equal(_agents(batch, layout.X, 3)[1], pose[1, :, 0])


def test_a_received_position_inside_delta_freezes_the_trial_as_measured_inside() -> None:
    f = _formation("square")
    pose = _starts(f, 2, seed=6, near=2)
    # one output step of latency: nothing arrives during step 0, so the agents evaluate what prepare() put there
    batch = _batch(f, pose, lanes=2, network=NetworkSpec(latency_s=0.01))
    ks.prepare(layout.handle(batch))
    a, b = f.edges[0]
    batch.state.heard[0, a, b, :, 1] = pose[1, a, :2] + [0.0, 0.5 * f.delta]
    _output_step(batch, 0)
    np.testing.assert_array_equal(_trials(batch, layout.STATUS, 2), [layout.OK, layout.MEASURED_INSIDE])
    assert _trials(batch, layout.TRUE_GAP, 2)[1] > 0.0


# ---- the network model ----------------------------------------------------------------------------------------------
def _net_batch(lanes: int, network: NetworkSpec, seeds: list[int]) -> tuple[Formation, layout.Batch]:
    f = _formation("square")
    pose = np.repeat(f.targets[None], lanes, axis=0)
    pose = np.concatenate((pose, np.zeros((lanes, f.n_agents, 1))), axis=2)
    return f, _batch(f, pose, lanes=lanes, seeds=np.array(seeds, dtype=np.uint64), network=network)


def _send(batch: layout.Batch, sent: np.ndarray, step: int) -> None:
    """Agents at ``sent`` (N, 2, lanes) deliver their messages of ``step`` (block 0)."""
    batch.state.agents[0, layout.PX] = sent[:, 0]
    batch.state.agents[0, layout.PY] = sent[:, 1]
    knet.receive(batch.state, batch.network, 0, step)


def test_each_message_arrives_delay_steps_after_it_was_sent() -> None:
    lanes, delay = 3, 3
    _, batch = _net_batch(lanes, NetworkSpec(latency_s=0.01 * delay), [1, 2, 3])
    net, heard = batch.network, batch.state.heard
    assert net.delay_steps == delay and batch.state.history.shape[1] == delay + 1
    heard[:] = -7.0
    rng = np.random.default_rng(0)
    sent = rng.uniform(-1.0, 1.0, (12, heard.shape[1], 2, lanes))
    for k in range(len(sent)):
        _send(batch, sent[k], k)
        for r, s in zip(net.receivers, net.senders, strict=True):
            want = sent[k - delay, s] if k >= delay else np.full((2, lanes), -7.0)
            np.testing.assert_array_equal(heard[0, r, s], want)
    # no message of an agent to itself, nor along a pair that is not linked
    linked = np.zeros((heard.shape[1],) * 2, dtype=bool)
    linked[net.receivers, net.senders] = True
    assert (heard[0][~linked] == -7.0).all()


def test_a_lost_message_leaves_the_last_value_and_loss_follows_the_counter() -> None:
    lanes, loss = 4, 0.4
    _, batch = _net_batch(lanes, NetworkSpec(loss=loss), [11, 12, 13, 14])
    net, heard, n = batch.network, batch.state.heard, batch.state.heard.shape[1]
    rng = np.random.default_rng(1)
    lost = kept = 0
    for k in range(150):
        before = heard.copy()
        sent = rng.uniform(-1.0, 1.0, (n, 2, lanes))
        _send(batch, sent, k)
        for r, s in zip(net.receivers, net.senders, strict=True):
            for t in range(lanes):
                drop = knet.uniform01(batch.state.seeds[0, t], k, r * n + s, 0) < loss
                want = before[0, r, s, :, t] if drop else sent[s, :, t]
                np.testing.assert_array_equal(heard[0, r, s, :, t], want)
                lost += drop
                kept += not drop
    assert abs(lost / (lost + kept) - loss) < 0.03


@pytest.mark.parametrize("predict", ["none", "receipt", "stamp"])
@pytest.mark.parametrize("loss", [0.0, 0.5])
def test_prediction_moves_a_held_position_on_by_its_velocity_and_age(predict: str, loss: float) -> None:
    """Agents moving at constant velocities, 5 steps of latency: ``stamp`` sees where each sender is now (its age
    counted from sending), ``receipt`` where it was ``delay`` steps ago, through losses too (its age counted from
    arrival), ``none`` the held message as it came; a message older than the cap is predicted by the cap only."""
    lanes, delay, dt = 3, 5, 0.01
    net_spec = NetworkSpec(latency_s=delay * dt, loss=loss, predict=predict, predict_cap_s=0.08)  # type: ignore[arg-type]
    f, batch = _net_batch(lanes, net_spec, [5, 6, 7])
    net, heard, n = batch.network, batch.state.heard, f.n_agents
    assert batch.state.history.shape[1] == delay + (1 if predict == "none" else 2)
    batch.state.heard_msg[0, :, :, 4] = -1.0  # as prepare() leaves it: nothing held yet
    rng = np.random.default_rng(2)
    p0 = rng.uniform(-1.0, 1.0, (n, 2, lanes))
    vel = rng.uniform(-0.5, 0.5, (n, 2, lanes))
    held_since = np.full((n, n, lanes), -1)  # the step each link's held message was sent
    for k in range(40):
        _send(batch, p0 + vel * (k * dt), k)
        sent = k - delay
        for r, s in zip(net.receivers, net.senders, strict=True):
            for t in range(lanes):
                if sent >= 0 and not (loss and knet.uniform01(batch.state.seeds[0, t], sent, r * n + s, 0) < loss):
                    held_since[r, s, t] = sent
                k0 = held_since[r, s, t]
                if k0 < 0:
                    continue
                got = heard[0, r, s, :, t]
                if predict == "none":
                    want = p0[s, :, t] + vel[s, :, t] * (k0 * dt)
                elif k0 == 0:  # the first message carries no velocity: nothing drove before it
                    want = p0[s, :, t]
                elif predict == "stamp":
                    want = p0[s, :, t] + vel[s, :, t] * (k0 * dt + min((k - k0) * dt, 0.08))
                else:
                    want = p0[s, :, t] + vel[s, :, t] * (k0 * dt + min((k - k0 - delay) * dt, 0.08))
                np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    if loss:
        assert (held_since >= 0).sum() > 0


def test_noise_is_gaussian_with_the_given_deviation_per_coordinate() -> None:
    lanes, noise = 8, 0.01
    _, batch = _net_batch(lanes, NetworkSpec(noise_m=noise), list(range(100, 100 + lanes)))
    net, heard, n = batch.network, batch.state.heard, batch.state.heard.shape[1]
    sent = np.random.default_rng(2).uniform(-1.0, 1.0, (n, 2, lanes))
    errors = []
    for k in range(200):
        _send(batch, sent, k)
        errors.append(heard[0, net.receivers, :, :][np.arange(len(net.senders)), net.senders] - sent[net.senders])
    e = np.stack(errors).transpose(0, 1, 3, 2).reshape(-1, 2)
    assert len(e) == 200 * len(net.senders) * lanes
    assert (np.abs(e.mean(axis=0)) < 4.0 * noise / np.sqrt(len(e))).all()
    np.testing.assert_allclose(e.std(axis=0), noise, rtol=0.05)
    assert abs(np.corrcoef(e.T)[0, 1]) < 0.05


def test_lanes_receive_by_their_own_seed_and_a_frozen_trial_receives_nothing() -> None:
    lanes = 4
    _, batch = _net_batch(lanes, NetworkSpec(latency_s=0.02, loss=0.3, noise_m=0.01), [5, 6, 5, 7])
    heard, history, n = batch.state.heard, batch.state.history, batch.state.heard.shape[1]
    batch.state.trials[0, layout.STATUS, 1] = layout.LEFT_DOMAIN
    heard[:] = 0.0
    sent = np.random.default_rng(3).uniform(-1.0, 1.0, (n, 2))
    for k in range(30):
        _send(batch, np.repeat(sent[..., None], lanes, axis=2) + 0.01 * k, k)
    np.testing.assert_array_equal(heard[..., 0], heard[..., 2])
    assert (heard[..., 0] != 0.0).any() and (heard[..., 0] != heard[..., 3]).any()
    np.testing.assert_array_equal(heard[..., 1], 0.0)
    np.testing.assert_array_equal(history[..., 1], 0.0)
