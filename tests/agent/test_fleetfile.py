"""Fleet files: the shipped ones load; bad ones give one line per problem naming the file and the field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from agent.errors import ConfigError
from agent.fleetfile import build_fleet, load_fleet

ROOT = Path(__file__).resolve().parents[2]


def square(**over: Any) -> dict[str, Any]:
    data: dict[str, Any] = {
        "name": "sq",
        "formation": "square",
        "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
    }
    data.update(over)
    return data


def test_shipped_fleets_load_and_match_their_scenarios() -> None:
    files = sorted((ROOT / "configs" / "fleets").glob("*.yaml"))
    assert len(files) >= 2
    for f in files:
        fleet = load_fleet(str(f))
        assert len(fleet.robot_names) == fleet.formation.n_agents
        assert (
            fleet.spec.scenario is not None
            and (ROOT / "configs" / "scenarios" / f"{fleet.spec.scenario}.yaml").is_file()
        )


def test_limits_are_the_tighter_of_model_and_fleet() -> None:
    f = build_fleet(
        square(
            robots=[
                {"name": "a", "model": "waffle_pi", "start": [0, 0, 0]},
                {"name": "b", "model": "burger", "start": [1, 0, 0]},
                {"name": "c", "model": "burger", "start": [2, 0, 0]},
                {"name": "d", "model": "waffle_pi", "start": [3, 0, 0]},
            ],
            control={"L": 0.05, "v_max": 0.25, "w_max": 2.0},
        ),
        "t",
    )
    assert f.limits("a") == (0.25, 1.82)
    assert f.limits("b") == (0.22, 2.0)
    f = build_fleet(square(control={"v_max": None, "w_max": None}), "t")
    assert f.limits("tb3_0") == (0.22, 2.84)


def test_neighbours_come_from_the_formation_graph() -> None:
    f = build_fleet(square(), "t")
    assert f.neighbours("tb3_1") == ["tb3_0", "tb3_2"]
    assert sorted(f.neighbours("tb3_0")) == ["tb3_1", "tb3_2", "tb3_3"]
    np.testing.assert_allclose(f.start_points[:, 0], [0.05, 1.05, 2.05, 3.05])


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"name": "bad name"}, "t: name: Value error, 'bad name' is not a robot name"),
        ({"robots": [{"name": "tb3_0", "start": [0, 0, 0]}]}, "t: robots: 1 robots for a formation of 4 agents"),
        ({"robots": [{"name": "x", "start": [i, 0, 0]} for i in range(4)]}, "robots: names must be unique"),
        ({"robots": [{"name": f"r{i}", "start": [0.01 * i, 0, 0]} for i in range(4)]}, "start 0.01 m apart"),
        ({"network": {"default": {"loss": 1.5}}}, "t: network.default.loss: Input should be less than or equal to 1"),
        ({"network": {"links": [{"from": "tb3_0", "to": "tb3_9"}]}}, "network.links[0]: 'tb3_9' is not one of"),
        ({"robots": [{"name": "tb3_0", "start": [0, 0]}] * 4}, "t: robots[0].start"),
        ({"robots": [{"name": f"t{i}", "start": [i, 0, 0], "model": "kobuki"} for i in range(4)]}, "robots[0].model"),
        ({"zenoh": {"router": ["localhost"]}}, "zenoh.router"),
        ({"formation": "no-such-formation"}, "t: formation:"),
    ],
)
def test_bad_fleets_name_the_field(over: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError) as info:
        build_fleet(square(**over), "t")
    assert message in str(info.value)


def test_load_fleet_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "f.yaml"
    bad.write_text(yaml.safe_dump(square(rates={"agent_hz": -1})))
    with pytest.raises(ConfigError, match=rf"{bad}: rates.agent_hz: Input should be greater than or equal to 0.1"):
        load_fleet(str(bad))
    bad.write_text("name: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_fleet(str(bad))
    with pytest.raises(ConfigError, match="nor a fleet in configs/fleets"):
        load_fleet("no-such-fleet")
