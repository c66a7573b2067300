"""Byte-exact CDR on the wire for the Zenoh backends, seen by a plain Zenoh subscriber and decoded by rosbags itself.

``ros2dds``: the key of zenoh-bridge-ros2dds, the DDS sample as is, no attachment. ``rmw_zenoh``: the
design.md key and an attachment (its form is checked in ``test_rmw_zenoh.py``).
"""

from __future__ import annotations

import threading
from typing import Any

import pytest
from rosbags.typesys import Stores, get_typestore

from agent.defaults import ROBOT_MODELS
from bridge.link import LinkSettings, VelocityCommand, open_link
from bridge.rmw_zenoh import RmwZenohLink
from bridge.ros2dds import Ros2DdsLink
from tests.bridge.golden import ODOMETRY_FIELDS, ODOMETRY_HEX, TWIST_HEX, TWIST_STAMPED_HEX
from tests.loopback import must_happen, router_and_client, zenoh_session

V_MAX, W_MAX = ROBOT_MODELS["waffle_pi"].v_max, ROBOT_MODELS["waffle_pi"].w_max
ROSBAGS: Any = get_typestore(Stores.ROS2_JAZZY)  # rosbags' own typestore, not the one of agent.codec


class Wire:
    def __init__(self) -> None:
        self.samples: list[tuple[str, bytes, bytes | None, str]] = []
        self.lock = threading.Lock()

    def __call__(self, s: Any) -> None:
        with self.lock:
            att = None if s.attachment is None else s.attachment.to_bytes()
            self.samples.append((str(s.key_expr), s.payload.to_bytes(), att, str(s.encoding)))


@pytest.mark.parametrize(
    ("backend", "kind", "golden", "key_prefix"),
    [
        ("ros2dds", "Twist", TWIST_HEX, "tb3_0/cmd_vel"),
        ("ros2dds", "TwistStamped", TWIST_STAMPED_HEX, "tb3_0/cmd_vel"),
        ("rmw_zenoh", "Twist", TWIST_HEX, "0/tb3_0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_"),
        ("rmw_zenoh", "TwistStamped", TWIST_STAMPED_HEX, "0/tb3_0/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"),
    ],
)
def test_cmd_vel_on_the_wire_is_the_golden_cdr(backend: str, kind: str, golden: str, key_prefix: str) -> None:
    wire = Wire()
    with router_and_client() as (_, bridge_session, endpoint), zenoh_session("client", connect=[endpoint]) as robot:
        robot.declare_subscriber("**", wire)
        with open_link(backend, LinkSettings("tb3_0", kind, bridge_session, v_max=V_MAX, w_max=W_MAX)) as link:  # type: ignore[arg-type]
            assert isinstance(link, Ros2DdsLink | RmwZenohLink)
            must_happen(link.cmd_vel_matched, what="the robot's subscription routed to the link")
            link.send_velocity(VelocityCommand(0.2, -0.5, stamp_ns=12_000_000_301, frame_id="base_link"))
            must_happen(lambda: bool(wire.samples), what="a cmd_vel sample on the wire")
    assert len(wire.samples) == 1
    key, payload, attachment, encoding = wire.samples[0]
    assert key.startswith(key_prefix) and (key == key_prefix) == (backend == "ros2dds")
    assert payload.hex() == golden
    assert (attachment is None) == (backend == "ros2dds")
    assert encoding.startswith("application/cdr")
    msg = ROSBAGS.deserialize_cdr(payload, f"geometry_msgs/msg/{kind}")
    twist = msg if kind == "Twist" else msg.twist
    assert (twist.linear.x, twist.angular.z) == (0.2, -0.5)
    if kind == "TwistStamped":
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 301, "base_link")


def test_golden_odometry_decodes_with_rosbags_and_reaches_the_ros2dds_link() -> None:
    raw = bytes.fromhex(ODOMETRY_HEX)
    msg = ROSBAGS.deserialize_cdr(raw, "nav_msgs/msg/Odometry")
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (ODOMETRY_FIELDS["x"], ODOMETRY_FIELDS["y"])
    assert (msg.header.frame_id, msg.child_frame_id) == (ODOMETRY_FIELDS["frame_id"], ODOMETRY_FIELDS["child_frame_id"])
    assert bytes(ROSBAGS.serialize_cdr(msg, "nav_msgs/msg/Odometry")) == raw
    got: list[Any] = []
    with (
        router_and_client() as (_, bridge_session, endpoint),
        zenoh_session("client", connect=[endpoint]) as robot,
        open_link("ros2dds", LinkSettings("tb3_0", "Twist", bridge_session, v_max=V_MAX, w_max=W_MAX)) as link,
    ):
        link.set_odometry_handler(got.append)
        odom = robot.declare_publisher("tb3_0/odom")
        must_happen(lambda: odom.matching_status.matching, what="the link's odom subscription routed")
        odom.put(raw)
        must_happen(lambda: bool(got), what="the golden odometry at the link")
    assert len(got) == 1
    assert {k: getattr(got[0], k) for k in ODOMETRY_FIELDS} == ODOMETRY_FIELDS
