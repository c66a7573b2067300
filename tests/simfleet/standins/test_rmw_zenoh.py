"""TurtleBot3 stand-ins on rmw_zenoh: the square forms through the rmw_zenoh backend, and the doctor reads the graph."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from agent.fleetfile import Fleet, build_fleet, load_fleet
from agent.kinematics import control_point
from agent.metrics import shape_error, shape_tolerance
from agent.transport import Transport
from agent.zconfig import node_config
from bridge.doctor import examine
from simfleet.launch.cli import with_backend
from simfleet.launch.fleet import FleetRun, RunOptions
from simfleet.standins.cli import stand_in_specs
from simfleet.standins.rmw_zenoh import RmwZenohFleet
from tests.loopback import free_port, zenoh_session


def rmw_fleet(router: str | None = None) -> Fleet:
    base = load_fleet("exp1-square-line")
    data = with_backend(base, "rmw_zenoh").spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    for r in data["robots"]:
        r["ros_domain_id"] = 7
    data["robots"][3]["rmw_zenoh"] = {"attachment": "labelled"}  # set; tb3_2's is learnt from its odometry
    if router is not None:
        data["zenoh"]["router"] = [router]
    return build_fleet(data, "square on rmw_zenoh")


@pytest.mark.multiprocess
def test_square_from_a_line_forms_with_robots_on_rmw_zenoh(tmp_path: Path) -> None:
    """Two robots of Jazzy >= 0.2.4 (positional attachments), two of 0.2.0-0.2.3 (labelled)."""
    fleet = rmw_fleet()
    specs = stand_in_specs(fleet)
    specs[2:] = [dataclasses.replace(s, attachment="labelled") for s in specs[2:]]
    with (
        FleetRun(fleet, tmp_path, RunOptions(robots="rmw_zenoh")) as run,
        RmwZenohFleet(specs, run.router) as robots,
    ):
        formed = run.wait_until(run.formed, 120.0)
        res = run.finish()
        truth = robots.world_poses(fleet.robot_names)
        logs = {n: robots[n].commands for n in fleet.robot_names}
        assert robots.errors == []
    assert formed and res.t.size > 0
    targets = fleet.formation.targets
    assert float(shape_error(control_point(truth, fleet.spec.control.L), targets)) < shape_tolerance(targets)
    for name, log in logs.items():
        v_max, w_max = fleet.limits(name)
        assert log.received > 100 and log.malformed == 0
        assert log.max_abs_linear <= v_max + 1e-12 and log.max_abs_angular <= w_max + 1e-12
        assert log.last == (0.0, 0.0)


def test_the_doctor_reads_the_rmw_zenoh_graph() -> None:
    router = f"tcp/127.0.0.1:{free_port()}"
    fleet = rmw_fleet(router)
    specs = stand_in_specs(fleet)
    specs[2] = dataclasses.replace(specs[2], cmd_vel_type="Twist")  # a robot the fleet file gets wrong
    with (
        zenoh_session("router", listen=[router]),
        RmwZenohFleet(specs[:3], router),
        Transport(node_config(fleet.spec.zenoh), "doctor") as t,
    ):
        reports = {r.robot: r for r in examine(fleet, t, duration_s=2.0)}
    ok = reports["tb3_0"]
    assert ok.odom_rate_hz is not None and 10.0 < ok.odom_rate_hz < 30.0
    assert (
        "/tb3_0/cmd_vel subscribed by /tb3_0/turtlebot3_node as geometry_msgs::msg::dds_::TwistStamped_" in ok.ros_side
    )
    assert "/tb3_0/odom published by /tb3_0/turtlebot3_node" in ok.ros_side
    assert [p for p in ok.problems if "bridge" not in p] == []
    assert any(
        "subscribes cmd_vel as Twist but the fleet file says TwistStamped" in p for p in reports["tb3_2"].problems
    )
    missing = reports["tb3_3"]
    assert any("nothing subscribes /tb3_3/cmd_vel in domain 7" in p for p in missing.problems)
    assert any("no odometry arrived" in p for p in missing.problems)
