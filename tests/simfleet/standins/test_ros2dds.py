"""TurtleBot3 stand-ins behind zenoh-bridge-ros2dds: the square forms through the ros2dds backend; garbage counted."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent import codec, keys
from agent.fleetfile import load_fleet
from agent.kinematics import control_point
from agent.metrics import shape_error, shape_tolerance
from simfleet.launch.cli import with_backend
from simfleet.launch.fleet import FleetRun, RunOptions
from simfleet.standins.cli import stand_in_specs
from simfleet.standins.ros2dds import Ros2DdsFleet
from tests.loopback import free_port, must_happen, zenoh_session


@pytest.mark.multiprocess
def test_square_from_a_line_forms_with_robots_behind_zenoh_bridge_ros2dds(tmp_path: Path) -> None:
    fleet = with_backend(load_fleet("exp1-square-line"), "ros2dds")  # no network emulator: agents hear each other
    with (
        FleetRun(fleet, tmp_path, RunOptions(robots="ros2dds", record=False)) as run,
        Ros2DdsFleet(stand_in_specs(fleet), run.router) as robots,
    ):
        formed = run.wait_until(run.formed, 120.0)
        run.finish()
        truth = robots.world_poses(fleet.robot_names)
        logs = {n: robots[n].commands for n in fleet.robot_names}
        assert robots.errors == []
    assert formed
    targets = fleet.formation.targets
    assert float(shape_error(control_point(truth, fleet.spec.control.L), targets)) < shape_tolerance(targets)
    for name, log in logs.items():
        v_max, w_max = fleet.limits(name)
        assert log.received > 100 and log.malformed == 0 and log.over_limit == 0
        assert log.max_abs_linear <= v_max + 1e-12 and log.max_abs_angular <= w_max + 1e-12
        assert log.last == (0.0, 0.0)


def test_a_stand_in_obeys_its_cmd_vel_counts_garbage_and_publishes_odometry() -> None:
    router = f"tcp/127.0.0.1:{free_port()}"
    fleet = load_fleet("exp1-square-line")
    spec = stand_in_specs(fleet)[0]  # tb3_0, TwistStamped
    odom: list[codec.Odometry2D] = []
    with (
        zenoh_session("router", listen=[router]),
        zenoh_session("client", connect=[router]) as s,
        Ros2DdsFleet([spec], router) as robots,
    ):
        s.declare_subscriber(keys.odom(spec.name), lambda x: odom.append(codec.decode_odometry(x.payload.to_bytes())))
        robot = robots[spec.name]

        def put_both() -> bool:
            s.put(keys.cmd_vel(spec.name), b"\x00\x01\x00\x00garbage")
            s.put(keys.cmd_vel(spec.name), codec.encode_cmd_vel("TwistStamped", 0.1, 0.0))
            return robot.commands.received > 0 and robot.commands.malformed > 0

        must_happen(put_both, what="a command and a malformed one at the stand-in")
        must_happen(lambda: len(odom) > 5 and odom[-1].x > 0.0, what="odometry of a robot driving forward")
    assert robot.applied == (0.1, 0.0)
    assert odom[-1].frame_id == "odom" and odom[-1].child_frame_id == "base_footprint"


def test_a_drifting_stand_in_publishes_its_true_pose_as_amcl_pose_to_a_link() -> None:
    """The odometry drifts (heading bias), the map pose is the truth; a ros2dds link with ``pose: amcl`` takes it."""
    import dataclasses

    from agent.sources import DriftSpec, PoseSpec
    from bridge.link import LinkSettings, open_link
    from bridge.pose import PoseSample, pose_source

    router = f"tcp/127.0.0.1:{free_port()}"
    source = pose_source(PoseSpec.model_validate("amcl"), "tb3_0")
    drift = DriftSpec(wheel_scale=1.0, heading_bias_rad_s=0.1, map_noise_m=0.0)
    spec = dataclasses.replace(stand_in_specs(load_fleet("exp1-square-line"))[0], drift=drift, map_pose=source)
    got: list[PoseSample] = []
    with (
        zenoh_session("router", listen=[router]),
        zenoh_session("client", connect=[router]) as s,
        Ros2DdsFleet([spec], router) as robots,
    ):
        settings = LinkSettings(robot="tb3_0", session=s, v_max=0.2, w_max=0.9, pose=source)
        with open_link("ros2dds", settings) as link:
            link.set_pose_handler(got.append)  # type: ignore[attr-defined]
            robot = robots["tb3_0"]
            must_happen(lambda: len(got) > 5 and robot.pose[2] > 0.02, what="map poses while the odometry turns")
            truth = robot.world_pose()
    assert got[-1].frame_id == "map" and link.stats.pose_wrong_frame == 0
    assert abs(got[-1].yaw - spec.start_pose[2]) < 1e-9 and abs(truth[2] - spec.start_pose[2]) < 1e-9  # not turning
    assert (got[-1].x, got[-1].y) == pytest.approx(spec.start_pose[:2])
