"""The single-scenario simulator: paper outcomes, stability at the barrier, domain exits, determinism."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agent.formation import build_formation
from agent.law import edge_lengths
from simfleet.sim.engine import run_scenario, summarize_run
from simfleet.sim.summary import summarize
from simfleet.world.scenario import BaselineSpec, RandomStart, Scenario, build_scenario, load_scenario, random_positions


def outcome(sc: Scenario) -> str:
    r = run_scenario(sc)
    return summarize(
        scenario=sc.name, method=sc.method, robot_model=sc.robot.model, formation=sc.formation, t=r.t, points=r.points
    ).outcome


@pytest.mark.parametrize("name", ["fig6-hexagon-line", "fig8-square-line", "fig9-two-triangles-folded"])
def test_proposed_forms_the_paper_patterns_and_the_baseline_fails(name: str) -> None:
    sc = load_scenario(name)
    sc = dataclasses.replace(sc, duration=12.0)
    assert outcome(sc.with_method("proposed")) == "formed"
    plain = dataclasses.replace(sc.with_method("conventional"), baseline=BaselineSpec(relabel=False))
    assert outcome(plain) in ("not_formed", "folded")


def test_near_barrier_start_is_stable_where_fixed_step_euler_blows_up() -> None:
    form = build_formation({"name": "tri", "agents": 3, "targets": [[0.0, 0.0], [1.0, 0.0], [0.5, 0.866]]})
    start = [[0.0, 0.0], [0.2005, 0.0], [0.5, 0.866]]
    sc = build_scenario(
        {"name": "near", "formation": form.to_spec(), "start": {"positions": start}, "duration": 5.0},
        "near.yaml",
    )
    r = run_scenario(sc)
    assert not r.left_domain and np.isfinite(r.points).all()
    assert (edge_lengths(r.points, form.law_graph()) > form.delta).all()
    from agent.law import fleet_field, plan

    p = np.asarray(start, dtype=float)
    fp = plan(form.law_graph())
    with np.errstate(all="ignore"):
        for _ in range(500):
            p = p + 0.01 * fleet_field(p, fp)
    assert not (np.isfinite(p).all() and (edge_lengths(p, form.law_graph()) > form.delta).all())


def test_runs_are_deterministic() -> None:
    sc = dataclasses.replace(load_scenario("fig3-hexagon-scattered"), duration=3.0)
    np.testing.assert_array_equal(run_scenario(sc).points, run_scenario(sc).points)


@pytest.mark.parametrize("n", [3, 12, 30])
def test_formations_from_target_points_are_reached_from_random_starts(n: int) -> None:
    rng_targets = random_positions(
        n,
        RandomStart(seed=n, low=(-0.4 * n**0.5, -0.4 * n**0.5), high=(0.4 * n**0.5, 0.4 * n**0.5), min_separation=0.45),
        0.2,
    )
    form = build_formation({"name": f"rand{n}", "agents": n, "targets": rng_targets.tolist()})
    spec = {
        "name": f"rand{n}",
        "formation": form.to_spec(),
        "start": {"random": {"seed": 100 + n, "low": [-0.6 * n**0.5] * 2, "high": [0.6 * n**0.5] * 2}},
        "duration": 40.0,
        "dt": 0.02,
    }
    assert outcome(build_scenario(spec, f"rand{n}.yaml")) == "formed"


def test_baseline_domain_check_follows_the_relabeled_slots() -> None:
    from simfleet.sim.engine import _Dynamics

    sc = load_scenario("fig8-square-line").with_method("conventional")
    dyn = _Dynamics(dataclasses.replace(sc, robot=sc.robot.model_copy(update={"model": "holonomic"})))
    state = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.1, 0.0, 0.0]])
    assert dyn.gap(state) > 0.0
    dyn.slot_of = np.array([2, 0, 3, 1])
    assert dyn.gap(state) < 0.0


def test_a_scenario_with_a_reshape_switches_every_agent_at_its_time_and_forms_the_new_shape() -> None:
    sc = dataclasses.replace(load_scenario("fig7-rectangle-to-hexagon-live"), duration=10.0)
    assert sc.reshape_to is not None and sc.reshape_at_s == 5.0
    res = run_scenario(sc)
    assert res.reshaped_at_s == 5.0 and res.final_formation is sc.reshape_to
    stay = run_scenario(dataclasses.replace(sc, reshape_to=None, reshape_at_s=None))
    assert stay.reshaped_at_s is None and stay.final_formation is sc.formation
    k = int(np.flatnonzero(res.t >= 5.0)[0])
    np.testing.assert_array_equal(res.points[: k + 1], stay.points[: k + 1])  # the same run up to the switch
    assert not np.allclose(res.points[-1], stay.points[-1], atol=0.05)  # then another shape
    s = summarize_run(res).model_dump()
    assert s["outcome"] == "formed" and s["reshape"] == {"version": 1, "at_s": 5.0, "formation": "hexagon"}
    v0, v1 = s["versions"]
    assert (v0["formation"], v0["converged"], v1["formation"], v1["converged"]) == ("rectangle", True, "hexagon", True)
    assert v1["from_s"] == 5.0 and v1["min_pair_distance"] >= sc.clearance
