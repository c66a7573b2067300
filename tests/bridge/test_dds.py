"""The ``dds`` backend over real Cyclone DDS on loopback, against TurtleBot3 stand-ins in their own domain."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()
pytest.importorskip("cyclonedds")

from agent import codec  # noqa: E402
from agent.defaults import ROBOT_MODELS  # noqa: E402
from bridge import dds_types as msgs  # noqa: E402
from bridge.dds import DdsLink, open_link  # noqa: E402
from bridge.errors import LinkError  # noqa: E402
from bridge.link import CmdVelType, LinkSettings, OdometrySample, VelocityCommand  # noqa: E402
from bridge.linkbase import cmd_vel_verdict  # noqa: E402
from bridge.rosnames import dds_topic, dds_type_name  # noqa: E402
from simfleet.standins.dds import DdsFleet  # noqa: E402
from simfleet.standins.tb3 import StandInSpec  # noqa: E402
from tests.bridge.golden import ODOMETRY_FIELDS, ODOMETRY_HEX, TWIST_HEX, TWIST_STAMPED_HEX  # noqa: E402
from tests.bridge.refusal import assert_refuses_to_drive  # noqa: E402
from tests.loopback import must_happen  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
V_MAX, W_MAX = ROBOT_MODELS["waffle_pi"].v_max, ROBOT_MODELS["waffle_pi"].w_max


@pytest.fixture
def domain() -> int:
    return unused_domain_id()


@pytest.fixture
def standins(domain: int) -> Iterator[DdsFleet]:
    specs = [
        StandInSpec("tb3_0", domain, "TwistStamped", "waffle_pi"),
        StandInSpec("tb3_1", domain, "Twist", "burger"),
    ]
    with DdsFleet(specs) as fleet:
        yield fleet


def test_idl_types_serialize_to_the_golden_cdr_and_match_the_codec() -> None:
    twist = msgs.twist_command(0.2, -0.5)
    stamped = msgs.TwistStamped(
        header=msgs.Header(stamp=msgs.Time(sec=12, nanosec=301), frame_id="base_link"), twist=twist
    )
    assert twist.serialize().hex() == TWIST_HEX
    assert stamped.serialize().hex() == TWIST_STAMPED_HEX
    assert codec.encode_cmd_vel("Twist", 0.2, -0.5).hex() == TWIST_HEX
    assert codec.encode_cmd_vel("TwistStamped", 0.2, -0.5, 12_000_000_301, "base_link").hex() == TWIST_STAMPED_HEX
    raw = bytes.fromhex(ODOMETRY_HEX)
    msg = msgs.Odometry.deserialize(raw)
    assert msg.serialize() == raw == codec.encode_odometry(codec.Odometry2D(**ODOMETRY_FIELDS))
    assert msg.header.stamp.to_ns() == 3_000_000_007 and msg.child_frame_id == "tb3_0/base_footprint"
    assert msg.pose.pose.orientation.yaw() == 0.0
    assert msg.pose.pose.position.x == 1.5 and msg.twist.twist.angular.z == -0.2
    turned = msgs.Odometry(pose=msgs.PoseWithCovariance(pose=msgs.Pose(orientation=msgs.Quaternion.from_yaw(0.3))))
    assert math.isclose(codec.decode_odometry(turned.serialize()).yaw, 0.3, abs_tol=1e-12)


def test_type_names_are_the_ros2_dds_names() -> None:
    assert msgs.Twist.__idl_typename__ == "geometry_msgs::msg::dds_::Twist_"
    assert msgs.TwistStamped.__idl_typename__ == "geometry_msgs::msg::dds_::TwistStamped_"
    assert msgs.Odometry.__idl_typename__ == "nav_msgs::msg::dds_::Odometry_"
    assert dds_type_name(codec.ODOMETRY) == msgs.Odometry.__idl_typename__
    assert dds_topic("/tb3_0/", "cmd_vel") == "rt/tb3_0/cmd_vel" and dds_topic("", "odom") == "rt/odom"


def test_commands_reach_each_robot_in_its_type_and_odometry_comes_back(standins: DdsFleet, domain: int) -> None:
    received: list[OdometrySample] = []
    with (
        open_link(
            LinkSettings(robot="tb3_0", cmd_vel_type="TwistStamped", ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX)
        ) as l0,
        open_link(
            LinkSettings(robot="tb3_1", cmd_vel_type="Twist", ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX)
        ) as l1,
    ):
        assert isinstance(l0, DdsLink) and isinstance(l1, DdsLink)
        l0.set_odometry_handler(received.append)
        must_happen(lambda: l0.matched_subscribers() == 1 and l1.matched_subscribers() == 1, what="cmd_vel matched")
        must_happen(lambda: l0.matched_publishers() == 1, what="odom matched")

        def both_took(n: int) -> Callable[[], bool]:
            return lambda: standins["tb3_0"].commands.received == n and standins["tb3_1"].commands.received == n

        for i in range(1, 11):  # one at a time: each is taken before the next, whatever the readers' history depth
            l0.send_velocity(VelocityCommand(0.15, 0.4, stamp_ns=time.time_ns(), frame_id="tb3_0/base_link"))
            l1.send_velocity(VelocityCommand(-0.1, 1.0))
            must_happen(both_took(i), what=f"command {i} at the stand-ins")
        assert standins["tb3_0"].commands.last == (0.15, 0.4)
        assert standins["tb3_1"].commands.last == (-0.1, 1.0)
        must_happen(lambda: len(received) > 5 and received[-1].linear_x > 0, what="odometry with the new twist")
        last = received[-1]
        assert last.frame_id == "tb3_0/odom" and last.child_frame_id == "tb3_0/base_footprint"
        assert last.linear_x == pytest.approx(0.15) and last.angular_z == pytest.approx(0.4)
        assert abs(last.stamp_ns - time.time_ns()) < 5e9
        assert l0.stats.cmd_sent == 10 and l0.stats.odom_received == len(received)
        assert l1.stats.odom_received == 0  # no handler installed: dropped and counted
        must_happen(lambda: l1.stats.odom_unhandled > 0, what="unhandled odometry counted")


def test_a_twist_writer_does_not_match_a_jazzy_robot_and_discovery_shows_why(standins: DdsFleet, domain: int) -> None:
    with open_link(
        LinkSettings(robot="tb3_0", cmd_vel_type="Twist", ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX)
    ) as link:
        assert isinstance(link, DdsLink)
        readers, writers = link.discovered(timeout_s=1.0)
        assert [r.type_name for r in readers] == ["geometry_msgs::msg::dds_::TwistStamped_"]
        assert [w.type_name for w in writers] == ["nav_msgs::msg::dds_::Odometry_"] and writers[0].reliable
        link.send_velocity(VelocityCommand(0.1, 0.0))
        assert link.matched_subscribers() == 0
        robot = standins["tb3_0"]
        # a fence: a TwistStamped writer, created after the Twist was sent, reaches the robot; the Twist never did
        stamped_settings = LinkSettings(
            robot="tb3_0", cmd_vel_type="TwistStamped", ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX
        )
        with open_link(stamped_settings) as stamped:
            assert isinstance(stamped, DdsLink)
            must_happen(lambda: stamped.matched_subscribers() == 1, what="the TwistStamped writer matched")
            stamped.send_velocity(VelocityCommand(0.05, 0.0))
            must_happen(lambda: robot.commands.received > 0, what="the TwistStamped command")
        assert [(v, w) for _, v, w in robot.commands.history] == [(0.05, 0.0)]
        assert link.matched_subscribers() == 0


def test_non_finite_or_misframed_odometry_is_counted_and_dropped(domain: int) -> None:
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from bridge.dds import delete_entities, ros_qos

    got: list[OdometrySample] = []
    participant = DomainParticipant(domain)
    topic = Topic(participant, "rt/tb3_5/odom", msgs.Odometry, qos=ros_qos())
    writer = DataWriter(participant, topic, qos=ros_qos())
    try:
        with open_link(LinkSettings(robot="tb3_5", ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX)) as link:
            assert isinstance(link, DdsLink)
            link.set_odometry_handler(got.append)
            must_happen(lambda: link.matched_publishers() == 1, what="odom matched")

            def odometry() -> msgs.Odometry:
                return msgs.Odometry(header=msgs.Header(frame_id="tb3_5/odom"), child_frame_id="tb3_5/base_footprint")

            bad = odometry()
            bad.pose.pose.position.x = float("nan")
            writer.write(bad)
            writer.write(msgs.Odometry(header=msgs.Header(frame_id="map"), child_frame_id="base_footprint"))
            writer.write(odometry())
            must_happen(lambda: link.stats.odom_malformed == 1 and link.stats.odom_received == 1, what="all samples")
            assert len(got) == 1 and got[0].x == 0.0 and link.stats.odom_wrong_frame == 1
    finally:
        delete_entities(writer, topic, participant)


def test_a_pose_source_is_read_from_a_dds_writer(domain: int) -> None:
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from agent.sources import PoseSpec
    from bridge.dds import delete_entities, ros_qos
    from bridge.pose import PoseSample, pose_source

    got: list[PoseSample] = []
    participant = DomainParticipant(domain)
    topic = Topic(participant, "rt/tb3_5/amcl_pose", msgs.PoseWithCovarianceStamped, qos=ros_qos())
    writer = DataWriter(participant, topic, qos=ros_qos())
    source = pose_source(PoseSpec.model_validate("amcl"), "tb3_5")
    settings = LinkSettings(robot="tb3_5", ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX, pose=source)
    try:
        with open_link(settings) as link:
            link.set_pose_handler(got.append)
            must_happen(lambda: writer.get_publication_matched_status().current_count == 1, what="amcl_pose matched")
            orientation = msgs.Quaternion.from_yaw(0.4)
            pose = msgs.PoseWithCovariance(pose=msgs.Pose(position=msgs.Point(x=1.5, y=-0.5), orientation=orientation))
            header = msgs.Header(stamp=msgs.Time(sec=7), frame_id="map")
            writer.write(msgs.PoseWithCovarianceStamped(header=header, pose=pose))
            must_happen(lambda: len(got) == 1, what="one pose")
    finally:
        delete_entities(writer, topic, participant)
    assert (got[0].x, got[0].y, got[0].stamp_ns, got[0].frame_id) == (1.5, -0.5, 7_000_000_000, "map")
    assert got[0].yaw == pytest.approx(0.4)


def test_an_unnamespaced_robot_alone_in_its_domain(domain: int) -> None:
    with DdsFleet([StandInSpec("", domain, "Twist")]) as fleet:
        settings = LinkSettings(
            robot="tb3_9",
            cmd_vel_type="Twist",
            ros_domain_id=domain,
            options={"namespace": ""},
            v_max=V_MAX,
            w_max=W_MAX,
        )
        with open_link(settings) as link:
            assert isinstance(link, DdsLink) and link.cmd_topic == "rt/cmd_vel" and link.odom_topic == "rt/odom"
            must_happen(lambda: link.matched_subscribers() == 1, what="cmd_vel matched")
            link.send_velocity(VelocityCommand(0.05, 0.0))
            must_happen(lambda: fleet[""].commands.received == 1, what="the command")


def test_bad_domain_and_type_are_link_errors() -> None:
    with pytest.raises(LinkError, match=r"tb3_0: domain id must be an integer 0\.\.232, got 300"):
        open_link(LinkSettings(robot="tb3_0", ros_domain_id=300, v_max=V_MAX, w_max=W_MAX))
    with pytest.raises(LinkError, match=r"tb3_0: domain id must be an integer 0\.\.232, got 'seven'"):
        open_link(LinkSettings(robot="tb3_0", options={"domain_id": "seven"}, v_max=V_MAX, w_max=W_MAX))


def test_without_cyclonedds_the_package_imports_and_the_dds_backend_says_how_to_install() -> None:
    script = (
        "import sys\n"
        "sys.modules['cyclonedds'] = None\n"  # makes `import cyclonedds` raise ImportError
        "import bridge, bridge.link, bridge.dds, bridge.ddsconfig, bridge.rmw_zenoh\n"
        "import simfleet.standins.dds, triform.cli\n"
        "triform.cli._register()\n"
        "from bridge.link import LinkSettings, open_link\n"
        "from bridge.errors import LinkError\n"
        "try:\n"
        "    open_link('dds', LinkSettings(robot='tb3_0', v_max=0.26, w_max=1.82))\n"
        "except LinkError as e:\n"
        "    print('LinkError:', e)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "LinkError: the dds backend needs the cyclonedds package: pip install 'triform[dds]'" in out.stdout


def test_the_cmd_vel_verdict_of_the_robots_readers() -> None:
    twist, stamped = (dds_type_name(codec.CMD_VEL_TYPENAMES[k]) for k in ("Twist", "TwistStamped"))
    assert cmd_vel_verdict(set(), "Twist", auto=False) == ("Twist", None, False)
    assert cmd_vel_verdict(set(), "Twist", auto=True)[:2] == (
        None,
        "no cmd_vel reader of the robot discovered yet (cmd_vel: auto)",
    )
    assert cmd_vel_verdict({twist}, "Twist", auto=False) == ("Twist", None, False)
    assert cmd_vel_verdict({twist}, "TwistStamped", auto=True) == ("Twist", None, False)
    kind, why, mismatch = cmd_vel_verdict({stamped}, "Twist", auto=False)
    assert (kind, mismatch) == (None, True)
    assert why == (
        "the robot subscribes cmd_vel as TwistStamped but the fleet file says Twist (set cmd_vel: TwistStamped or auto)"
    )
    kind, why, mismatch = cmd_vel_verdict({twist, stamped}, "Twist", auto=True)
    assert kind is None and mismatch and why is not None and "Twist and TwistStamped" in why
    kind, why, mismatch = cmd_vel_verdict({"std_msgs::msg::dds_::String_"}, "Twist", auto=False)
    assert kind is None and mismatch and why is not None and "neither Twist nor TwistStamped" in why


@pytest.mark.parametrize(("robot", "configured"), [("tb3_1", "TwistStamped"), ("tb3_0", "Twist")])
def test_a_robot_reading_another_cmd_vel_type_is_refused_and_never_sent_a_command(
    standins: DdsFleet, domain: int, robot: str, configured: CmdVelType
) -> None:
    theirs = standins[robot].spec.cmd_vel_type
    settings = LinkSettings(robot=robot, cmd_vel_type=configured, ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX)
    with open_link(settings) as link:
        assert isinstance(link, DdsLink)
        assert_refuses_to_drive(link, theirs, configured, 5, "the mismatch seen through discovery")
        # a fence: a writer of the robot's own type reaches it; the refused commands never did
        fence = LinkSettings(robot=robot, cmd_vel_type=theirs, ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX)
        with open_link(fence) as right:
            assert isinstance(right, DdsLink)
            must_happen(lambda: right.matched_subscribers() == 1, what="the robot's own type matched")
            assert right.stats.cmd_vel_refusal is None
            right.send_velocity(VelocityCommand(0.0, 0.0))
            must_happen(lambda: standins[robot].commands.received > 0, what="the fence")
        assert [(v, w) for _, v, w in standins[robot].commands.history] == [(0.0, 0.0)]
        assert link.stats.cmd_vel_refusal is not None and link.matched_subscribers() == 0


def test_cmd_vel_auto_drives_a_twist_and_a_twiststamped_robot_in_their_own_types(
    standins: DdsFleet, domain: int
) -> None:
    links = [
        open_link(LinkSettings(robot=r, ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX, cmd_vel_auto=True))
        for r in ("tb3_0", "tb3_1")
    ]
    try:
        for link in links:
            assert isinstance(link, DdsLink)
            theirs = standins[link.robot].spec.cmd_vel_type
            must_happen(
                lambda link=link, theirs=theirs: link.sending == theirs and link.matched_subscribers() == 1,
                what=f"{link.robot} sending as {theirs}",
            )
            assert link.stats.cmd_vel_refusal is None
            link.send_velocity(VelocityCommand(0.1, 0.2))
        for r in ("tb3_0", "tb3_1"):
            must_happen(lambda r=r: standins[r].commands.received == 1, what=f"{r}'s command")
            assert [(v, w) for _, v, w in standins[r].commands.history] == [(0.1, 0.2)]
        assert all(link.stats.cmd_refused == 0 and link.stats.cmd_sent == 1 for link in links)
    finally:
        for link in links:
            link.close()
