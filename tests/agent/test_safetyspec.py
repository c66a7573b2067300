"""The safety filter's settings as files write them: the escape turn that ``auto`` picks by formation size."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from agent.errors import ConfigError
from agent.fleetfile import load_fleet
from agent.safety import SafetyParams
from agent.safetyspec import ESCAPE_ANGLE_SMALL_DEG, ESCAPE_SMALL_AGENTS, SafetySpec, escape_angle_for
from tests.agent.test_fleetfile import square


def test_auto_turns_small_formations_past_the_perpendicular_and_crowds_at_it() -> None:
    spec = SafetySpec()
    assert spec.escape_angle_deg == "auto"
    assert spec.params(6).escape_angle_deg == ESCAPE_ANGLE_SMALL_DEG == escape_angle_for(ESCAPE_SMALL_AGENTS)
    assert spec.params(ESCAPE_SMALL_AGENTS + 1).escape_angle_deg == SafetyParams().escape_angle_deg == 90.0
    assert SafetySpec(escape_angle_deg=100.0).params(6).escape_angle_deg == 100.0
    assert SafetySpec(escape_angle_deg=100.0).params(30).escape_angle_deg == 100.0


def test_a_fleet_takes_its_formations_escape_turn_and_a_given_one_as_given(tmp_path: Path) -> None:
    path = tmp_path / "f.yaml"
    path.write_text(yaml.safe_dump(square()))
    f = load_fleet(str(path))
    assert f.spec.safety.params(f.formation.n_agents).escape_angle_deg == ESCAPE_ANGLE_SMALL_DEG
    path.write_text(yaml.safe_dump(square(safety={"escape_angle_deg": 75})))
    f = load_fleet(str(path))
    assert f.spec.safety.params(f.formation.n_agents).escape_angle_deg == 75.0


@pytest.mark.parametrize("bad", ["sideways", 180, 0, -10])
def test_an_escape_turn_neither_auto_nor_an_angle_is_one_error_naming_the_field(tmp_path: Path, bad: object) -> None:
    path = tmp_path / "f.yaml"
    path.write_text(yaml.safe_dump(square(safety={"escape_angle_deg": bad})))
    with pytest.raises(ConfigError) as err:
        load_fleet(str(path))
    assert str(err.value).count("\n") == 0 and f"{path}: safety.escape_angle_deg: " in str(err.value)
