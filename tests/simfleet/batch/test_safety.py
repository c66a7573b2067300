"""The safety filter in the batch simulator (``kernels.safety`` and the held substeps of ``kernels.step``): the compiled
filter against :class:`agent.safety.FleetFilter` on random states, no pair below its clearance over many random
starts, the same runs as ``simfleet.sim.engine`` with the filter on, lanes independent, and the settings checked."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agent.errors import ConfigError
from agent.formation import Formation, load_formation
from agent.kinematics import control_point_velocity, unicycle_command
from agent.safety import FleetFilter
from agent.safetyspec import SafetySpec
from simfleet.batch.engine import BatchSpec, kernel_batch
from simfleet.batch.kernels import layout
from simfleet.batch.kernels import safety as ksafe
from simfleet.batch.kernels import step as ks
from simfleet.batch.run import BatchRun, run_batch, shutdown_pool
from simfleet.experiments.groups import Group, records_of
from simfleet.sim.engine import run_scenario, summarize_run
from simfleet.world.scenario import RobotSpec, Scenario, load_scenario
from simfleet.world.starts import start_poses, trial_seeds

FORMATIONS = Path(__file__).resolve().parents[3] / "configs" / "formations"
UNICYCLE = RobotSpec(model="unicycle", L=0.05, v_max=0.2, w_max=0.9)


@pytest.fixture(autouse=True)
def _no_worker_processes_left() -> Iterator[None]:
    yield
    shutdown_pool()


def _formation(name: str) -> Formation:
    return load_formation(FORMATIONS / f"{name}.yaml")


def _lanes(a: np.ndarray) -> np.ndarray:
    """``[block, agent, lane]`` as ``[trial, agent]``."""
    return a.transpose(0, 2, 1).reshape(-1, a.shape[1])


@pytest.mark.parametrize("robot", ["holonomic", "holonomic-disc", "unicycle"])
def test_compiled_filter_gives_the_fleet_filters_velocities_and_clocks_on_random_states(robot: str) -> None:
    """Crowded random states (some pairs inside their clearance), random nominal velocities and deadlock clocks."""
    f = _formation("hexagon")
    rng = np.random.default_rng(len(robot))
    trials, n, lanes, h = 64, f.n_agents, 16, 0.004
    pose = np.concatenate((rng.uniform(-0.5, 0.5, (trials, n, 2)), rng.uniform(-np.pi, np.pi, (trials, n, 1))), axis=2)
    spec = BatchSpec(formation=f, robot=UNICYCLE if robot == "unicycle" else RobotSpec())
    batch = kernel_batch(spec, pose, None, lanes)
    disc = 0.3 if robot == "holonomic-disc" else np.inf
    batch = batch._replace(safety=batch.safety._replace(disc_v_max=disc))
    ks.prepare(layout.handle(batch))
    agents, guard = batch.state.agents, batch.state.guard
    agents[:, layout.UX] = rng.normal(0.0, 0.4, agents[:, layout.UX].shape)
    agents[:, layout.UY] = rng.normal(0.0, 0.4, agents[:, layout.UY].shape)
    clock = rng.uniform(0.0, 1.0, guard[:, layout.STALL_S].shape)
    guard[:, layout.STALL_S] = np.where(clock < 0.25, 0.498, 0.0)
    guard[:, layout.ESCAPE_LEFT_S] = np.where(clock > 0.75, 0.5, 0.0)
    stall0, left0 = _lanes(guard[:, layout.STALL_S]).copy(), _lanes(guard[:, layout.ESCAPE_LEFT_S]).copy()
    trials_ = batch.state.trials
    trials_[:, layout.ACTION] = ks.START
    trials_[:, layout.SUBSTEP] = h
    lane = batch.round.lane
    for b in range(agents.shape[0]):
        ksafe.nominal_and_blocked(agents, guard, b, batch.robot, batch.safety, lane)
        ksafe.hold_nominal(guard, trials_, b, ks.START)
        for t in range(lanes):
            for i in range(n):
                if guard[b, layout.BLOCKED, i, t] != 0.0:
                    ksafe.filter_agent(batch, b, i, t)
        lane[:] = 1.0
        ksafe.commit_block(batch, b, lane)

    pts = np.stack((_lanes(agents[:, layout.PX]), _lanes(agents[:, layout.PY])), axis=-1)
    field = np.stack((_lanes(agents[:, layout.UX]), _lanes(agents[:, layout.UY])), axis=-1)
    held = np.stack((_lanes(guard[:, layout.HELD_UX]), _lanes(guard[:, layout.HELD_UY])), axis=-1)
    params = spec.safety.params(spec.formation.n_agents, spec.unicycle)
    escapes = batch.state.trials[:, layout.ESCAPES].reshape(-1)
    seen = {"blocked": 0, "infeasible": 0, "escaping": 0, "started": 0}
    for k in range(trials):
        th = pose[k, :, 2]
        if robot == "unicycle":
            u_nom = control_point_velocity(*unicycle_command(field[k], th, UNICYCLE.L, 0.2, 0.9), th, UNICYCLE.L)
            ff = FleetFilter(params, np.full((n, n), spec.clearance), v_max=0.2, lateral_max=UNICYCLE.L * 0.9)
        else:
            u_nom = field[k]
            ff = FleetFilter(params, np.full((n, n), spec.clearance), v_max=None if np.isinf(disc) else disc)
        ff.stall_s, ff.escape_left_s = stall0[k], left0[k]
        want = ff.step(pts[k], u_nom, h, th if robot == "unicycle" else None)
        np.testing.assert_allclose(held[k], want.u, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(_lanes(guard[:, layout.BLOCKED])[k] != 0, want.blocked)
        np.testing.assert_array_equal(_lanes(guard[:, layout.INFEASIBLE])[k] != 0, want.infeasible)
        np.testing.assert_allclose(_lanes(guard[:, layout.STALL_S])[k], want.stall_s, rtol=0, atol=1e-15)
        np.testing.assert_allclose(_lanes(guard[:, layout.ESCAPE_LEFT_S])[k], want.escape_left_s, rtol=0, atol=1e-15)
        assert escapes[k] == want.started.sum()
        seen["blocked"] += int(want.blocked.sum())
        seen["infeasible"] += int(want.infeasible.sum())
        seen["escaping"] += int(want.escaping.sum())
        seen["started"] += int(want.started.sum())
    assert min(seen.values()) > 0, seen


def _success(spec: BatchSpec, run: BatchRun) -> int:
    idx = list(range(len(run.status)))
    return sum(r.success for r in records_of(Group("g", spec, "random"), run, idx, idx, 0.0, 0.0))


@pytest.mark.parametrize("robot", [RobotSpec(), UNICYCLE], ids=["holonomic", "unicycle"])
def test_no_pair_comes_below_its_clearance_over_random_hexagon_starts(robot: RobotSpec) -> None:
    """200 random starts, 30 s: with the law alone most trials bring some pair below delta, with the filter none.

    Success may cost a little (agents that stop each other away from the formation; measured 163 against 172 of 200
    holonomic, 154 against 166 unicycles): at most a tenth of the successes.
    """
    f = _formation("hexagon")
    seeds = trial_seeds(0, np.arange(200))
    pose = start_poses("random", f, seeds)
    on = BatchSpec(formation=f, robot=robot, duration=30.0)
    off = on.with_safety(False)
    with_filter = run_batch(on, pose, seeds, workers=1)
    law_alone = run_batch(off, pose, seeds, workers=1)
    assert (with_filter.min_clearance_margin >= 0.0).all()
    assert (with_filter.footprint_overlaps == 0).all()
    assert (with_filter.status == ks.OK).all()
    assert (law_alone.min_clearance_margin < 0.0).mean() > 0.5
    assert (law_alone.safety_active_steps == 0).all()
    assert with_filter.safety_active_steps.sum() > 0 and with_filter.deadlock_escapes.sum() > 0
    assert _success(on, with_filter) >= 0.9 * _success(off, law_alone)


def _random_trial(base: Scenario, seed: int) -> Scenario:
    pose = start_poses("random", base.formation, trial_seeds(0, np.array([seed])))[0]
    return dataclasses.replace(base, name=f"{base.name}-trial{seed}", start_pose=pose)


def _agreement_cases() -> list[Scenario]:
    fig3 = dataclasses.replace(load_scenario("fig3-hexagon-scattered"), duration=12.0)
    exp1 = dataclasses.replace(load_scenario("exp1-square-line"), duration=12.0)
    burgers = dataclasses.replace(exp1, robot=exp1.robot.model_copy(update={"turtlebot3": "burger"}))
    uni = dataclasses.replace(fig3, robot=UNICYCLE)
    return [
        fig3,
        fig3.with_method("conventional"),
        exp1,
        burgers,
        _random_trial(fig3, 3),
        _random_trial(fig3, 11),
        _random_trial(uni, 5),
        _random_trial(fig3.with_method("conventional"), 7),
    ]


@pytest.mark.parametrize("sc", _agreement_cases(), ids=lambda sc: f"{sc.name}-{sc.method}-{sc.robot.model}")
def test_batch_and_single_scenario_simulator_run_the_same_trial_with_the_filter_on(sc: Scenario) -> None:
    ref = run_scenario(sc)
    want = summarize_run(ref)
    spec = BatchSpec.from_scenario(sc)
    run = run_batch(spec, sc.start_pose[None], sample_every=1, record=True)
    assert run.trajectory is not None
    assert run.trajectory[:, 0].shape == ref.points.shape
    assert np.abs(run.trajectory[:, 0] - ref.points).max() < 1e-9
    (rec,) = records_of(Group("g", spec, "given"), run, [0], [0], 0.0, 0.0)  # type: ignore[arg-type]
    assert rec.outcome == want.outcome
    assert run.substeps[0] == ref.substeps
    assert run.safety_active_steps[0] == ref.safety_active_steps
    assert run.safety_infeasible_steps[0] == ref.safety_infeasible_steps
    assert run.deadlock_escapes[0] == ref.deadlock_escapes
    assert run.footprint_overlaps[0] == want.footprint_overlaps
    assert want.min_clearance_margin_m is not None
    assert abs(run.min_clearance_margin[0] - want.min_clearance_margin_m) < 1e-9


def test_a_trial_alone_equals_the_same_trial_in_a_batch_with_the_filter_on() -> None:
    f = _formation("hexagon")
    seeds = trial_seeds(1, np.arange(70))
    pose = start_poses("random", f, seeds)
    for method, robot in (("proposed", UNICYCLE), ("conventional", RobotSpec())):
        spec = BatchSpec(formation=f, method=method, robot=robot, duration=6.0)  # type: ignore[arg-type]
        full = run_batch(spec, pose, seeds, workers=1)
        assert full.safety_active_steps.sum() > 0
        for t in (0, 63, 64, 69):
            alone = run_batch(spec, pose[t : t + 1], seeds[t : t + 1])
            np.testing.assert_array_equal(alone.final_pose[0], full.final_pose[t])
            assert alone.substeps[0] == full.substeps[t]
            assert alone.safety_active_steps[0] == full.safety_active_steps[t]
            assert alone.deadlock_escapes[0] == full.deadlock_escapes[t]
            assert alone.min_clearance_margin[0] == full.min_clearance_margin[t]


def test_the_filters_settings_are_checked_against_the_batch() -> None:
    f = _formation("square")
    with pytest.raises(ConfigError, match=r"order: 2 needs the safety filter off"):
        BatchSpec(formation=f, order=2)
    with pytest.raises(ConfigError, match=r"safety\.gamma: gamma \* dt"):
        BatchSpec(formation=f, dt=0.2, safety=SafetySpec(gamma=10.0))
    with pytest.raises(ConfigError, match=r"safety\.sensing_range_m"):
        BatchSpec(formation=f, safety=SafetySpec(sensing_range_m=0.1))
    assert BatchSpec(formation=f, order=2, safety=SafetySpec(enabled=False)).order == 2
