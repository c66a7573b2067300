"""The one codec: golden CDR bytes, round trips, and every kind of bad payload refused with CodecError."""

from __future__ import annotations

import math
import struct
import threading

import numpy as np
import pytest

from agent import codec
from agent.codec import (
    AgentStatus,
    BridgeStatus,
    ControlPoint,
    ControlVelocity,
    NetworkStatus,
    Odometry2D,
    RelativePosition,
)
from agent.errors import CodecError

CDR_LE = b"\x00\x01\x00\x00"


def cdr_string(s: str) -> bytes:
    raw = s.encode() + b"\x00"
    return struct.pack("<I", len(raw)) + raw


def test_twist_golden_bytes_are_six_little_endian_doubles() -> None:
    raw = codec.encode_cmd_vel("Twist", 0.1, 0.5)
    assert raw == CDR_LE + struct.pack("<6d", 0.1, 0.0, 0.0, 0.0, 0.0, 0.5)
    assert raw.hex() == (
        "000100009a9999999999b93f0000000000000000000000000000000000000000000000000000000000000000000000000000e03f"
    )


def test_twist_stamped_golden_bytes() -> None:
    raw = codec.encode_cmd_vel("TwistStamped", 0.1, -0.5, 1_700_000_000_000_000_001, "tb3_0/base_footprint")
    head = struct.pack("<iI", 1_700_000_000, 1) + cdr_string("tb3_0/base_footprint")
    pad = b"\x00" * (-len(head) % 8)
    assert raw == CDR_LE + head + pad + struct.pack("<6d", 0.1, 0.0, 0.0, 0.0, 0.0, -0.5)
    assert raw.hex() == (
        "0001000000f1536501000000150000007462335f302f626173655f666f6f747072696e7400000000000000009a9999999999b93f"
        "0000000000000000000000000000000000000000000000000000000000000000000000000000e0bf"
    )


RELATIVE_POSITION_V0 = (
    "0001000000f1536515cd5b0706000000666c656574000000060000007462335f300000000700000000000000000000000000e03f"
    "000000000000f4bf"
)
"""A RelativePosition of the earlier format (no velocity), as agents before latency compensation sent it."""


RELATIVE_POSITION_V1 = RELATIVE_POSITION_V0 + "000000000000c03f000000000000b0bf"
"""A RelativePosition of the format before formation versions (velocity, no version)."""


def test_relative_position_golden_bytes() -> None:
    m = RelativePosition("tb3_0", "fleet", 1_700_000_000_123_456_789, 7, 0.5, -1.25, 0.125, -0.0625, 3)
    raw = codec.encode(m)
    assert raw.hex() == RELATIVE_POSITION_V1 + "03000000"
    body = struct.pack("<iI", 1_700_000_000, 123_456_789) + cdr_string("fleet") + b"\x00" * 2
    body += cdr_string("tb3_0") + b"\x00" * 2 + struct.pack("<I", 7) + b"\x00" * 4
    body += struct.pack("<4dI", 0.5, -1.25, 0.125, -0.0625, 3)
    assert raw == CDR_LE + body
    assert codec.decode(raw, RelativePosition) == m


def test_a_relative_position_without_a_version_decodes_as_version_0() -> None:
    m = codec.decode(bytes.fromhex(RELATIVE_POSITION_V1), RelativePosition)
    assert m == RelativePosition("tb3_0", "fleet", 1_700_000_000_123_456_789, 7, 0.5, -1.25, 0.125, -0.0625, 0)
    assert codec.LEGACY_RELATIVE_POSITION_V1 not in codec.fleet_typenames()


def test_a_formation_shape_round_trips_and_a_huge_one_is_refused() -> None:
    m = codec.FormationShape(5, 2, '{"agents": 3}')
    assert codec.decode(codec.encode(m), codec.FormationShape) == m
    with pytest.raises(CodecError, match="characters"):
        codec.decode(
            codec.encode(codec.FormationShape(5, 2, "x" * (codec.MAX_FORMATION_CHARS + 1))), codec.FormationShape
        )


def test_a_relative_position_of_the_earlier_format_decodes_with_zero_velocity() -> None:
    m = codec.decode(bytes.fromhex(RELATIVE_POSITION_V0), RelativePosition)
    assert m == RelativePosition("tb3_0", "fleet", 1_700_000_000_123_456_789, 7, 0.5, -1.25, 0.0, 0.0)
    with pytest.raises(CodecError):  # cut short: neither format
        codec.decode(bytes.fromhex(RELATIVE_POSITION_V0)[:-4], RelativePosition)
    assert codec.LEGACY_RELATIVE_POSITION not in codec.fleet_typenames()


def test_control_velocity_golden_bytes() -> None:
    raw = codec.encode(ControlVelocity("tb3_1", "fleet", 2_000_000_000, 3, 9, 1, 0.25, -0.125))
    assert raw.hex() == (
        "00010000020000000000000006000000666c656574000000060000007462335f3100000003000000090000000100000000000000"
        "000000000000d03f000000000000c0bf"
    )


