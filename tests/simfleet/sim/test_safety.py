"""The safety filter in the single-process simulator: no pair below its clearance, the published law kept, refusals."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from agent.defaults import configs_dir
from agent.errors import ConfigError
from simfleet.sim.engine import run_scenario, summarize_run
from simfleet.world.scenario import build_scenario, load_scenario

ROOT = Path(__file__).resolve().parents[3]

# sha256 of run_scenario(...).pose (3 s) computed by the simulator before the filter existed (the parent of commit
# e5e21ee, on a 2-core AMD EPYC, numpy's AVX-512 kernels off as triform pins them), with its agent/law.py's
# pair_sinh replaced by today's (agent.law.pair_sinh in plain arithmetic instead of the C library's sinh; the
# trajectories moved by at most 9e-15 m): the filter off must give these trajectories bit for bit.
PUBLISHED_LAW = {
    ("fig3-hexagon-scattered", "proposed"): "691d74bf1f75f3a587102265af37a2c41b7be2c24918ed3575b106188d6f3448",
    ("fig3-hexagon-scattered", "conventional"): "3048741f0444a1af06983674566877fdd597cc9ead7f5a4115e9f74d876ca518",
    ("fig9-two-triangles-folded", "proposed"): "9e45e28c94b4089ef132959fae3d99bdad834710051b29a1948929626b5b14cb",
}


@pytest.mark.parametrize(("name", "method"), sorted(PUBLISHED_LAW))
def test_with_the_filter_off_the_trajectories_are_bit_identical_to_the_published_law(name: str, method: str) -> None:
    data = yaml.safe_load((configs_dir() / "scenarios" / f"{name}.yaml").read_text())
    data |= {"duration": 3.0, "method": method, "safety": {"enabled": False}}
    sc = build_scenario(data, f"{name}.yaml", configs_dir() / "scenarios")
    res = run_scenario(sc)
    assert not res.safety and res.safety_active_steps == 0
    assert hashlib.sha256(res.pose.tobytes()).hexdigest() == PUBLISHED_LAW[(name, method)]


def test_from_the_figure_3_start_the_filter_keeps_every_pair_apart_and_the_hexagon_still_forms() -> None:
    sc = dataclasses.replace(load_scenario("fig3-hexagon-scattered"), duration=12.0)
    assert sc.safety.enabled and sc.clearance == sc.formation.delta
    off = summarize_run(run_scenario(sc.with_safety(False)))
    assert off.min_pair_distance < sc.formation.delta and off.min_clearance_margin_m < 0.0
    res = run_scenario(sc)
    s = summarize_run(res)
    assert s.outcome == "formed"
    assert s.min_pair_distance >= sc.formation.delta and s.min_clearance_margin_m >= 0.0
    assert s.footprint_overlaps == 0 and s.safety_enabled
    assert s.safety_active_steps > 0 and s.safety_infeasible_steps == 0
    assert s.deadlock_escapes is not None


def tb3_square(**robot: Any) -> dict[str, Any]:
    return {
        "name": "tb3-square",
        "formation": "square",
        "robot": {"model": "unicycle", "L": 0.05, "v_max": 0.2, "w_max": 0.9, **robot},
        "start": {"positions": [[0.0, 0.0], [0.8, 0.1], [1.6, 0.0], [0.8, -0.5]], "headings": [0.0, 3.1, 3.1, 1.6]},
        "duration": 8.0,
    }


def test_turtlebot3_bodies_keep_their_clearance_between_control_points() -> None:
    sc = build_scenario(tb3_square(turtlebot3="burger"), "tb3.yaml")
    np.testing.assert_allclose(sc.clearance, 2 * (0.1346 + 0.05) + 0.02, atol=1e-4)
    s = summarize_run(run_scenario(sc))
    assert s.min_clearance_margin_m is not None and s.min_clearance_margin_m >= 0.0
    assert s.footprint_overlaps == 0 and s.safety_active_steps
    off = summarize_run(run_scenario(sc.with_safety(False)))
    assert off.min_clearance_margin_m is not None and off.min_clearance_margin_m < 0.0


def test_a_footprint_overrides_the_model() -> None:
    sc = build_scenario(tb3_square(turtlebot3="waffle_pi", footprint_m=0.1), "tb3.yaml")
    np.testing.assert_allclose(sc.clearance, 2 * 0.15 + 0.02)


def error_lines(data: dict[str, Any]) -> list[str]:
    with pytest.raises(ConfigError) as info:
        build_scenario(data, "s.yaml")
    return str(info.value).splitlines()


def test_a_formation_the_footprints_cannot_hold_is_refused_naming_the_edge_and_the_robots() -> None:
    data = {
        "name": "tight",
        "formation": "hexagon",
        "robot": {"model": "unicycle", "turtlebot3": "waffle_pi"},
        "start": {"line": {"from": [0.0, 0.0], "to": [4.0, 0.0]}},
    }
    (line,) = error_lines(data)
    assert re.fullmatch(
        r"s\.yaml: formation: edge (\d)-(\d) wants 0\.4472 m between robots \1 and \2, below their clearance "
        r"0\.6308 m \(waffle_pi footprint 0\.255 m \+ L 0\.05 m each, margin 0\.02 m\)",
        line,
    ), line
    data["robot"] = {"model": "unicycle", "turtlebot3": "burger"}
    assert build_scenario(data, "s.yaml").clearance < 0.4472


@pytest.mark.parametrize(
    ("change", "start"),
    [
        ({"safety": {"sensing_range_m": 0.15}}, "s.yaml: safety.sensing_range_m: 0.15 m does not exceed"),
        ({"safety": {"gamma": 150.0}}, "s.yaml: safety.gamma: gamma * dt = 150 * 0.01 s = 1.5"),
        ({"robot": {"model": "unicycle", "turtlebot3": "waffle"}}, "s.yaml: robot.turtlebot3: Input should be"),
        ({"safety": {"margin": 0.1}}, "s.yaml: safety.margin: Extra inputs are not permitted"),
    ],
)
def test_bad_safety_fields_give_one_line_naming_the_file_and_the_field(change: dict[str, Any], start: str) -> None:
    data = {"name": "s", "formation": "square", "start": {"line": {"from": [0, 0], "to": [3, 0]}}, **change}
    (line,) = error_lines(data)
    assert line.startswith(start), line


def test_the_sim_command_has_a_no_safety_switch_and_reports_the_filter(tmp_path: Path) -> None:
    data = yaml.safe_load((configs_dir() / "scenarios" / "fig3-hexagon-scattered.yaml").read_text())
    data |= {"duration": 1.0, "formation": str(configs_dir() / "formations" / "hexagon.yaml")}
    src = tmp_path / "short.yaml"
    src.write_text(yaml.safe_dump(data))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = {}
    for flag in ("--safety", "--no-safety"):
        dest = tmp_path / flag
        cmd = [sys.executable, "-m", "triform", "sim", str(src), "--no-progress", "--out", str(dest), flag]
        subprocess.run(cmd, check=True, env=env, capture_output=True, timeout=120)
        out[flag] = json.loads((dest / "summary.json").read_text())
    assert out["--safety"]["safety_enabled"] is True and out["--safety"]["min_clearance_margin_m"] >= 0.0
    assert out["--no-safety"]["safety_enabled"] is False and out["--no-safety"]["safety_active_steps"] is None
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**data, "safety": {"sensing_range_m": 0.1}}))
    run = subprocess.run(
        [sys.executable, "-m", "triform", "sim", str(bad), "--no-progress"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    assert run.stderr.splitlines() == [
        f"error: {bad}: safety.sensing_range_m: 0.1 m does not exceed the robots' clearance 0.2 m "
        "(a robot would be inside it before it is seen)"
    ]
