"""The ros2dds link over real Zenoh: CDR on the keys of zenoh-bridge-ros2dds, bad odometry counted."""

from __future__ import annotations

import pytest

from agent import codec, keys
from agent.codec import Odometry2D
from agent.defaults import ROBOT_MODELS
from agent.transport import Received
from bridge.link import CmdVelType, LinkSettings, OdometrySample, RobotLink, VelocityCommand, open_link
from bridge.ros2dds import Ros2DdsLink
from tests.bridge.refusal import assert_refuses_to_drive
from tests.loopback import client, must_happen, router_session

V_MAX, W_MAX = ROBOT_MODELS["waffle_pi"].v_max, ROBOT_MODELS["waffle_pi"].w_max


def test_ros2dds_link_sends_cmd_vel_and_delivers_odometry() -> None:
    with router_session() as ep, client(ep, "bridge") as tb, client(ep, "robot") as tr:
        sent: list[Received] = []
        tr.subscribe(keys.cmd_vel("tb3_0"), sent.append)
        got: list[OdometrySample] = []
        with open_link("ros2dds", LinkSettings("tb3_0", "Twist", tb.session, v_max=V_MAX, w_max=W_MAX)) as link:
            assert isinstance(link, RobotLink) and isinstance(link, Ros2DdsLink)
            link.set_odometry_handler(got.append)
            odom = tr.publisher(keys.odom("tb3_0"))
            raw = codec.encode_odometry(Odometry2D(1.0, 2.0, 0.5, 0.1, 0.2, 7))
            must_happen(odom.matching, what="the link's odom subscription routed")  # no put is dropped from here on
            odom.put(raw)
            must_happen(lambda: len(got) == 1, what="the odometry")
            n_ok = odom.count
            odom.put(b"\x00\x01\x00\x00 not odometry")
            odom.put(codec.encode_cmd_vel("Twist", 0.1, 0.1))
            must_happen(lambda: link.stats.odom_malformed == 2, what="two malformed counted")
            assert (got[-1].x, got[-1].y, got[-1].stamp_ns) == (1.0, 2.0, 7)
            assert link.stats.odom_received == n_ok
            must_happen(link.cmd_vel_matched, what="the robot's cmd_vel subscription routed")
            link.send_velocity(VelocityCommand(0.1, -0.2))
            must_happen(lambda: len(sent) == link.stats.cmd_sent == 1, what="one cmd_vel")
            assert codec.decode_cmd_vel(sent[-1].payload, "Twist") == codec.CmdVel(0.1, -0.2)
            assert sent[-1].payload == codec.encode_cmd_vel("Twist", 0.1, -0.2)


@pytest.mark.parametrize(("theirs", "configured"), [("Twist", "TwistStamped"), ("TwistStamped", "Twist")])
def test_a_robot_whose_route_carries_another_cmd_vel_type_is_refused_and_never_spun(
    theirs: CmdVelType, configured: CmdVelType
) -> None:
    """zenoh-bridge-ros2dds's route token says what the robot reads; the wrong type is never put on the bare key."""
    from simfleet.standins.ros2dds import Ros2DdsFleet
    from simfleet.standins.tb3 import StandInSpec

    with (
        router_session() as ep,
        client(ep, "bridge") as tb,
        Ros2DdsFleet([StandInSpec("tb3_0", 0, theirs)], ep) as fleet,
    ):
        seen: list[Received] = []
        with client(ep, "listener") as tl:
            tl.subscribe(keys.cmd_vel("tb3_0"), seen.append)
            with open_link("ros2dds", LinkSettings("tb3_0", configured, tb.session, v_max=V_MAX, w_max=W_MAX)) as link:
                assert_refuses_to_drive(link, theirs, configured, 3, "the route token judged")
            with open_link("ros2dds", LinkSettings("tb3_0", theirs, tb.session, v_max=V_MAX, w_max=W_MAX)) as right:
                assert isinstance(right, Ros2DdsLink)
                must_happen(lambda: len(right.cmd_vel_readers()) == 1, what="the route token seen")
                must_happen(right.cmd_vel_matched, what="the robot's cmd_vel routed")
                assert right.stats.cmd_vel_refusal is None
                right.send_velocity(VelocityCommand(0.0, 0.0))
                must_happen(lambda: fleet["tb3_0"].commands.received > 0 and len(seen) > 0, what="the fence")
        assert [(v, w) for _, v, w in fleet["tb3_0"].commands.history] == [(0.0, 0.0)]
        assert len(seen) == 1 and fleet["tb3_0"].commands.malformed == 0
