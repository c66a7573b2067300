"""``fleet up``'s inputs: fleet files or scenarios, fault overrides, the single-process twin (no processes here)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.errors import ConfigError
from agent.metrics import shape_error, shape_tolerance
from simfleet.launch.cli import resolve_fleet, sim_twin, with_faults
from simfleet.world.scenario import load_scenario


def test_a_fleet_file_is_taken_as_is() -> None:
    f = resolve_fleet("exp1-square-line")
    assert f.name == "square" and f.spec.scenario == "exp1-square-line"
    assert f.limits("tb3_0") == (0.2, 0.9)


def test_a_holonomic_scenario_becomes_its_unicycle_fleet_with_the_papers_limits() -> None:
    f = resolve_fleet("fig6-hexagon-line")
    sc = load_scenario("fig6-hexagon-line")
    assert f.robot_names == [f"tb3_{i}" for i in range(6)] and f.spec.scenario == "fig6-hexagon-line"
    np.testing.assert_allclose(f.start_pose, sc.start_pose)
    assert (f.spec.control.L, f.limits("tb3_0")) == (0.05, (0.2, 0.9))
    assert f.name.isidentifier()


def test_unknown_names_say_where_they_were_looked_for() -> None:
    with pytest.raises(ConfigError, match="neither a fleet file"):
        resolve_fleet("no-such-thing")


def test_fault_overrides_replace_the_default_link_and_are_validated() -> None:
    f = with_faults(resolve_fleet("exp1-square-line"), 0.2, 0.05, 0.01)
    d = f.spec.network.default
    assert (d.loss, d.latency_s, d.jitter_s) == (0.2, 0.05, 0.01)
    assert resolve_fleet("exp1-square-line").spec.network.default.loss == 0.0
    with pytest.raises(ConfigError, match=r"network\.default\.loss"):
        with_faults(resolve_fleet("exp1-square-line"), 1.5, None, None)


def test_the_sim_twin_of_the_square_fleet_forms_the_square() -> None:
    f = resolve_fleet("exp1-square-line")
    twin = sim_twin(f, 30.0)
    assert float(shape_error(twin.points[-1], f.formation.targets)) < shape_tolerance(f.formation.targets)
