"""The safety filter's settings as files write them: the escape turn that ``auto`` picks by formation size, the
longest escape it picks by robot, the barrier rate it picks by both."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from agent.errors import ConfigError
from agent.fleetfile import load_fleet
from agent.safety import SafetyParams
from agent.safetyspec import (
    ESCAPE_ANGLE_SMALL_DEG,
    ESCAPE_S_UNICYCLE,
    ESCAPE_SMALL_AGENTS,
    GAMMA_SMALL_AGENTS,
    GAMMA_SMALL_HOLONOMIC,
    SafetySpec,
    escape_angle_for,
    escape_s_for,
    gamma_for,
)
from tests.agent.test_fleetfile import square


def test_auto_turns_small_formations_past_the_perpendicular_and_crowds_at_it() -> None:
    spec = SafetySpec()
    assert spec.escape_angle_deg == "auto"
    assert spec.params(6, False).escape_angle_deg == ESCAPE_ANGLE_SMALL_DEG == escape_angle_for(ESCAPE_SMALL_AGENTS)
    assert spec.params(ESCAPE_SMALL_AGENTS + 1, False).escape_angle_deg == SafetyParams().escape_angle_deg == 90.0
    assert SafetySpec(escape_angle_deg=100.0).params(6, True).escape_angle_deg == 100.0
    assert SafetySpec(escape_angle_deg=100.0).params(30, True).escape_angle_deg == 100.0


def test_auto_lets_a_unicycle_escape_longer_than_a_holonomic_robot() -> None:
    spec = SafetySpec()
    assert spec.escape_s == "auto"
    assert spec.params(6, True).escape_s == ESCAPE_S_UNICYCLE == escape_s_for(True) == 4.0
    assert spec.params(6, False).escape_s == SafetyParams().escape_s == escape_s_for(False) == 2.0
    assert SafetySpec(escape_s=3).params(6, True).escape_s == SafetySpec(escape_s=3).params(6, False).escape_s == 3.0


def test_auto_closes_gently_for_small_holonomic_formations_only() -> None:
    spec = SafetySpec()
    assert spec.gamma == "auto"
    assert spec.params(GAMMA_SMALL_AGENTS, False).gamma == GAMMA_SMALL_HOLONOMIC == 5.0
    assert spec.params(GAMMA_SMALL_AGENTS + 1, False).gamma == SafetyParams().gamma == 10.0
    assert spec.params(6, True).gamma == gamma_for(6, True) == 10.0
    assert SafetySpec(gamma=7).params(6, False).gamma == SafetySpec(gamma=7).params(30, True).gamma == 7.0


def test_a_fleet_takes_its_formations_escape_turn_and_a_given_one_as_given(tmp_path: Path) -> None:
    path = tmp_path / "f.yaml"
    path.write_text(yaml.safe_dump(square()))
    f = load_fleet(str(path))
    assert f.spec.safety.params(f.formation.n_agents, True).escape_angle_deg == ESCAPE_ANGLE_SMALL_DEG
    path.write_text(yaml.safe_dump(square(safety={"escape_angle_deg": 75})))
    f = load_fleet(str(path))
    assert f.spec.safety.params(f.formation.n_agents, True).escape_angle_deg == 75.0


BAD_AUTO_OR_NUMBER = [
    *(("escape_angle_deg", bad) for bad in ("sideways", 180, 0, -10)),
    *(("escape_s", bad) for bad in ("long", 0, -1, True, 1e9)),
    *(("gamma", bad) for bad in ("stiff", 0, -5, False, 1e5)),
]
"""``auto``-or-number fields (escape turn, longest escape, barrier rate) and values each must refuse."""


@pytest.mark.parametrize(("field", "bad"), BAD_AUTO_OR_NUMBER)
def test_a_setting_neither_auto_nor_a_number_in_range_is_one_error_naming_the_field(
    tmp_path: Path, field: str, bad: object
) -> None:
    path = tmp_path / "f.yaml"
    path.write_text(yaml.safe_dump(square(safety={field: bad})))
    with pytest.raises(ConfigError) as err:
        load_fleet(str(path))
    assert str(err.value).count("\n") == 0 and f"{path}: safety.{field}: " in str(err.value)
