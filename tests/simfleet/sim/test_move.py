"""A moving formation in ``triform sim``: the leader's feed-forward moves the shape without bending it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.errors import ConfigError
from simfleet.batch.engine import BatchSpec
from simfleet.sim.engine import run_scenario, summarize_run
from simfleet.world.scenario import build_scenario, load_scenario

SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


def scenario(move: dict[str, Any], robot: dict[str, Any] | None = None, duration: float = 20.0) -> dict[str, Any]:
    return {
        "name": "moving-square",
        "formation": "square",
        "robot": robot or {"model": "holonomic"},
        "start": {"positions": SQUARE},
        "move": move,
        "duration": duration,
        "dt": 0.01,
    }


def test_a_holonomic_square_moves_as_a_rigid_body_and_its_centroid_follows_the_leader() -> None:
    data = scenario({"velocity": [0.2, 0.1]}, duration=10.0)
    data["start"] = {"positions": [[0.0, 0.0], [1.2, 0.1], [1.0, 1.1], [-0.1, 0.9]]}
    res = run_scenario(build_scenario(data, "t.yaml"))
    still = run_scenario(build_scenario({k: v for k, v in data.items() if k != "move"}, "t.yaml"))
    s = summarize_run(res)
    assert s.safety_active_steps == 0  # a start the filter lets be: where it bends one robot, the shape's drift bends
    moved = res.points[-1].mean(axis=0) - res.points[0].mean(axis=0)
    np.testing.assert_allclose(moved, [2.0, 1.0], atol=1e-9)
    shape = res.points - res.points.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(shape, still.points - still.points.mean(axis=1, keepdims=True), atol=1e-9)
    assert s.outcome == "formed" and s.convergence_time_s == summarize_run(still).convergence_time_s
    assert s.move_max_centroid_lag_m is not None and s.move_max_centroid_lag_m < 1e-9


def test_the_square_of_experiment_1_forms_then_follows_a_3_m_path_within_the_documented_bound(tmp_path: Path) -> None:
    sc = load_scenario("move-square-path")
    assert sc.reference is not None and sc.reference.length_m == pytest.approx(3.0)
    s = summarize_run(run_scenario(sc))
    assert s.outcome == "formed" and s.footprint_overlaps == 0
    assert s.min_clearance_margin_m is not None and s.min_clearance_margin_m > 0.0
    # docs/moving.md states 2 mm of shape error and 1 cm of lag for this scenario
    assert s.move_max_shape_error_m is not None and s.move_max_shape_error_m < 0.002
    assert s.move_max_centroid_lag_m is not None and s.move_max_centroid_lag_m < 0.01


def test_a_leader_faster_than_the_robots_or_without_a_way_is_refused_in_one_line_each() -> None:
    robot = {"model": "unicycle", "L": 0.05, "v_max": 0.2, "w_max": 0.9}
    with pytest.raises(ConfigError) as err:
        build_scenario(scenario({"path": [[0, 0], [1, 0]], "speed_mps": 0.3}, robot), "t.yaml")
    assert err.value.problems == [
        "move: the leader's 0.3 m/s is not below robot.v_max 0.2 m/s (the robots could not keep up and shape at once)"
    ]
    for move in ({"path": [[0, 0], [1, 0]]}, {"velocity": [0, 0]}, {"path": [[1, 1], [1, 1]], "speed_mps": 0.1}, {}):
        with pytest.raises(ConfigError) as err:
            build_scenario(scenario(move), "t.yaml")
        assert len(err.value.problems) == 1 and err.value.problems[0].startswith("move"), err.value.problems


def batch_trajectory(sc: Any, safety: bool | None = None) -> tuple[Any, Any]:
    """(t, control points (T, N, 2)) of ``sc``'s start run alone in the batch simulator, every step sampled."""
    from simfleet.batch.run import run_batch

    run = run_batch(BatchSpec.from_scenario(sc, safety=safety), sc.start_pose[None], sample_every=1, record=True)
    assert run.trajectory is not None
    return run.t, run.trajectory[:, 0]


def test_in_the_batch_simulator_a_holonomic_square_moves_as_a_rigid_body_too() -> None:
    data = scenario({"velocity": [0.2, 0.1]}, duration=10.0)
    data["start"] = {"positions": [[0.0, 0.0], [1.3, 0.1], [1.0, 1.2], [-0.2, 0.9]]}
    sc = build_scenario(data, "t.yaml")
    ref = BatchSpec.from_scenario(sc).reference
    assert ref is not None and sc.reference is not None and ref.length_m == sc.reference.length_m
    _, moving = batch_trajectory(sc, safety=False)
    _, still = batch_trajectory(build_scenario({k: v for k, v in data.items() if k != "move"}, "t.yaml"), safety=False)
    np.testing.assert_allclose(moving[-1].mean(axis=0) - moving[0].mean(axis=0), [2.0, 1.0], atol=1e-9)
    shape = moving - moving.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(shape, still - still.mean(axis=1, keepdims=True), atol=1e-9)


def test_the_batch_simulator_leads_the_square_of_experiment_1_along_its_path_within_the_documented_bound() -> None:
    from agent.metrics import shape_error
    from simfleet.sim.summary import move_metrics

    sc = load_scenario("move-square-path")
    assert sc.reference is not None and sc.safety.enabled
    t, points = batch_trajectory(sc)
    tol = BatchSpec.from_scenario(sc).shape_tol
    m = move_metrics(t, points, sc.reference, shape_error(points, sc.formation.targets), tol)
    # docs/moving.md states 2 mm of shape error and 1 cm of lag for this scenario, in sim and in the batch
    assert m["move_max_shape_error_m"] is not None and m["move_max_shape_error_m"] < 0.002, m
    assert m["move_max_centroid_lag_m"] < 0.01, m
    ref = run_scenario(sc)
    assert float(np.abs(points[-1] - ref.points[-1]).max()) < 0.02  # Euler substeps beside RK4's: the same run


def test_the_batch_simulator_refuses_a_reshape_instead_of_running_the_first_formation_only() -> None:
    with pytest.raises(ConfigError, match="reshape: the batch simulator runs one formation"):
        BatchSpec.from_scenario(load_scenario("fig7-rectangle-to-hexagon-live"))


def test_fleet_up_of_a_moving_scenario_knows_its_leader() -> None:
    from simfleet.launch.cli import resolve_run

    fleet, sc = resolve_run("move-square-path")
    assert sc is not None and sc.move is not None and sc.move.reference(sc.duration).length_m == pytest.approx(3.0)
    assert fleet.robot_names == ["tb3_0", "tb3_1", "tb3_2", "tb3_3"]
    assert resolve_run("exp1-square-line")[1] is None  # a fleet file of that name comes first
