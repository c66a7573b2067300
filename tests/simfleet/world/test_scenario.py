"""Scenario files: the contract's example, starts, refusals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from agent.defaults import configs_dir
from agent.errors import ConfigError, DomainError
from simfleet.world.scenario import build_scenario, load_scenario

ROOT = Path(__file__).resolve().parents[3]
CONTRACT = ROOT.parent / "shared" / "contracts" / "scenario.example.yaml"


def scenario(**over: Any) -> dict[str, Any]:
    base: dict[str, Any] = {"name": "s", "formation": "square", "start": {"line": {"from": [0, 0], "to": [3, 0]}}}
    base.update(over)
    return base


@pytest.mark.skipif(not CONTRACT.is_file(), reason="shared contracts not beside the repository")
def test_the_contract_example_validates(tmp_path: Path) -> None:
    import yaml

    data = yaml.safe_load(CONTRACT.read_text())
    data["formation"] = str(configs_dir() / "formations" / "hexagon.yaml")
    sc = build_scenario(data, "scenario.example.yaml")
    assert sc.formation.n_agents == 6 and sc.duration == 30.0
    np.testing.assert_allclose(sc.start_pose[:, 0], np.linspace(0, 2.5, 6))


def test_every_config_scenario_loads() -> None:
    names = sorted(p.stem for p in (configs_dir() / "scenarios").glob("*.yaml"))
    loaded = [load_scenario(n) for n in names]
    assert sum(bool(sc.expect) for sc in loaded) == 8  # the paper's eight say what the paper reports


def test_random_start_keeps_pairs_apart_and_is_seeded() -> None:
    spec = scenario(start={"random": {"seed": 7, "low": [-1, -1], "high": [1, 1]}}, formation="hexagon")
    a = build_scenario(spec, "s.yaml").start_pose
    b = build_scenario(spec, "s.yaml").start_pose
    np.testing.assert_array_equal(a, b)
    d = np.hypot(*(a[:, None, :2] - a[None, :, :2]).transpose(2, 0, 1)) + np.eye(6) * 9
    assert d.min() > 0.3


def test_start_inside_the_domain_boundary_is_refused() -> None:
    spec = scenario(start={"positions": [[0, 0], [0.1, 0], [1, 1], [0, 1]]})
    with pytest.raises(DomainError, match=r"agents 0 and 1 are 0\.1 m apart, not above delta"):
        build_scenario(spec, "s.yaml")


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"start": {}}, "start: Value error, give exactly one of positions, line, random (got none)"),
        ({"dt": -1}, "dt: Input should be greater than or equal to 0.0001"),
        ({"method": "magic"}, "method: Input should be 'proposed' or 'conventional'"),
        ({"start": {"positions": [[0, 0]]}}, "start.positions: 1 given for 4 agents"),
        ({"formation": {"agents": 3}}, "formation: edges: required when no targets are given"),
    ],
)
def test_bad_fields_are_named(change: dict[str, Any], expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        build_scenario(scenario(**change), "s.yaml")
    assert any(p.startswith(expected) for p in info.value.problems), info.value.problems


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"dt": 1e-9}, "dt: Input should be greater than or equal to 0.0001"),
        ({"duration": 1e9}, "duration: Input should be less than or equal to 86400"),
        ({"duration": float("inf")}, "duration: Input should be a finite number"),
        ({"duration": 80000, "dt": 0.001}, "duration/dt: 80000 s at 0.001 s for 4 agents records 3.2e+08 samples"),
        ({"robot": {"model": "unicycle", "L": 1e-300}}, "robot.L: Input should be greater than or equal to 0.001"),
        ({"start": {"positions": [[1e308, 0], [1, 0], [0, 1], [1, 1]]}}, "start.positions[0][0]: Input should be less"),
    ],
)
def test_implausible_values_are_refused_before_use(change: dict[str, object], message: str) -> None:
    data = yaml.safe_load((ROOT / "configs" / "scenarios" / "exp1-square-line.yaml").read_text())
    data["formation"] = str(ROOT / "configs" / "formations" / "square.yaml")
    data.update(change)
    with pytest.raises(ConfigError) as exc:
        build_scenario(data, "s.yaml")
    assert any(p.startswith(message) for p in exc.value.problems), exc.value.problems
