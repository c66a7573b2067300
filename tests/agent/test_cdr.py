"""The one-struct CDR layouts: byte for byte rosbags' encoding, and decoding that agrees with rosbags' on anything."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent import cdr, codec
from agent.codec import (
    BridgeStatus,
    ControlPoint,
    ControlVelocity,
    FormationShape,
    LeaderVelocity,
    NetworkStatus,
    OperatorCommand,
    RelativePosition,
)
from agent.errors import CodecError

names = st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,12}", fullmatch=True)
text = st.text(max_size=20)  # frames and names that may be anything, for decoding to refuse
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
u32 = st.integers(0, 2**32 - 1)
stamps = st.integers(0, 2**31 * 10**9 - 1)  # int32 seconds, as builtin_interfaces/Time


def fleet_messages() -> st.SearchStrategy[codec.FleetMessage]:
    return st.one_of(
        st.builds(RelativePosition, st.one_of(names, text), text, stamps, u32, floats, floats, floats, floats, u32),
        st.builds(ControlPoint, names, st.one_of(names, text), stamps, u32, floats, floats, floats),
        st.builds(ControlVelocity, names, names, stamps, u32, u32, st.integers(0, 255), floats, floats),
        st.builds(LeaderVelocity, names, stamps, u32, floats, floats),
        st.builds(OperatorCommand, stamps, st.integers(0, 255), u32),
        st.builds(FormationShape, stamps, u32, text),
        st.builds(NetworkStatus, stamps, *[st.integers(0, 2**63)] * 6),
    )


def outcome(decode: object, raw: bytes, cls: type) -> object:
    try:
        return decode(raw, cls)  # type: ignore[operator]
    except CodecError as exc:
        return ("refused", str(exc))


@settings(max_examples=300, deadline=None)
@given(fleet_messages())
def test_a_flat_fleet_message_encodes_to_rosbags_bytes_and_decodes_as_rosbags_does(msg: codec.FleetMessage) -> None:
    raw = codec.encode(msg)
    assert raw == codec._encode_slow(msg)
    assert outcome(codec.decode, raw, type(msg)) == outcome(codec._decode_slow, raw, type(msg))


@settings(max_examples=400, deadline=None)
@given(fleet_messages(), st.data())
def test_a_damaged_payload_decodes_exactly_as_rosbags_decodes_it(msg: codec.FleetMessage, data: st.DataObject) -> None:
    raw = bytearray(codec.encode(msg))
    how = data.draw(st.sampled_from(["flip", "cut", "extend", "length"]))
    if how == "flip":
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    elif how == "cut":
        del raw[data.draw(st.integers(0, len(raw) - 1)) :]
    elif how == "extend":
        raw += data.draw(st.binary(min_size=1, max_size=9))
    else:  # the frame's length field (after the 8 bytes of stamp) says anything
        raw[12:16] = struct.pack("<I", data.draw(u32))
    cls = type(msg)
    assert outcome(codec.decode, bytes(raw), cls) == outcome(codec._decode_slow, bytes(raw), cls)


def test_a_value_out_of_its_wire_range_fails_to_encode_as_with_rosbags() -> None:
    for msg in (OperatorCommand(2**31 * 10**9, 0, 0), OperatorCommand(5, 0, 2**32)):
        with pytest.raises(struct.error) as slow:
            codec._encode_slow(msg)
        with pytest.raises(struct.error) as fast:
            codec.encode(msg)
        assert str(fast.value) == str(slow.value)


def test_the_hot_types_have_layouts_and_a_type_with_sequences_has_none() -> None:
    for typename in (RelativePosition.TYPENAME, ControlVelocity.TYPENAME, codec.ODOMETRY, codec.TWIST_STAMPED):
        assert codec.layout(typename) is not None
    assert codec.layout(codec.AgentStatus.TYPENAME) is None  # string[] and float64[]
    assert cdr.leaves(codec.typestore(), codec.AgentStatus.TYPENAME) is None


def test_odometry_encodes_to_the_bytes_of_rosbags_message() -> None:
    o = codec.Odometry2D(1.5, -2.25, 0.7, 0.12, -0.4, 1_700_000_000_123_456_789, "tb3_0/odom", "tb3_0/base_footprint")
    t = codec.typestore().types
    qx, qy, qz, qw = codec.quaternion_from_yaw(o.yaw)
    vec = t["geometry_msgs/msg/Vector3"]
    msg = t[codec.ODOMETRY](
        header=codec._header(o.stamp_ns, o.frame_id),
        child_frame_id=o.child_frame_id,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=o.x, y=o.y, z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            ),
            covariance=np.zeros(36),
        ),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t[codec.TWIST](linear=vec(x=o.linear_x, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=o.angular_z)),
            covariance=np.zeros(36),
        ),
    )
    raw = codec.encode_odometry(o)
    assert raw == codec._serialize(msg, codec.ODOMETRY)
    assert codec.decode_odometry(raw) == o


def test_odometry_with_bytes_after_it_is_left_to_rosbags() -> None:
    """A payload the layout does not take as canonical (padding after it, as some writers add) decodes exactly
    when rosbags decodes it."""
    o = codec.Odometry2D(0.5, 0.25, -1.0, 0.1, 0.2, 1_700_000_000_000_000_000)
    raw = codec.encode_odometry(o)
    lay = codec.layout(codec.ODOMETRY)
    assert lay is not None and lay.decode(raw) is not None
    taken = []
    for pad in range(1, 9):
        padded = raw + b"\x00" * pad
        assert lay.decode(padded) is None
        try:
            codec.deserialize(padded, codec.ODOMETRY)
        except CodecError:
            with pytest.raises(CodecError):
                codec.decode_odometry(padded)
        else:
            assert codec.decode_odometry(padded) == o
            taken.append(pad)
    assert taken == [1, 2, 3]  # rosbags takes up to 3 bytes of padding


def test_a_string_length_of_four_gigabytes_is_not_believed() -> None:
    raw = bytearray(codec.encode(RelativePosition("tb3_1", "world", 1, 1, 0.0, 0.0)))
    raw[12:16] = struct.pack("<I", 2**32 - 1)
    lay = codec.layout(RelativePosition.TYPENAME)
    assert lay is not None and lay.decode(bytes(raw)) is None
    with pytest.raises(CodecError):
        codec.decode(bytes(raw), RelativePosition)


def test_layouts_keep_a_bounded_number_of_structs_whatever_lengths_they_see() -> None:
    lay = cdr.Layout("test/Named", [("name", "", 1), ("x", "d", 1)])
    for n in range(3 * cdr.STRUCTS_KEPT):
        raw = lay.encode(("a" * n, float(n)))
        assert lay.decode(raw) == ["a" * n, float(n)]
    assert lay._struct.cache_info().currsize == cdr.STRUCTS_KEPT


def test_a_bridge_status_round_trips_through_its_layout() -> None:
    s = BridgeStatus("tb3_2", 5, 1, 10, 0, 9, 1, 9, 0, 30, 0.001, 0.004, latched=True, operator_seq=3, pose_received=2)
    raw = codec.encode(s)
    assert raw == codec._encode_slow(s)
    assert codec.decode(raw, BridgeStatus) == s
