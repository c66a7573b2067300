"""The rmw_zenoh backend: keys, attachments and liveliness tokens on a real Zenoh router, seen by a plain subscriber."""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from agent import codec
from agent.defaults import ROBOT_MODELS
from agent.errors import CodecError
from bridge.errors import LinkError
from bridge.link import CmdVelType, LinkSettings, OdometrySample, VelocityCommand, open_link
from bridge.rmw_zenoh import (
    Attachment,
    QosProfile,
    RmwZenohLink,
    data_key,
    entity_gid,
    entity_token,
    graph,
    node_token,
    parse_token,
)
from tests.bridge.golden import ODOMETRY_FIELDS, ODOMETRY_HEX, TWIST_HEX, TWIST_STAMPED_HEX
from tests.bridge.refusal import assert_refuses_to_drive
from tests.loopback import must_happen, router_and_client, zenoh_session

# Type hashes of ROS 2 Jazzy, as rmw_zenoh puts them in keys (checked against rosidl's generated values).
TWIST_HASH = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
TWIST_STAMPED_HASH = "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
ODOMETRY_HASH = "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
CMD_KEY = f"0/tb3_0/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/{TWIST_STAMPED_HASH}"
ODOM_KEY = f"0/tb3_0/odom/nav_msgs::msg::dds_::Odometry_/{ODOMETRY_HASH}"

V_MAX, W_MAX = ROBOT_MODELS["waffle_pi"].v_max, ROBOT_MODELS["waffle_pi"].w_max


def test_type_hashes_from_the_typestore_are_jazzys() -> None:
    assert codec.rihs01("geometry_msgs/msg/Twist") == TWIST_HASH
    assert codec.rihs01("geometry_msgs/msg/TwistStamped") == TWIST_STAMPED_HASH
    assert codec.rihs01("nav_msgs/msg/Odometry") == ODOMETRY_HASH
    assert codec.rihs01("std_msgs/msg/String") == STRING_HASH


def test_data_keys_follow_the_design() -> None:
    assert data_key(0, "/tb3_0/cmd_vel", codec.TWIST_STAMPED, TWIST_STAMPED_HASH) == CMD_KEY
    assert data_key(0, "/tb3_0/odom", codec.ODOMETRY, ODOMETRY_HASH) == ODOM_KEY
    # design.md's own examples
    assert (
        data_key(0, "/chatter", "std_msgs/msg/String", STRING_HASH)
        == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )
    assert (
        data_key(0, "/robot1/chatter", "std_msgs/msg/String", STRING_HASH)
        == f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    )


def test_qos_and_tokens_reproduce_the_design_examples() -> None:
    assert QosProfile(depth=10).token() == "::,10:,:,:,,"
    assert QosProfile(depth=42).token() == "::,:,:,:,,"
    assert QosProfile(reliable=False, transient_local=True, keep_all=True, depth=5).token() == "2:1:2,5:,:,:,,"
    talker = entity_token(2, "8b20917502ee955ac4476e0266340d5c", 0, 10, "MP", "/", "talker", "/chatter",
                          "std_msgs/msg/String", STRING_HASH, QosProfile(depth=7))  # fmt: skip
    assert talker == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
        f"{STRING_HASH}/::,7:,:,:,,"
    )
    listener = node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "/", "listener")
    assert listener == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    parsed = parse_token(talker)
    assert parsed is not None and parsed.kind == "MP" and parsed.topic == "/chatter" and parsed.namespace == "/"
    assert parsed.type_name == "std_msgs::msg::dds_::String_" and parsed.qos == "::,7:,:,:,,"
    node = parse_token(node_token(0, "ab", 0, "/tb3_0", "turtlebot3_node"))
    assert node is not None and node.namespace == "/tb3_0" and node.node_name == "turtlebot3_node"
    assert parse_token("tb3_0/odom") is None and parse_token("@ros2_lv/x/a/0/0/NN/%/%/n") is None


def test_attachment_is_33_bytes_of_the_documented_layout() -> None:
    gid = bytes(range(16))
    raw = Attachment(5, 1_700_000_000_123_456_789, gid).pack()
    assert len(raw) == 33
    assert raw.hex() == "0500000000000000" + "15cd853dfe9c9717" + "10" + gid.hex()
    assert struct.unpack("<q", raw[8:16])[0] == 1_700_000_000_123_456_789
    assert Attachment.unpack(raw) == Attachment(5, 1_700_000_000_123_456_789, gid)
    with pytest.raises(CodecError, match="32 bytes, expected 33"):
        Attachment.unpack(raw[:-1])
    with pytest.raises(CodecError, match="GID length byte is 8"):
        Attachment.unpack(raw[:16] + b"\x08" + raw[17:])


