"""A fleet whose robots' positions come from a map-frame pose source (``pose: amcl``), as OS processes on a real
router: the simulated robots' odometry drifts, their ``amcl_pose`` does not, and the square forms from the latter."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.fleetfile import build_fleet, load_fleet
from simfleet.launch.fleet import FleetRun, RunOptions

pytestmark = [pytest.mark.multiprocess, pytest.mark.timeout(180)]


def test_the_square_forms_from_amcl_poses_of_drifting_robots(tmp_path: Path) -> None:
    base = load_fleet("exp1-square-line")
    data = base.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    data["pose"] = {"source": "amcl"}
    data["drift"] = {"wheel_scale": 1.02, "heading_bias_rad_s": 0.002, "map_noise_m": 0.003}
    fleet = build_fleet(data, "square on amcl poses")
    with FleetRun(fleet, tmp_path, RunOptions(record=True)) as run:
        formed = run.wait_until(run.formed, 90.0)
        res = run.finish()
    assert formed, "the square did not form"
    for name in fleet.robot_names:
        rep = res.reports[f"bridge-{name}"]
        link = rep["link"]
        assert link["pose_received"] > 50 and link["pose_malformed"] == link["pose_wrong_frame"] == 0
        assert 0 < rep["counters"]["poses_applied"] <= link["pose_received"]  # none before the first odometry
    assert all(res.recorded[f"{n}/amcl_pose"] > 0 for n in fleet.robot_names)  # the map poses are in the bag too