AGENT_STATUS = AgentStatus(
    "tb3_1", 7, codec.STATE_RUNNING, ("tb3_0",), 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13,
    ("tb3_1", "tb3_0"), (0.001, -600.0), 14, 15, 16, 17, ("tb3_0",), 18, 19, 20,
)  # fmt: skip
BRIDGE_STATUS = BridgeStatus(
    "tb3_1", 8, codec.BRIDGE_DRIVING, 1, 2, 3, 4, 5, 6, 7, 0.01, 0.09, 10, 11, 12, 13, 14, 15, 0.5, -0.25, True, 17
)


def test_agent_status_golden_bytes() -> None:
    raw = codec.encode(AGENT_STATUS)
    assert raw.hex() == (
        "0001000000000000070000000100000000000000060000007462335f3100010001000000060000007462335f3000000000000000"
        "01000000000000000200000000000000030000000000000004000000000000000500000000000000060000000000000007000000"
        "00000000080000000000000009000000000000000a000000000000000b000000000000000c000000000000000d00000000000000"
        "02000000060000007462335f31000000060000007462335f3000000002000000fca9f1d24d62503f0000000000c082c0"
        "0e000000000000000f000000000000001000000000000000110000000000000001000000060000007462335f3000"
        "0000120000000000000013000000000000001400000000000000"
    )
    assert codec.decode(raw, AgentStatus) == AGENT_STATUS


def test_bridge_status_golden_bytes() -> None:
    raw = codec.encode(BRIDGE_STATUS)
    assert raw.hex() == (
        "0001000000000000080000000100000000000000060000007462335f310001000000000001000000000000000200000000000000"
        "030000000000000004000000000000000500000000000000060000000000000007000000000000007b14ae47e17a843f0ad7a370"
        "3d0ab73f0a000000000000000b000000000000000c000000000000000d000000000000000e000000000000000f00000000000000"
        "000000000000e03f000000000000d0bf"
        "01000000"  # latched, padding to 4
        "11000000"  # operator_seq 17
        "0000000000000000"  # pose_received 0 (aligned to 8 already)
        "0000000000000000"  # frames_refused 0
    )
    assert codec.decode(raw, BridgeStatus) == BRIDGE_STATUS


def test_status_offsets_must_be_finite_and_one_per_peer() -> None:
    bad = [
        AgentStatus("tb3_1", 7, 1, (), 1, 2, 3, 4, 5, 6, offset_peers=("tb3_0",), offset_s=(math.inf,)),
        AgentStatus("tb3_1", 7, 1, (), 1, 2, 3, 4, 5, 6, offset_peers=("tb3_0", "tb3_2"), offset_s=(0.1,)),
    ]
    for m in bad:
        with pytest.raises(CodecError):
            codec.decode(codec.encode(m), AgentStatus)


@pytest.mark.parametrize(
    "msg",
    [
        RelativePosition("tb3_2", "fleet", 5, 1, -0.0, 3.5),
        ControlPoint("tb3_0", "fleet", 10**18, 2**32 - 1, 1.0, 2.0, -3.0),
        ControlVelocity("tb3_0", "fleet", 1, 1, 0, codec.STATE_STOPPED, 0.0, 0.0),
        AgentStatus("tb3_1", 7, codec.STATE_STALE, ("tb3_0", "tb3_2"), 1, 2, 3, 4, 5, 6),
        AgentStatus("tb3_1", 7, codec.STATE_RUNNING, (), 0, 0, 0, 0, 0, 2**63),
        BridgeStatus("tb3_1", 8, codec.BRIDGE_DRIVING, 1, 2, 3, 4, 5, 6, 7, 0.01, 0.09),
        AGENT_STATUS,
        BRIDGE_STATUS,
        NetworkStatus(9, 10, 8, 2, 3, 1, 0),
        codec.LeaderVelocity("fleet", 11, 12, 0.05, -0.02),
    ],
)
def test_fleet_messages_round_trip(msg: codec.FleetMessage) -> None:
    assert codec.decode(codec.encode(msg), type(msg)) == msg  # type: ignore[type-var]


def test_every_fleet_type_is_registered_with_a_ros2_hash() -> None:
    names = codec.fleet_typenames()
    assert names == [
        f"triform_msgs/msg/{n}"
        for n in (
            "AgentStatus", "BridgeStatus", "ControlPoint", "ControlVelocity", "FormationShape", "LeaderVelocity",
            "NetworkStatus",
            "OperatorCommand",
            "RelativePosition",
        )
    ]  # fmt: skip
    for n in names:
        assert codec.rihs01(n).startswith("RIHS01_") and len(codec.rihs01(n)) == 7 + 64


def test_ros_type_hashes_match_jazzy() -> None:
    assert codec.rihs01(codec.TWIST) == "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    assert codec.rihs01(codec.ODOMETRY) == "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"


