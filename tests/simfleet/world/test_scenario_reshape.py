"""A scenario's ``reshape`` (the live figure 7 of ``fleet up``) and the fleet it becomes: its shapes, the network
emulator's links for every shape's neighbours."""

from __future__ import annotations

import pytest

from agent.errors import ConfigError
from agent.fleetfile import build_fleet
from simfleet.launch.cli import fleet_from_scenario
from simfleet.world.scenario import build_scenario, load_scenario

LIVE = "fig7-rectangle-to-hexagon-live"


def test_the_live_figure_7_holds_the_rectangle_and_reshapes_to_the_hexagon() -> None:
    sc = load_scenario(LIVE)
    assert sc.formation.name == "rectangle" and sc.reshape_to is not None and sc.reshape_to.name == "hexagon"
    assert sc.reshape_at_s == 5.0
    fleet = fleet_from_scenario(LIVE)
    assert [f.name for f in fleet.shapes] == ["hexagon"]
    # tb3_0's neighbours: the rectangle's 1, 4, 5, and the hexagon's 1, 5
    assert fleet.neighbours("tb3_0") == ["tb3_1", "tb3_5", "tb3_4"]
    assert fleet.neighbours_in_any_shape("tb3_2") == ["tb3_1", "tb3_3"]
    assert fleet.neighbours_in_any_shape("tb3_3") == ["tb3_1", "tb3_2", "tb3_4", "tb3_5"]


def test_a_reshape_to_another_number_of_agents_is_refused() -> None:
    data = {
        "name": "x",
        "formation": "rectangle",
        "start": {"positions": [[0.8, 0.4], [0.4, 0.4], [0.0, 0.4], [0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]},
        "reshape": {"at_s": 1.0, "formation": "square"},
    }
    with pytest.raises(ConfigError, match=r"reshape\.formation: 4 agents, not the 6 robots"):
        build_scenario(data, "test")


def test_a_fleet_files_shape_is_validated_as_its_formation_is() -> None:
    robots = [{"name": f"r{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)]
    with pytest.raises(ConfigError, match=r"shapes\[0\] \(hexagon\): robots: 4 robots for a formation of 6 agents"):
        build_fleet({"name": "f", "formation": "square", "shapes": ["hexagon"], "robots": robots}, "test")
    with pytest.raises(ConfigError, match=r"shapes\[0\]"):
        build_fleet({"name": "f", "formation": "square", "shapes": ["no-such-formation"], "robots": robots}, "test")
