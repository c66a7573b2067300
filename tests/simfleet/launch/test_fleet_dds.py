"""``triform fleet up --robots dds``: the square from a line, with the robots played on DDS by Cyclone DDS
participants (the TurtleBot3 stand-ins), driven through the ``dds`` backend by real agent and bridge processes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()  # this process's stand-ins and the bridge processes it starts (they inherit the environment)
pytest.importorskip("cyclonedds")

from agent.fleetfile import load_fleet  # noqa: E402
from agent.kinematics import control_point  # noqa: E402
from agent.metrics import shape_error, shape_tolerance  # noqa: E402
from simfleet.launch.cli import fleet_up  # noqa: E402
from simfleet.standins.cli import stand_in_specs  # noqa: E402
from simfleet.standins.dds import DdsFleet  # noqa: E402


def dds_fleet_file(tmp_path: Path, domain: int, cmd_vel: list[str], model: str, fleet_limits: bool) -> Path:
    fleet = load_fleet("exp1-square-line")
    data = fleet.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = fleet.formation.to_spec()
    for r, kind in zip(data["robots"], cmd_vel, strict=True):
        r.update(ros_domain_id=domain, cmd_vel=kind, model=model)
    if not fleet_limits:
        data["control"].update(v_max=None, w_max=None)  # only the model's own limits
    path = tmp_path / "square-dds.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.mark.multiprocess
@pytest.mark.parametrize(
    ("model", "fleet_limits", "limits"),
    [("waffle_pi", True, (0.2, 0.9)), pytest.param("burger", False, (0.22, 2.84), marks=pytest.mark.slow)],
    ids=["waffle-pi-fleet-limits", "burger-model-limits"],
)
def test_square_from_a_line_forms_with_robots_played_on_dds(
    tmp_path: Path, model: str, fleet_limits: bool, limits: tuple[float, float]
) -> None:
    domain = unused_domain_id()
    cmd_vel = ["TwistStamped", "Twist", "TwistStamped", "Twist"]  # Jazzy and Humble robots mixed
    path = dds_fleet_file(tmp_path, domain, cmd_vel, model, fleet_limits)
    fleet = load_fleet(str(path))
    with DdsFleet(stand_in_specs(fleet)) as robots:
        summary = fleet_up(str(path), tmp_path / "run", robots="dds", progress=False, timeout_s=120.0)
        truth = robots.world_poses(fleet.robot_names)
        logs = {n: robots[n].commands for n in fleet.robot_names}
        errors = list(robots.errors)
    assert errors == []
    assert summary["converged"], summary["outcome"]
    targets = fleet.formation.targets
    true_error = float(shape_error(control_point(truth, fleet.spec.control.L), targets))
    assert true_error < shape_tolerance(targets), f"the stand-ins' own poses are {true_error:.3f} m off the square"
    for name, log in logs.items():
        v_max, w_max = fleet.limits(name)
        assert (v_max, w_max) == limits  # the fleet's 0.2 m/s and 0.9 rad/s, or the Burger's own
        assert log.received > 100, f"{name} got {log.received} commands"
        assert log.over_limit == 0
        assert log.max_abs_linear <= v_max + 1e-12 and log.max_abs_angular <= w_max + 1e-12
        assert log.last == (0.0, 0.0), f"{name} was left moving at {log.last}"  # the bridges stop on exit
    np.testing.assert_allclose(summary["final_shape_error"], true_error, atol=0.05)
