"""Map-frame pose sources: the fleet file's ``pose`` validated, poses decoded and frame-checked, the bridge placing
the robot by them (odometry between two), and a stale source stopping the robot."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from agent import codec
from agent.codec import ControlPoint
from agent.errors import CodecError, ConfigError
from agent.fleetfile import build_fleet, load_fleet
from agent.kinematics import control_point
from agent.sources import PoseSpec
from bridge.link import LinkSettings, fleet_link_settings, open_link
from bridge.pose import (
    POSE_STAMPED,
    POSE_WITH_COVARIANCE_STAMPED,
    PoseSample,
    decode_pose,
    encode_pose,
    odometry_frames,
    pose_source,
)
from bridge.tb3 import Placement
from tests.bridge.test_tb3 import Clock, command, make, odom
from tests.loopback import must_happen, router_and_client, zenoh_session


def fleet_data(**robot0: Any) -> dict[str, Any]:
    base = load_fleet("exp1-square-line")
    data = base.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    data["robots"][0].update(robot0)
    return data


def test_pose_specs_and_their_topics() -> None:
    assert PoseSpec.model_validate("odometry").source == "odometry"
    amcl = PoseSpec.model_validate("amcl")
    assert (amcl.topic, amcl.frame, amcl.ros_type) == ("amcl_pose", "map", POSE_WITH_COVARIANCE_STAMPED)
    assert amcl.resolved_topic("tb3_0") == "/tb3_0/amcl_pose" and amcl.resolved_topic("") == "/amcl_pose"
    mocap = PoseSpec.model_validate({"source": "mocap", "topic": "/vrpn/tb3_0/pose", "frame": "world"})
    assert mocap.resolved_topic("tb3_0") == "/vrpn/tb3_0/pose" and mocap.ros_type == POSE_STAMPED
    source = pose_source(mocap, "tb3_0")
    assert source is not None and (source.topic, source.frame) == ("/vrpn/tb3_0/pose", "world")
    assert pose_source(PoseSpec(), "tb3_0") is None


def test_a_fleet_default_and_a_robots_own_pose() -> None:
    data = fleet_data(pose={"source": "mocap", "topic": "mocap/pose", "frame": "world"})
    data["pose"] = "amcl"
    fleet = build_fleet(data, "f")
    assert fleet.pose("tb3_0").source == "mocap" and fleet.pose("tb3_1").source == "amcl"
    settings = fleet_link_settings(fleet, "tb3_1", None)
    assert settings.pose is not None and settings.pose.topic == "/tb3_1/amcl_pose"
    assert fleet_link_settings(build_fleet(fleet_data(), "f"), "tb3_1", None).pose is None


def test_bad_pose_settings_are_one_error_line_each() -> None:
    data = fleet_data(pose={"source": "mocap"})
    data["robots"][1]["pose"] = {"source": "amcl", "frame": "odom"}
    data["robots"][2]["pose"] = {"source": "gps"}
    data["robots"][3]["pose"] = {"source": "mocap", "topic": "bad topic!", "frame": "world"}
    with pytest.raises(ConfigError) as err:
        build_fleet(data, "f.yaml")
    lines = str(err.value).splitlines()
    assert len([ln for ln in lines if "pose" in ln]) == 4, lines
    text = "\n".join(lines)
    assert "robots[0].pose: Value error, mocap needs topic and frame" in text
    assert "robots[1].pose: Value error, amcl publishes in frame map, not 'odom'" in text
    assert "robots[2].pose.source: Input should be 'odometry', 'amcl' or 'mocap'" in text
    assert "robots[3].pose.topic: Value error, 'bad topic!' is not a ROS topic name" in text


@pytest.mark.parametrize("ros_type", [POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED])
def test_poses_round_trip_and_bad_ones_are_codec_errors(ros_type: str) -> None:
    raw = encode_pose(ros_type, 1.5, -2.0, 0.7, 12_000_000_301, "map")
    p = decode_pose(raw, ros_type, 99)
    assert (p.x, p.y, p.stamp_ns, p.received_ns, p.frame_id) == (1.5, -2.0, 12_000_000_301, 99, "map")
    assert p.yaw == pytest.approx(0.7)
    with pytest.raises(CodecError):
        decode_pose(raw[:-9], ros_type, 0)
    with pytest.raises(CodecError, match="non-finite"):
        decode_pose(encode_pose(ros_type, math.nan, 0.0, 0.0, 0, "map"), ros_type, 0)
    with pytest.raises(CodecError, match="not a pose type"):
        decode_pose(raw, codec.ODOMETRY, 0)


def test_odometry_frames_with_and_without_a_namespace() -> None:
    assert odometry_frames("tb3_0") == ({"odom", "tb3_0/odom"}, {"base_footprint", "tb3_0/base_footprint"})
    assert odometry_frames("") == ({"odom"}, {"base_footprint"})


def test_an_anchored_placement_puts_the_odometry_pose_at_the_map_pose() -> None:
    odo, pose = (0.4, -0.1, 0.3), (2.0, 1.0, -1.2)
    pl = Placement.anchored(odo, pose)
    np.testing.assert_allclose(pl.to_fleet(*odo), pose, atol=1e-12)


def with_pose_source(timeout_s: float = 1.0) -> tuple[Any, Any, list[bytes], Clock]:
    b, link, poses, clock = make()
    b.s = dataclasses.replace(b.s, pose_timeout_s=timeout_s)
    b._placement = None  # as constructed with a pose source
    return b, link, poses, clock


def map_pose(clock: Clock, x: float, y: float, yaw: float) -> PoseSample:
    return PoseSample(x, y, yaw, clock.wall, clock.mono, "map")


def test_with_a_pose_source_the_position_is_the_maps_and_odometry_moves_it_between_poses() -> None:
    b, _, poses, clock = with_pose_source()
    b.on_odometry(odom(clock, 0.5, 0.0, 0.3))  # the start pose (1, 2, pi/2) is not used
    assert poses == []
    b.on_pose(map_pose(clock, 3.0, 4.0, 0.0))
    clock.advance(50)
    b.on_odometry(odom(clock, 0.6, 0.0, 0.3))  # 0.1 m ahead along the odometry's heading
    m = codec.decode(poses[-1], ControlPoint)
    expected = control_point(np.array([3.0 + 0.1 * math.cos(-0.3), 4.0 + 0.1 * math.sin(-0.3), 0.0]), 0.05)
    np.testing.assert_allclose([m.x, m.y, m.heading], [*expected, 0.0], atol=1e-12)
    assert b.counters.poses_applied == 1


def test_a_stale_pose_source_stops_the_robot_as_stale_odometry_does() -> None:
    b, link, _, clock = with_pose_source(timeout_s=0.3)
    b.on_odometry(odom(clock))
    b.on_pose(map_pose(clock, 0.0, 0.0, 0.0))
    moving = 0
    for k in range(12):
        clock.advance(50)
        b.on_odometry(odom(clock))  # odometry stays fresh
        b.on_command(command(clock, 0.1, 0.1, seq=k + 1), clock.mono)
        b.tick()
        moving += link.sent[-1].linear_x != 0.0
    assert b.state == codec.BRIDGE_ODOM_STALE and moving == 6  # forwarded while the pose was within 0.3 s
    assert (link.sent[-1].linear_x, link.sent[-1].angular_z) == (0.0, 0.0)


@pytest.fixture
def net() -> Iterator[tuple[Any, Any, str]]:
    with router_and_client() as (router, bridge_session, endpoint):
        yield router, bridge_session, endpoint


def test_a_link_takes_poses_in_the_sources_frame_and_drops_others(net: tuple[Any, Any, str]) -> None:
    _, session, endpoint = net
    source = pose_source(PoseSpec.model_validate("amcl"), "tb3_0")
    got: list[PoseSample] = []
    settings = LinkSettings(robot="tb3_0", session=session, v_max=0.2, w_max=0.9, pose=source)
    with zenoh_session("client", connect=[endpoint]) as robot, open_link("ros2dds", settings) as link:
        link.set_pose_handler(got.append)  # type: ignore[attr-defined]
        pub = robot.declare_publisher("tb3_0/amcl_pose")
        must_happen(lambda: pub.matching_status.matching, what="the link's amcl_pose subscription")
        pub.put(encode_pose(POSE_WITH_COVARIANCE_STAMPED, 1.0, 2.0, 0.5, 1, "odom"))  # wrong frame
        pub.put(encode_pose(POSE_WITH_COVARIANCE_STAMPED, 1.0, 2.0, 0.5, 2, "map")[:-10])  # truncated
        pub.put(encode_pose(POSE_WITH_COVARIANCE_STAMPED, 1.0, 2.0, 0.5, 3, "map"))
        must_happen(lambda: len(got) == 1, what="the one good pose")
        s = link.stats.snapshot()
    assert (s["pose_received"], s["pose_malformed"], s["pose_wrong_frame"]) == (1, 1, 1)
    assert (got[0].x, got[0].y, got[0].stamp_ns) == (1.0, 2.0, 3)


def test_an_rmw_zenoh_link_takes_poses_with_an_attachment_only(net: tuple[Any, Any, str]) -> None:
    from bridge.rmw_zenoh import Attachment, RmwZenohLink

    _, session, endpoint = net
    source = pose_source(PoseSpec.model_validate("amcl"), "tb3_0")
    got: list[PoseSample] = []
    settings = LinkSettings(robot="tb3_0", session=session, v_max=0.2, w_max=0.9, pose=source)
    with zenoh_session("client", connect=[endpoint]) as robot, open_link("rmw_zenoh", settings) as link:
        assert isinstance(link, RmwZenohLink)
        link.set_pose_handler(got.append)
        key = link._topic_key("/tb3_0/amcl_pose", POSE_WITH_COVARIANCE_STAMPED)
        assert key.startswith("0/tb3_0/amcl_pose/geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/RIHS01_")
        pub = robot.declare_publisher(key)
        must_happen(lambda: pub.matching_status.matching, what="the link's amcl_pose subscription")
        raw = encode_pose(POSE_WITH_COVARIANCE_STAMPED, 1.0, 2.0, 0.5, 3, "map")
        pub.put(raw)  # no attachment
        pub.put(raw, attachment=Attachment(1, 3, bytes(16)).pack("labelled"))
        must_happen(lambda: len(got) == 1, what="the pose with its attachment")
        assert link.stats.pose_malformed == 1
