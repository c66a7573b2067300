"""rmw_zenoh across releases: both attachment layouts (golden bytes built per the upstream sources), the robot's
layout detected and written back, and Humble's hash-less keys and tokens.

Sources (github.com/ros2/rmw_zenoh, ``rmw_zenoh_cpp/src/detail/attachment_helpers.cpp``):

- positional, commit 534747dca92adf15e1b1b975123037ca278db5ba: ``zenoh::ext::Serializer`` of int64 sequence_number,
  int64 source_timestamp, ``std::array<uint8_t, 16>`` source_gid (a sequence: LEB128 length 16, then the bytes);
- labelled, commit 5ae0e3af22780551c990c047d96f24901cf7cd72: ``ze_serializer_serialize_str("sequence_number")``,
  ``..._int64``, ``..._str("source_timestamp")``, ``..._int64``, ``..._str("source_gid")``,
  ``ze_serializer_serialize_buf(gid, 16)``: every string and buffer a LEB128 length, then its bytes.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

from agent import codec
from agent.defaults import ROBOT_MODELS
from agent.errors import CodecError
from bridge.link import LinkSettings, OdometrySample, VelocityCommand, open_link
from bridge.rmw_zenoh import NO_TYPE_HASH, Attachment, RmwZenohLink, attachment_setting, data_key, parse_token
from tests.bridge.golden import ODOMETRY_HEX
from tests.loopback import must_happen, router_and_client, zenoh_session

V_MAX, W_MAX = ROBOT_MODELS["waffle_pi"].v_max, ROBOT_MODELS["waffle_pi"].w_max
GID = bytes(range(0xA0, 0xB0))
SEQ, STAMP = 7, 1_700_000_000_123_456_789
STAMP_LE = "15cd853dfe9c9717"
POSITIONAL_HEX = "0700000000000000" + STAMP_LE + "10" + GID.hex()
LABELLED_HEX = (
    "0f" + b"sequence_number".hex() + "0700000000000000"
    + "10" + b"source_timestamp".hex() + STAMP_LE
    + "0a" + b"source_gid".hex() + "10" + GID.hex()
)  # fmt: skip


def test_golden_attachments_of_both_releases() -> None:
    att = Attachment(SEQ, STAMP, GID)
    assert att.pack("positional").hex() == POSITIONAL_HEX and len(bytes.fromhex(POSITIONAL_HEX)) == 33
    assert att.pack("labelled").hex() == LABELLED_HEX and len(bytes.fromhex(LABELLED_HEX)) == 77
    assert Attachment.unpack_format(bytes.fromhex(POSITIONAL_HEX)) == (att, "positional")
    assert Attachment.unpack_format(bytes.fromhex(LABELLED_HEX)) == (att, "labelled")


def test_golden_bytes_are_what_zenoh_ext_serializes() -> None:
    """The same layouts from zenoh's own serializer (the one rmw_zenoh uses), not from this project's code."""
    from zenoh.ext import Int64, z_serialize

    def ser(*parts: Any) -> str:
        return "".join(z_serialize(p).to_bytes().hex() for p in parts)

    assert ser(Int64(SEQ), Int64(STAMP), GID) == POSITIONAL_HEX
    assert ser("sequence_number", Int64(SEQ), "source_timestamp", Int64(STAMP), "source_gid", GID) == LABELLED_HEX


@pytest.mark.parametrize(
    ("raw", "problem"),
    [
        (bytes.fromhex(LABELLED_HEX)[:-1], "end inside a field"),
        (bytes.fromhex(LABELLED_HEX) + b"\x00", "1 bytes after the GID"),
        (bytes.fromhex(LABELLED_HEX.replace(b"source_timestamp".hex(), b"source_timestamq".hex())), "source_timestamp"),
        (bytes.fromhex(LABELLED_HEX.replace("0a" + b"source_gid".hex() + "10", "0a" + b"source_gid".hex() + "08"))
         [:-8], "a GID of 8 bytes"),
        (bytes.fromhex(POSITIONAL_HEX)[:-1], "32 bytes"),
    ],
)  # fmt: skip
def test_broken_attachments_are_codec_errors(raw: bytes, problem: str) -> None:
    with pytest.raises(CodecError, match=problem):
        Attachment.unpack(raw)


def test_attachment_setting() -> None:
    assert attachment_setting({}) is None and attachment_setting({"attachment": "auto"}) is None
    assert attachment_setting({"attachment": "labelled"}) == "labelled"
    with pytest.raises(ValueError, match="auto, positional or labelled"):
        attachment_setting({"attachment": "keyed"})


def test_humble_tokens_without_a_type_hash_parse() -> None:
    token = (
        "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%tb3_0/turtlebot3_node/%tb3_0%cmd_vel/"
        f"geometry_msgs::msg::dds_::Twist_/{NO_TYPE_HASH}/::,10:,:,:,,"
    )
    entity = parse_token(token)
    assert entity is not None and entity.type_hash == NO_TYPE_HASH and entity.topic == "/tb3_0/cmd_vel"
    assert entity.type_name == "geometry_msgs::msg::dds_::Twist_"


@pytest.fixture
def net() -> Iterator[tuple[Any, Any, str]]:
    with router_and_client() as (router, bridge_session, endpoint):
        yield router, bridge_session, endpoint


@pytest.mark.parametrize("fmt", ["positional", "labelled"])
def test_the_link_reads_either_layout_and_answers_in_the_robots(net: tuple[Any, Any, str], fmt: str) -> None:
    _, bridge_session, endpoint = net
    got: list[OdometrySample] = []
    commands: list[bytes] = []
    with zenoh_session("client", connect=[endpoint]) as robot:
        settings = LinkSettings(robot="tb3_0", session=bridge_session, v_max=V_MAX, w_max=W_MAX)
        with open_link("rmw_zenoh", settings) as link:
            assert isinstance(link, RmwZenohLink) and link.attachment_format == "positional"
            link.set_odometry_handler(got.append)
            robot.declare_subscriber(link.cmd_key, lambda s: commands.append(s.attachment.to_bytes()))
            odom = robot.declare_publisher(link.odom_key)
            must_happen(lambda: odom.matching_status.matching, what="the link's odom subscription routed")
            odom.put(bytes.fromhex(ODOMETRY_HEX), attachment=Attachment(1, time.time_ns(), GID).pack(fmt))  # type: ignore[arg-type]
            must_happen(lambda: len(got) == 1, what="one odometry sample")
            assert link.robot_format == fmt and link.attachment_format == fmt and link.stats.odom_malformed == 0
            must_happen(link.cmd_vel_matched, what="the robot's cmd_vel subscription")
            link.send_velocity(VelocityCommand(0.1, 0.0, stamp_ns=STAMP))
            must_happen(lambda: len(commands) == 1, what="one command")
    assert Attachment.unpack_format(commands[0]) == (Attachment(1, STAMP, link.gid), fmt)


def test_a_configured_layout_wins_and_humble_keys_carry_no_hash(net: tuple[Any, Any, str]) -> None:
    _, bridge_session, _ = net
    options = {"attachment": "labelled", "type_hash": "none"}
    settings = LinkSettings(robot="tb3_0", cmd_vel_type="Twist", session=bridge_session, options=options,
                            v_max=V_MAX, w_max=W_MAX)  # fmt: skip
    with open_link("rmw_zenoh", settings) as link:
        assert isinstance(link, RmwZenohLink) and link.attachment_format == "labelled"
        assert link.cmd_key == data_key(0, "/tb3_0/cmd_vel", codec.TWIST, NO_TYPE_HASH)
        assert link.cmd_key.endswith("/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported")
        assert all(t.endswith("triform_bridge") or NO_TYPE_HASH in t for t in link.tokens.values())