def test_gids_are_stable_and_distinct() -> None:
    a = entity_gid("@ros2_lv/0/x/0/1/MP/%/%tb3_0/triform_bridge/%tb3_0%cmd_vel/t/h/q")
    assert a == entity_gid("@ros2_lv/0/x/0/1/MP/%/%tb3_0/triform_bridge/%tb3_0%cmd_vel/t/h/q") and len(a) == 16
    assert a != entity_gid("@ros2_lv/0/x/0/1/MP/%/%tb3_1/triform_bridge/%tb3_1%cmd_vel/t/h/q")


@pytest.fixture
def net() -> Iterator[tuple[Any, Any, str]]:
    with router_and_client() as (router, bridge_session, endpoint):
        yield router, bridge_session, endpoint


class Capture:
    """A plain Zenoh subscriber (no triform code): every sample's key, payload and attachment."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes, bytes | None]] = []
        self.tokens: dict[str, bool] = {}
        self._lock = threading.Lock()

    def on_sample(self, s: Any) -> None:
        with self._lock:
            att = None if s.attachment is None else s.attachment.to_bytes()
            self.samples.append((str(s.key_expr), s.payload.to_bytes(), att))

    def on_token(self, s: Any) -> None:
        import zenoh

        with self._lock:
            self.tokens[str(s.key_expr)] = s.kind == zenoh.SampleKind.PUT


def test_on_the_wire_a_jazzy_robot_sees_a_normal_publisher_and_subscriber(net: tuple[Any, Any, str]) -> None:
    _, bridge_session, endpoint = net
    cap = Capture()
    with zenoh_session("client", connect=[endpoint]) as robot:
        robot.declare_subscriber("*/tb3_0/cmd_vel/**", cap.on_sample)
        robot.liveliness().declare_subscriber("@ros2_lv/**", cap.on_token, history=True)
        settings = LinkSettings(
            robot="tb3_0", cmd_vel_type="TwistStamped", session=bridge_session, v_max=V_MAX, w_max=W_MAX
        )
        link = open_link("rmw_zenoh", settings)
        assert isinstance(link, RmwZenohLink)
        zid = str(bridge_session.zid())
        expected_tokens = {
            f"@ros2_lv/0/{zid}/0/0/NN/%/%tb3_0/triform_bridge",
            f"@ros2_lv/0/{zid}/0/1/MP/%/%tb3_0/triform_bridge/%tb3_0%cmd_vel/"
            f"geometry_msgs::msg::dds_::TwistStamped_/{TWIST_STAMPED_HASH}/::,10:,:,:,,",
            f"@ros2_lv/0/{zid}/0/2/MS/%/%tb3_0/triform_bridge/%tb3_0%odom/"
            f"nav_msgs::msg::dds_::Odometry_/{ODOMETRY_HASH}/::,10:,:,:,,",
        }
        with link:
            must_happen(lambda: set(cap.tokens) == expected_tokens, what="the three liveliness tokens")
            graph_of_tb3_0 = {("NN", None), ("MP", "/tb3_0/cmd_vel"), ("MS", "/tb3_0/odom")}
            must_happen(
                lambda: {(e.kind, e.topic) for e in graph(robot, 0) if e.namespace == "/tb3_0"} == graph_of_tb3_0,
                what="the node, publisher and subscription in a liveliness query of domain 0",
            )
            must_happen(link.cmd_vel_matched, what="the robot's cmd_vel subscription routed to the bridge")
            for _ in range(3):
                link.send_velocity(VelocityCommand(0.2, -0.5, stamp_ns=12_000_000_301, frame_id="base_link"))
            link.send_velocity(VelocityCommand(0.0, 0.0))  # a fence: in order after the three, on the same route
            must_happen(lambda: len(cap.samples) >= 4, what="three cmd_vel samples and the fence")
            assert len(cap.samples) == 4 and codec.decode_cmd_vel(cap.samples[3][1], "TwistStamped").linear_x == 0.0
        must_happen(lambda: not any(cap.tokens.values()), what="the tokens withdrawn on close")
    gid = entity_gid(next(t for t in expected_tokens if "/MP/" in t))
    for n, (key, payload, att) in enumerate(cap.samples[:3], start=1):
        assert key == CMD_KEY
        assert payload.hex() == TWIST_STAMPED_HEX
        assert codec.decode_cmd_vel(payload, "TwistStamped") == codec.CmdVel(0.2, -0.5, 12_000_000_301, "base_link")
        assert att is not None and len(att) == 33
        seq, stamp, gid_len = struct.unpack("<qqB", att[:17])
        assert (seq, gid_len, att[17:]) == (n, 16, gid)
        assert stamp == 12_000_000_301  # the command's stamp is the sample's source timestamp


def test_humble_style_twist_in_another_domain(net: tuple[Any, Any, str]) -> None:
    _, bridge_session, endpoint = net
    cap = Capture()
    with zenoh_session("client", connect=[endpoint]) as robot:
        robot.declare_subscriber("**", cap.on_sample)
        settings = LinkSettings(
            robot="tb3_1", cmd_vel_type="Twist", session=bridge_session, ros_domain_id=7, v_max=V_MAX, w_max=W_MAX
        )
        with open_link("rmw_zenoh", settings) as link:
            assert isinstance(link, RmwZenohLink)
            must_happen(link.cmd_vel_matched, what="the robot's cmd_vel subscription routed to the bridge")
            link.send_velocity(VelocityCommand(0.2, -0.5))
            must_happen(lambda: len(cap.samples) == 1, what="one cmd_vel sample")
    key, payload, att = cap.samples[0]
    assert key == f"7/tb3_1/cmd_vel/geometry_msgs::msg::dds_::Twist_/{TWIST_HASH}"
    assert payload.hex() == TWIST_HEX and att is not None and len(att) == 33


def test_odometry_from_an_rmw_zenoh_publisher_is_decoded_and_bad_samples_dropped(net: tuple[Any, Any, str]) -> None:
    _, bridge_session, endpoint = net
    got: list[OdometrySample] = []
    with zenoh_session("client", connect=[endpoint]) as robot:
        settings = LinkSettings(robot="tb3_0", session=bridge_session, v_max=V_MAX, w_max=W_MAX)
        with open_link("rmw_zenoh", settings) as link:
            assert isinstance(link, RmwZenohLink)
            link.set_odometry_handler(got.append)
            odom = robot.declare_publisher(ODOM_KEY)
            must_happen(lambda: odom.matching_status.matching, what="the link's odom subscription routed")
            gid = bytes(16)
            good = bytes.fromhex(ODOMETRY_HEX)
            odom.put(good, attachment=Attachment(1, time.time_ns(), gid).pack())
            odom.put(good)  # no attachment: not what rmw_zenoh sends
            odom.put(good[:-8], attachment=Attachment(2, time.time_ns(), gid).pack())  # truncated CDR
            odom.put(good, attachment=Attachment(5, time.time_ns(), gid).pack())  # 2..4 never arrived
            must_happen(lambda: link.stats.odom_received == 2 and link.stats.odom_malformed == 2, what="four samples")
            assert link.lost == 2  # 3 and 4 never arrived
    sample = got[0]
    fields = {k: getattr(sample, k) for k in ODOMETRY_FIELDS}
    assert fields == ODOMETRY_FIELDS


def test_links_need_a_session_and_a_sane_domain() -> None:
    with pytest.raises(LinkError, match="tb3_0: the rmw_zenoh link needs a Zenoh session"):
        open_link("rmw_zenoh", LinkSettings(robot="tb3_0", v_max=V_MAX, w_max=W_MAX))
    with (
        zenoh_session("peer") as session,
        pytest.raises(LinkError, match=r"tb3_0: domain id must be an integer 0\.\.232, got 999"),
    ):
        open_link(
            "rmw_zenoh",
            LinkSettings(robot="tb3_0", session=session, options={"domain_id": 999}, v_max=V_MAX, w_max=W_MAX),
        )


@pytest.mark.parametrize(("theirs", "configured"), [("Twist", "TwistStamped"), ("TwistStamped", "Twist")])
def test_a_robot_subscribing_another_cmd_vel_type_is_refused_from_its_token_and_gets_nothing(
    net: tuple[Any, Any, str], theirs: CmdVelType, configured: CmdVelType
) -> None:
    from simfleet.standins.rmw_zenoh import RmwZenohFleet
    from simfleet.standins.tb3 import StandInSpec

    _, bridge_session, endpoint = net
    with RmwZenohFleet([StandInSpec("tb3_0", 0, theirs, "waffle_pi")], endpoint) as robots:
        settings = LinkSettings(
            robot="tb3_0", cmd_vel_type=configured, session=bridge_session, v_max=V_MAX, w_max=W_MAX
        )
        with open_link("rmw_zenoh", settings) as link:
            assert_refuses_to_drive(link, theirs, configured, 3, "the robot's cmd_vel token judged")
            right = LinkSettings(
                robot="tb3_0", cmd_vel_type=theirs, session=bridge_session, v_max=V_MAX, w_max=W_MAX,
                options={"node_name": "fence"},
            )  # fmt: skip
            with open_link("rmw_zenoh", right) as fence:
                assert isinstance(fence, RmwZenohLink)
                must_happen(fence.cmd_vel_matched, what="the robot's own type routed")
                must_happen(lambda: len(fence.cmd_vel_readers()) == 1, what="the robot's cmd_vel token seen")
                assert fence.stats.cmd_vel_refusal is None
                fence.send_velocity(VelocityCommand(0.0, 0.0))
                must_happen(lambda: robots["tb3_0"].commands.received > 0, what="the fence")
        assert [(v, w) for _, v, w in robots["tb3_0"].commands.history] == [(0.0, 0.0)]
