"""ROS 2 names on the wire, and where a robot's domain and namespace come from (pure logic)."""

from __future__ import annotations

import pytest

from bridge.rosnames import dds_topic, dds_type_name, demangle, fully_qualified, mangle, ros_domain, ros_namespace


def test_names() -> None:
    assert dds_type_name("nav_msgs/msg/Odometry") == "nav_msgs::msg::dds_::Odometry_"
    assert fully_qualified("tb3_0", "odom") == "/tb3_0/odom" and fully_qualified("", "odom") == "/odom"
    assert dds_topic("/tb3_0/", "cmd_vel") == "rt/tb3_0/cmd_vel"
    assert mangle("/tb3_0/cmd_vel") == "%tb3_0%cmd_vel" and demangle("%tb3_0%cmd_vel") == "/tb3_0/cmd_vel"


def test_domain_from_fleet_file_options_then_environment() -> None:
    assert ros_domain(12, {}, env={"ROS_DOMAIN_ID": "30"}) == 12  # the fleet file's value wins
    assert ros_domain(0, {}, env={"ROS_DOMAIN_ID": "30"}) == 30  # left at 0: the environment fills in
    assert ros_domain(0, {}, env={}) == 0
    assert ros_domain(12, {"domain_id": 5}, env={"ROS_DOMAIN_ID": "30"}) == 5
    with pytest.raises(ValueError, match="got 'x'"):
        ros_domain(0, {}, env={"ROS_DOMAIN_ID": "x"})
    with pytest.raises(ValueError, match="got 233"):
        ros_domain(233, {}, env={})
    with pytest.raises(ValueError, match="got True"):
        ros_domain(0, {"domain_id": True}, env={})


def test_namespace_defaults_to_the_robot_name() -> None:
    assert ros_namespace("tb3_0", {}) == "tb3_0"
    assert ros_namespace("tb3_0", {"namespace": ""}) == ""
    assert ros_namespace("tb3_0", {"namespace": "/lab/tb3_0/"}) == "lab/tb3_0"
    with pytest.raises(ValueError, match="namespace must be a string"):
        ros_namespace("tb3_0", {"namespace": 3})
