"""Fleet files: the shipped ones load; bad ones give one line per problem naming the file and the field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from agent.defaults import ROBOT_MODELS, configs_dir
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
        ({"safety": {"sensing_range_m": 0.3}}, "t: safety.sensing_range_m: 0.3 m does not exceed"),
        ({"safety": {"gamma": 30.0}}, "t: safety.gamma: gamma * dt = 30 * 0.05 s = 1.5; it must stay below 1"),
        ({"safety": {"radius": 1.0}}, "t: safety.radius: Extra inputs are not permitted"),
        ({"timeouts": {"loop_s": 0.0}}, "t: timeouts.loop_s: Input should be greater than or equal to 0.01"),
        ({"timeouts": {"loop_s": "soon"}}, "t: timeouts.loop_s: Input should be a valid number"),
        (
            {"robots": [{"name": f"r{i}", "start": [i, 0, 0], "cmd_vel": "auto"} for i in range(4)]},
            "t: robots[0]: Value error, cmd_vel: auto needs backend dds or rclpy "
            "(the ros2dds backend cannot discover it yet)",
        ),
        (
            {"robots": [{"name": f"r{i}", "model": "waffle_pi", "start": [0.5 * i, 0, 0]} for i in range(4)]},
            "t: robots: r0 and r1 start 0.5 m apart, inside their clearance 0.6308 m",
        ),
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


def test_the_clearance_of_a_pair_is_their_footprints_and_l_each_and_the_margin() -> None:
    f = build_fleet(square(robots=[{"name": f"r{i}", "model": m, "start": [i, 0, 0]} for i, m in enumerate(
        ["burger", "waffle_pi", "burger", "burger"])], safety={"margin_m": 0.1}), "t")  # fmt: skip
    b, w = ROBOT_MODELS["burger"].footprint_m, ROBOT_MODELS["waffle_pi"].footprint_m
    assert f.clearance("r0", "r1") == pytest.approx(b + 0.05 + w + 0.05 + 0.1)
    assert f.clearance("r0", "r2") == pytest.approx(2 * (b + 0.05) + 0.1)


def test_a_fleet_without_the_filter_may_start_its_robots_inside_their_clearance() -> None:
    robots = [{"name": f"r{i}", "model": "waffle_pi", "start": [0.5 * i, 0, 0]} for i in range(4)]
    f = build_fleet(square(robots=robots, safety={"enabled": False, "sensing_range_m": 0.1}), "t")
    assert not f.spec.safety.enabled
    with pytest.raises(ConfigError, match="inside their clearance"):
        f.with_safety(True)


def test_a_bad_safety_setting_is_one_error_line_naming_the_file_and_field(tmp_path: Path) -> None:
    import subprocess
    import sys

    bad = tmp_path / "f.yaml"
    bad.write_text(yaml.safe_dump(square(safety={"sensing_range_m": 0.2})))
    res = subprocess.run(
        [sys.executable, "-m", "triform", "agent", "--fleet", str(bad), "--robot", "tb3_0"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.count("error:") == 1 and f"{bad}: safety.sensing_range_m: 0.2 m" in res.stderr


def test_a_formation_the_footprints_cannot_hold_is_refused_naming_the_edge_and_the_robots(tmp_path: Path) -> None:
    hexagon = yaml.safe_load((configs_dir() / "fleets" / "hexagon-line.yaml").read_text())
    hexagon["formation"] = str(configs_dir() / "formations" / "hexagon.yaml")
    for r in hexagon["robots"]:
        r["model"] = "waffle_pi"
        r["start"][0] *= 2.0
    path = tmp_path / "waffles.yaml"
    path.write_text(yaml.safe_dump(hexagon))
    with pytest.raises(ConfigError) as err:
        load_fleet(str(path))
    lines = str(err.value).splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{path}: formation: edge ")
    assert "below their clearance 0.63" in lines[0] and "waffle_pi and waffle_pi footprints" in lines[0]
    hexagon["safety"] = {"enabled": False}
    path.write_text(yaml.safe_dump(hexagon))
    assert load_fleet(str(path)).formation.n_agents == 6
