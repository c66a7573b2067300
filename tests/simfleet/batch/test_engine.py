"""The batch simulator: same field as agent.law, same trajectories as simfleet.sim.engine, trial-by-trial determinism,
the domain guards and the network model."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agent.baseline import relabel, relabel_batch
from agent.errors import ConfigError, DomainError
from agent.formation import Formation, load_formation
from agent.kinematics import control_point
from agent.law import fleet_field, min_edge_gap, plan
from agent.safetyspec import SafetySpec
from simfleet.batch.engine import BatchSim, BatchSpec, NetworkSpec
from simfleet.batch.kernels import net as kernels_net
from simfleet.batch.kernels import step as kernels_step
from simfleet.batch.run import MIN_SPLIT_TRIALS, run_batch, shutdown_pool
from simfleet.sim.engine import run_scenario
from simfleet.world.scenario import RandomStart, RobotSpec, load_scenario, random_positions

FORMATIONS = Path(__file__).resolve().parents[3] / "configs" / "formations"
PAPER = ("hexagon", "rectangle", "square", "two-triangles")


@pytest.fixture(autouse=True)
def _no_worker_processes_left() -> Iterator[None]:
    """run_batch keeps its worker processes between batches; a test ends them."""
    yield
    shutdown_pool()


def _formation(name: str) -> Formation:
    return load_formation(FORMATIONS / f"{name}.yaml")


def _random_poses(f: Formation, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = np.array(
        [random_positions(f.n_agents, RandomStart(seed=int(s)), f.delta) for s in rng.integers(1 << 30, size=n)]
    )
    return np.concatenate((pts, rng.uniform(-np.pi, np.pi, (n, f.n_agents, 1))), axis=2)


@pytest.mark.parametrize("name", PAPER)
@pytest.mark.parametrize("method", ["proposed", "conventional"])
@pytest.mark.parametrize("measured", [False, True])
def test_batch_field_equals_fleet_field(name: str, method: str, measured: bool) -> None:
    f = _formation(name)
    poses = _random_poses(f, 150, seed=len(name))
    near = f.targets + np.random.default_rng(1).normal(0.0, 0.02, (40, f.n_agents, 2))
    poses[:40, :, :2] = near
    pts = poses[..., :2]
    assert (min_edge_gap(pts, f.law_graph()) > 0).all()
    spec = BatchSpec(formation=f, method=method, network=NetworkSpec(measured=measured))  # type: ignore[arg-type]
    got = BatchSim(spec, poses, block=64).field()
    want = fleet_field(pts, plan(f.law_graph(), use_area=method == "proposed"))
    scale = np.abs(want).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * float(scale.max()))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-13)


def test_unicycle_field_is_taken_at_the_control_points() -> None:
    f = _formation("square")
    poses = _random_poses(f, 20, seed=4)
    spec = BatchSpec(formation=f, robot=RobotSpec(model="unicycle", L=0.05))
    pts = control_point(poses, 0.05)
    np.testing.assert_allclose(
        BatchSim(spec, poses).field(), fleet_field(pts, plan(f.law_graph())), rtol=1e-12, atol=1e-13
    )


# Integrator comparison with simfleet.sim.engine (classical RK4 substeps): Heun substeps (order 2) stay within 2 mm of
# it over whole trajectories of the paper's scenarios, explicit Euler (order 1, the fast default) within 2.5 cm;
# both end within 5 mm (measured: 1.2e-3 and 1.6e-2 m at most, see docs/experiments.md).
@pytest.mark.parametrize(
    ("scenario", "method"),
    [
        ("fig3-hexagon-scattered", "proposed"),
        ("fig3-hexagon-scattered", "conventional"),
        ("fig6-hexagon-line", "conventional"),
        ("fig9-two-triangles-folded", "proposed"),
        ("exp1-square-line", "proposed"),
    ],
)
@pytest.mark.parametrize(("order", "bound"), [(2, 2e-3), (1, 2.5e-2)])
def test_trajectories_match_the_single_scenario_simulator(scenario: str, method: str, order: int, bound: float) -> None:
    sc = dataclasses.replace(load_scenario(scenario).with_method(method), duration=12.0)  # type: ignore[arg-type]
    ref = run_scenario(sc.with_safety(False))
    assert not ref.left_domain
    run = run_batch(
        BatchSpec.from_scenario(sc, order=order, safety=False), sc.start_pose[None], sample_every=1, record=True
    )
    assert run.trajectory is not None
    traj = run.trajectory[:, 0]
    assert traj.shape == ref.points.shape
    dev = np.abs(traj - ref.points).max(axis=(1, 2))
    assert dev.max() < bound
    assert dev[-1] < 5e-3
    assert run.status[0] == kernels_step.OK
    np.testing.assert_allclose(run.t, ref.t)


def test_a_trial_alone_equals_the_same_trial_in_a_batch() -> None:
    f = _formation("hexagon")
    poses = _random_poses(f, 150, seed=7)
    seeds = np.arange(1000, 1150, dtype=np.uint64)
    for method in ("proposed", "conventional"):
        spec = BatchSpec(
            formation=f,
            method=method,
            duration=3.0,
            network=NetworkSpec(latency_s=0.03, loss=0.2, noise_m=0.002),
        )
        full = run_batch(spec, poses, seeds, chunk=100, workers=2)
        for t in (0, 63, 64, 149):
            alone = run_batch(spec, poses[t : t + 1], seeds[t : t + 1])
            np.testing.assert_array_equal(alone.final_pose[0], full.final_pose[t])
            # the shape error is a metric of the poses, computed over the whole block at once: its last bits may
            # follow the block's size (numpy's kernels and BLAS), the poses' may not
            np.testing.assert_allclose(alone.shape_error[0], full.shape_error[t], rtol=1e-12, atol=1e-15)
            assert alone.substeps[0] == full.substeps[t]


def test_fewer_trials_than_a_chunk_per_worker_are_shared_out_with_the_same_results() -> None:
    f = _formation("hexagon")
    poses = _random_poses(f, 2 * MIN_SPLIT_TRIALS + 8, seed=9)
    seeds = np.arange(len(poses), dtype=np.uint64)
    spec = BatchSpec(formation=f, duration=1.0, network=NetworkSpec(latency_s=0.03, loss=0.2))
    alone = run_batch(spec, poses, seeds, workers=1)
    shared = run_batch(spec, poses, seeds, workers=2)
    np.testing.assert_array_equal(shared.final_pose, alone.final_pose)
    np.testing.assert_array_equal(shared.substeps, alone.substeps)


def test_starts_inside_the_domain_boundary_are_refused() -> None:
    f = _formation("hexagon")
    poses = _random_poses(f, 5)
    a, b = f.edges[0]
    poses[3, b, :2] = poses[3, a, :2] + [f.delta * 0.5, 0.0]
    with pytest.raises(DomainError, match=r"trial 3: start has agents"):
        BatchSim(BatchSpec(formation=f), poses)
    with pytest.raises(DomainError, match=r"trial 3"):
        run_batch(BatchSpec(formation=f, duration=0.1), poses)


def test_trials_that_leave_the_domain_are_flagged_and_frozen_not_nan() -> None:
    """The law alone: half a second of latency drives a connected pair into delta (the safety filter, which sees the
    true positions, keeps that pair apart: the same trial with it on stays in the domain)."""
    f = _formation("square")
    spec = BatchSpec(formation=f, duration=10.0, network=NetworkSpec(latency_s=0.5), safety=SafetySpec(enabled=False))
    line = np.zeros((2, 4, 3))
    line[:, :, 0] = [0.0, 3.0, 6.0, 9.0]
    line[1, :, 0] *= 0.2
    line[1, :, 0] += [0.0, 0.1, 0.2, 0.3]
    run = run_batch(spec, line, np.array([1, 2], dtype=np.uint64))
    assert run.status[0] == kernels_step.LEFT_DOMAIN
    assert 0.0 < run.left_at_s[0] < spec.duration
    assert np.isfinite(run.final_points).all() and np.isfinite(run.shape_error).all()
    assert (min_edge_gap(run.final_points, f.law_graph()) > 0).all()
    frozen = run.shape_error[0, run.t > run.left_at_s[0] + 0.2]
    np.testing.assert_array_equal(frozen, frozen[0])
    safe = run_batch(spec.with_safety(True), line[:1], np.array([1], dtype=np.uint64))
    assert safe.status[0] == kernels_step.OK and safe.min_clearance_margin[0] >= 0.0
    noisy = BatchSpec(formation=f, duration=2.0, network=NetworkSpec(noise_m=0.3))
    start = np.repeat(np.concatenate((f.targets, np.zeros((4, 1))), axis=1)[None], 4, axis=0)
    run = run_batch(noisy, start, np.arange(5, 9, dtype=np.uint64))  # 0.3 m of noise: some see a pair inside delta
    assert set(run.status) <= {kernels_step.OK, kernels_step.MEASURED_INSIDE}
    assert kernels_step.MEASURED_INSIDE in run.status
    assert np.isfinite(run.final_points).all()


def test_latency_delivers_positions_so_many_steps_late() -> None:
    f = _formation("square")
    spec = BatchSpec(formation=f, duration=1.0, network=NetworkSpec(latency_s=0.05))
    sim = BatchSim(spec, _random_poses(f, 3, seed=2))
    history = [sim.points]
    for _ in range(20):
        sim.step()
        history.append(sim.points)
    delay = spec.delay_steps
    assert delay == 5
    # after step k (0-based) an agent holds its neighbour's position at the start of step k - delay
    k = sim.step_index - 1
    net = sim.batch.network
    for r, s in zip(net.receivers, net.senders, strict=True):
        held = sim.state.heard[0, r, s, :, :3].T
        np.testing.assert_array_equal(held, history[k - delay][:, s])


def test_loss_drops_about_that_fraction_of_messages_and_holds_the_last_value() -> None:
    f = _formation("square")
    spec = BatchSpec(formation=f, duration=1.0, network=NetworkSpec(loss=0.3))
    sim = BatchSim(spec, _random_poses(f, 64, seed=3))
    updates = stale = 0
    heard, net = sim.state.heard, sim.batch.network
    prev = heard.copy()
    for _ in range(40):
        sim.step()
        for r, s in zip(net.receivers, net.senders, strict=True):
            changed = np.any(heard[0, r, s] != prev[0, r, s], axis=0)
            updates += int(changed.sum())
            stale += int((~changed).sum())
        prev = heard.copy()
    # a lost message leaves the held value exactly as it was (not zeroed, not NaN): about 30% of link-steps
    assert np.isfinite(heard).all()
    assert abs(stale / (updates + stale) - 0.3) < 0.03


def test_counter_random_numbers_are_uniform_and_depend_on_their_counter_only() -> None:
    u = np.array([kernels_net.uniform01(np.uint64(9), step, 3, 0) for step in range(20000)])
    assert abs(u.mean() - 0.5) < 0.01 and u.min() >= 0.0 and u.max() < 1.0
    assert kernels_net.uniform01(np.uint64(9), 5, 3, 0) == u[5]
    assert kernels_net.uniform01(np.uint64(10), 5, 3, 0) != u[5]


def test_unicycle_commands_saturate() -> None:
    """The law alone (the filter's held commands may pass the limits by a fraction of order ``w h``)."""
    f = _formation("square")
    robot = RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)
    spec = BatchSpec(formation=f, robot=robot, duration=2.0, safety=SafetySpec(enabled=False))
    sim = BatchSim(spec, _random_poses(f, 8, seed=5))
    before = sim.pose
    sim.step()
    after = sim.pose
    step_len = np.hypot(*(after[..., :2] - before[..., :2]).transpose(2, 0, 1))
    turn = np.abs(np.angle(np.exp(1j * (after[..., 2] - before[..., 2]))))
    assert step_len.max() <= 0.2 * spec.dt * (1 + 1e-9)
    assert turn.max() <= 0.9 * spec.dt * (1 + 1e-9)
    assert step_len.max() > 0.19 * spec.dt


