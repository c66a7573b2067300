"""The TurtleBot3 stand-in on DDS, driven by a plain Cyclone DDS participant as a ROS 2 node would drive it."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()
pytest.importorskip("cyclonedds")

from bridge import dds_types as msgs  # noqa: E402
from bridge.dds import delete_entities, ros_qos  # noqa: E402
from bridge.rosnames import dds_topic  # noqa: E402
from simfleet.standins.dds import DdsFleet  # noqa: E402
from simfleet.standins.tb3 import StandInSpec, board_velocity  # noqa: E402
from tests.loopback import must_happen  # noqa: E402


class RosNode:
    """A bare DDS participant with the ROS 2 names and QoS: what ``ros2 topic pub/echo`` would be."""

    def __init__(self, domain: int, ns: str, cmd_type: Any) -> None:
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.p = DomainParticipant(domain)
        self.cmd_t = Topic(self.p, dds_topic(ns, "cmd_vel"), cmd_type, qos=ros_qos())
        self.odom_t = Topic(self.p, dds_topic(ns, "odom"), msgs.Odometry, qos=ros_qos())
        self.writer = DataWriter(self.p, self.cmd_t, qos=ros_qos())
        self.reader: Any = DataReader(self.p, self.odom_t, qos=ros_qos())
        self.odom: list[tuple[float, Any]] = []

    def poll(self) -> int:
        """Take the odometry that arrived; the number of samples taken so far."""
        for msg in self.reader.take(N=64):
            if isinstance(msg, msgs.Odometry):
                self.odom.append((time.monotonic(), msg))
        return len(self.odom)

    def close(self) -> None:
        delete_entities(self.reader, self.writer, self.cmd_t, self.odom_t, self.p)


@pytest.fixture
def domain() -> int:
    return unused_domain_id()


@pytest.fixture
def fleet(domain: int) -> Iterator[DdsFleet]:
    specs = [
        StandInSpec("tb3_0", domain, "Twist", "waffle_pi", start_pose=(1.0, 2.0, math.pi / 2)),
        StandInSpec("tb3_1", domain, "TwistStamped", "burger", clock_offset_s=-3.0),
    ]
    with DdsFleet(specs) as f:
        yield f


@pytest.fixture
def node0(domain: int) -> Iterator[RosNode]:
    node = RosNode(domain, "tb3_0", msgs.Twist)
    try:
        yield node
    finally:
        node.close()


def test_board_steps_of_a_hundredth_truncated_toward_zero_then_clamped() -> None:
    assert board_velocity(0.157, 0.26) == 0.15
    assert board_velocity(-0.157, 0.26) == -0.15
    assert board_velocity(0.305, 0.26) == 0.26
    assert board_velocity(-5.0, 1.82) == -1.82
    assert board_velocity(float("nan"), 1.82) == 0.0


def test_odometry_starts_at_zero_at_about_20_hz_with_namespaced_frames(fleet: DdsFleet, node0: RosNode) -> None:
    must_happen(lambda: node0.poll() > 0, what="first odometry")
    first = node0.odom[0][1]
    assert first.pose.pose.position.x == 0.0 and first.pose.pose.position.y == 0.0
    assert first.pose.pose.orientation.yaw() == 0.0
    assert first.header.frame_id == "tb3_0/odom" and first.child_frame_id == "tb3_0/base_footprint"
    n0 = len(node0.odom)
    must_happen(lambda: node0.poll() >= n0 + 41, what="41 more odometry samples")
    arrivals = [t for t, _ in node0.odom[n0:]]
    rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    assert 10.0 < rate < 30.0, f"odometry at {rate:.1f} Hz, turtlebot3_node publishes every 50 ms"


def test_last_command_is_kept_and_odometry_integrates_it(fleet: DdsFleet, node0: RosNode) -> None:
    robot = fleet["tb3_0"]
    must_happen(lambda: robot.matched_writers() == 1, what="the cmd_vel writer matched")
    node0.writer.write(msgs.twist_command(0.157, 0.0))  # one command, never repeated
    must_happen(lambda: robot.commands.received == 1, what="the command")
    assert robot.applied == (0.15, 0.0)

    def driven_past(x: float) -> bool:
        node0.poll()
        return bool(node0.odom) and node0.odom[-1][1].pose.pose.position.x > x

    must_happen(lambda: driven_past(0.15), what="odometry past 0.15 m")  # still driving over 1 s after the one command
    late = node0.odom[-1][1]
    assert late.twist.twist.linear.x == pytest.approx(0.15)
    np.testing.assert_allclose(late.pose.pose.position.y, 0.0, atol=1e-9)
    world = robot.world_pose()  # start (1, 2) heading +y: odometry x becomes fleet y
    np.testing.assert_allclose(world[:2], [1.0, 2.0 + robot.pose[0]], atol=1e-9)
    np.testing.assert_allclose(world[2], math.pi / 2, atol=1e-9)


def test_commands_over_the_limits_are_clamped_and_recorded(fleet: DdsFleet, node0: RosNode) -> None:
    robot = fleet["tb3_0"]
    must_happen(lambda: robot.matched_writers() == 1, what="the cmd_vel writer matched")
    node0.writer.write(msgs.twist_command(0.5, -3.0))
    must_happen(lambda: robot.commands.received == 1, what="the command")
    assert robot.applied == (0.26, -1.82)
    assert robot.commands.over_limit == 1
    assert robot.commands.max_abs_linear == 0.5 and robot.commands.max_abs_angular == 3.0


def test_a_jazzy_stand_in_takes_twist_stamped_and_has_a_skewed_clock(fleet: DdsFleet, domain: int) -> None:
    node = RosNode(domain, "tb3_1", msgs.TwistStamped)
    try:
        robot = fleet["tb3_1"]
        must_happen(lambda: robot.matched_writers() == 1, what="the TwistStamped writer matched")
        node.writer.write(msgs.TwistStamped(twist=msgs.twist_command(0.1, 0.5)))
        must_happen(lambda: robot.commands.received == 1, what="the command")
        assert robot.applied == (0.1, 0.5)
        must_happen(lambda: node.poll() > 0, what="odometry")
        skew = node.odom[-1][1].header.stamp.to_ns() - time.time_ns()
        assert -3.5e9 < skew < -2.5e9
    finally:
        node.close()


def test_muted_odometry_stops_while_commands_still_act(fleet: DdsFleet, node0: RosNode) -> None:
    robot = fleet["tb3_0"]
    must_happen(lambda: node0.poll() > 2, what="odometry")
    robot.mute_odometry()
    node0.writer.write(msgs.twist_command(0.1, 0.0))
    # the physics step that takes the command began after the mute: every odometry sample is published by now
    must_happen(lambda: robot.commands.received == 1, what="the command")
    published = robot.odom_published
    must_happen(lambda: robot.pose[0] > 0.02, what="the robot driving")  # 0.2 s of steps that published nothing
    node0.poll()
    assert robot.odom_published == published
    assert all(m.pose.pose.position.x == 0.0 for _, m in node0.odom)  # none from after the command reached the node
    robot.mute_odometry(False)
    must_happen(lambda: node0.poll() > 0 and node0.odom[-1][1].pose.pose.position.x > 0.0, what="odometry again")


def test_duplicate_names_are_refused(domain: int) -> None:
    with pytest.raises(ValueError, match="two stand-ins named 'tb3_0'"):
        DdsFleet([StandInSpec("tb3_0", domain), StandInSpec("tb3_0", domain)])