def test_odometry_round_trip_and_yaw() -> None:
    o = Odometry2D(1.5, -2.0, 3.0, 0.2, -0.7, 123_456, "tb3_0/odom", "tb3_0/base_footprint")
    back = codec.decode_odometry(codec.encode_odometry(o))
    np.testing.assert_allclose([back.x, back.y, back.yaw, back.linear_x, back.angular_z], [1.5, -2.0, 3.0, 0.2, -0.7])
    assert (back.stamp_ns, back.frame_id, back.child_frame_id) == (123_456, "tb3_0/odom", "tb3_0/base_footprint")
    for yaw in np.linspace(-math.pi + 1e-9, math.pi, 13):
        q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
        np.testing.assert_allclose(codec.yaw_from_quaternion(*q), math.atan2(math.sin(yaw), math.cos(yaw)), atol=1e-12)
        np.testing.assert_allclose(codec.quaternion_from_yaw(yaw), q, atol=1e-15)


def test_cmd_vel_round_trip_both_kinds() -> None:
    assert codec.decode_cmd_vel(codec.encode_cmd_vel("Twist", 0.2, -1.0), "Twist") == codec.CmdVel(0.2, -1.0)
    c = codec.decode_cmd_vel(codec.encode_cmd_vel("TwistStamped", 0.2, -1.0, 42, "x"), "TwistStamped")
    assert c == codec.CmdVel(0.2, -1.0, 42, "x")


GOOD_REL = codec.encode(RelativePosition("tb3_0", "fleet", 5, 1, 0.5, 0.5))


@pytest.mark.parametrize(
    ("raw", "why"),
    [
        (b"", "empty"),
        (b"\x00\x01\x00\x00", "header only"),
        (b"garbage garbage garbage garbage garbage", "no CDR header"),
        (GOOD_REL[:-3], "truncated"),
        (GOOD_REL + b"\x00" * 16, "trailing bytes"),
        (codec.encode(RelativePosition("tb3_0", "fleet", 5, 1, math.nan, 0.5)), "NaN"),
        (codec.encode(RelativePosition("tb3_0", "fleet", 5, 1, 0.5, math.inf)), "inf"),
        (codec.encode_cmd_vel("Twist", 0.1, 0.2), "a Twist"),
        (GOOD_REL.replace(b"tb3_0", b"tb3 0"), "bad sender name"),
        (GOOD_REL.replace(b"fleet", b"fl*et"), "bad frame name"),
    ],
)
def test_bad_relative_positions_raise_codec_error(raw: bytes, why: str) -> None:
    with pytest.raises(CodecError):
        codec.decode(raw, RelativePosition)


def test_bad_states_and_odometry_raise_codec_error() -> None:
    with pytest.raises(CodecError, match="state 9"):
        codec.decode(codec.encode(ControlVelocity("tb3_0", "fleet", 1, 1, 0, 9, 0.0, 0.0)), ControlVelocity)
    with pytest.raises(CodecError, match="not finite"):
        codec.decode_odometry(codec.encode_odometry(Odometry2D(math.nan, 0.0, 0.0, 0.0, 0.0, 0)))
    ts = codec.typestore()
    good = ts.deserialize_cdr(codec.encode_odometry(Odometry2D(0.0, 0.0, 0.0, 0.0, 0.0, 0)), codec.ODOMETRY)
    good.pose.pose.orientation.w = 0.0
    with pytest.raises(CodecError, match="quaternion"):
        codec.decode_odometry(bytes(ts.serialize_cdr(good, codec.ODOMETRY)))
    with pytest.raises(CodecError):
        codec.decode_cmd_vel(codec.encode_cmd_vel("Twist", 0.1, 0.2), "TwistStamped")


def test_random_bytes_never_decode() -> None:
    rng = np.random.default_rng(0)
    for n in range(300):
        raw = rng.bytes(int(rng.integers(0, 200)))
        if n % 2:
            raw = CDR_LE + raw
        with pytest.raises(CodecError):
            codec.decode(raw, RelativePosition)
        with pytest.raises(CodecError):
            codec.decode(raw, ControlPoint)
        with pytest.raises(CodecError):
            codec.decode(raw, ControlVelocity)


def test_the_typestore_is_built_once_when_many_threads_ask_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """A process whose first samples arrive on many subscriptions' threads builds it once; every thread gets it."""
    built: list[int] = []
    real = codec._build_typestore

    def counted() -> object:
        built.append(1)
        return real()

    monkeypatch.setattr(codec, "_TYPESTORE", [])
    monkeypatch.setattr(codec, "_build_typestore", counted)
    start = threading.Barrier(16)
    got: list[object] = []

    def ask() -> None:
        start.wait()
        got.append(codec.typestore())

    threads = [threading.Thread(target=ask) for _ in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(built) == 1 and len(got) == 16 and all(g is got[0] for g in got)