def test_relabel_batch_matches_relabel_per_fleet() -> None:
    f = _formation("hexagon")
    pts = _random_poses(f, 200, seed=8)[..., :2]
    want = np.array([relabel(p, f.targets) for p in pts])
    np.testing.assert_array_equal(relabel_batch(pts, f.targets), want)


def test_network_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="loss"):
        NetworkSpec(loss=1.0)
    with pytest.raises(ConfigError, match="latency"):
        NetworkSpec(latency_s=-0.1)
    with pytest.raises(ConfigError, match="order"):
        BatchSpec(formation=_formation("square"), order=3)
    with pytest.raises(ConfigError, match="predict: 'kalman' is not one of none, receipt, stamp"):
        NetworkSpec(predict="kalman")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="predict_cap_s"):
        NetworkSpec(predict="stamp", predict_cap_s=-1.0)


@pytest.mark.parametrize("method", ["proposed", "conventional"])
def test_prediction_changes_nothing_where_every_message_is_fresh_and_something_where_it_is_not(method: str) -> None:
    """No latency, no loss: every age is 0, so predicting (either way) is the plain measured model bit for bit
    (the conventional method's relabelings permute the held messages too); with latency, ``stamp`` moves on."""
    f = _formation("square")
    pose = _random_poses(f, 12, seed=3)
    seeds = np.arange(12, dtype=np.uint64)

    def run(**net: object) -> object:
        spec = BatchSpec(formation=f, method=method, duration=4.0, network=NetworkSpec(measured=True, **net))  # type: ignore[arg-type]
        return run_batch(spec, pose, seeds, workers=1)

    plain = run()
    for predict in ("receipt", "stamp"):
        got = run(predict=predict)
        np.testing.assert_array_equal(got.final_points, plain.final_points)  # type: ignore[attr-defined]
    late, late_stamp = run(latency_s=0.05), run(latency_s=0.05, predict="stamp")
    assert not np.array_equal(late.final_points, late_stamp.final_points)  # type: ignore[attr-defined]


def test_a_trial_needing_endless_substeps_is_flagged_instead_of_crawling() -> None:
    # saturated unicycles (conventional method) that the law pushes apart faster than they can move: a trial
    # of a Monte-Carlo run that otherwise took over a million substeps
    f = _formation("square")
    robot = RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)
    spec = BatchSpec(formation=f, method="conventional", robot=robot, duration=3.0)
    start = np.array(
        [
            [0.11786858461869487, -0.05984176419774001, 3.113754355915348],
            [0.8678008630373759, 0.7098099594929321, 0.27526461902657084],
            [-0.7451333303421985, -0.773880516628975, -1.963980241272773],
            [0.18118701419739658, -0.44263919688266373, 1.141265319237509],
        ]
    )
    run = run_batch(spec, start[None])
    assert run.status[0] == kernels_step.SUBSTEP_LIMIT
    assert kernels_step.STATUS_NAMES[kernels_step.SUBSTEP_LIMIT] == "substep_limit"
    assert run.substeps[0] < 50 * kernels_step.MAX_SUBSTEPS_PER_STEP
    assert np.isfinite(run.final_points).all()
