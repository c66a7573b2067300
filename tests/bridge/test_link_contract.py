"""The contract every robot link keeps (:mod:`bridge.linkbase`), the same cases against all three backends.

Real transports: for ``ros2dds`` and ``rmw_zenoh`` a Zenoh router on loopback, the link on a client session and
the robot's end a plain Zenoh subscriber on another, decoding with rosbags' own typestore; for ``dds`` real Cyclone
DDS pinned to loopback in a domain of its own, the robot's end a Cyclone reader. Each command is awaited at the
robot's end before the next is sent, after the link's ``cmd_vel`` is matched.
"""

from __future__ import annotations

import dataclasses
import math
import re
import struct
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from rosbags.typesys import Stores, get_typestore

from bridge.ddsconfig import unused_domain_id, use_loopback
from bridge.errors import LinkError
from bridge.link import CmdVelType, LinkSettings, RobotLink, VelocityCommand, open_link
from bridge.linkbase import ZenohLink
from tests.loopback import must_happen, router_and_client, zenoh_session

use_loopback()

BACKENDS = ("ros2dds", "rmw_zenoh", "dds")
V_MAX, W_MAX = 0.26, 1.82
"""m/s, rad/s: the links' limits unless a case says otherwise."""
ROSBAGS: Any = get_typestore(Stores.ROS2_JAZZY)  # not agent.codec's: the robot's end decodes on its own
NAN, INF = math.nan, math.inf


@dataclass(frozen=True)
class Seen:
    """A command as the robot's end decoded it; the stamps (ns) a sample of that type and backend carries, else None."""

    linear_x: float
    angular_z: float
    header_stamp_ns: int | None = None
    frame_id: str | None = None
    source_stamp_ns: int | None = None


class WallClock:
    """A wall clock passed to the link (ns since the epoch), counting how often the link reads it."""

    def __init__(self, now_ns: int) -> None:
        self.now_ns = now_ns
        self.reads = 0

    def __call__(self) -> int:
        self.reads += 1
        return self.now_ns


class ZenohRobot:
    """The robot's end of a Zenoh backend: a plain subscriber on every key, on a session of its own."""

    def __init__(self, backend: str, bridge_session: Any, robot_session: Any) -> None:
        self.backend = backend
        self._bridge_session = bridge_session
        self._samples: list[tuple[bytes, bytes | None]] = []
        self._lock = threading.Lock()
        self._kind: CmdVelType = "Twist"
        robot_session.declare_subscriber("**", self._on_sample)

    def _on_sample(self, s: Any) -> None:
        with self._lock:
            self._samples.append((s.payload.to_bytes(), None if s.attachment is None else s.attachment.to_bytes()))

    def settings(self, kind: CmdVelType) -> LinkSettings:
        self._kind = kind
        return LinkSettings("tb3_0", kind, self._bridge_session, v_max=V_MAX, w_max=W_MAX)

    def matched(self, link: RobotLink) -> bool:
        assert isinstance(link, ZenohLink)
        return link.cmd_vel_matched()

    def seen(self) -> list[Seen]:
        with self._lock:
            samples = list(self._samples)
        return [self._decode(payload, attachment) for payload, attachment in samples]

    def _decode(self, payload: bytes, attachment: bytes | None) -> Seen:
        msg = ROSBAGS.deserialize_cdr(payload, f"geometry_msgs/msg/{self._kind}")
        source = None
        if self.backend == "rmw_zenoh":
            assert attachment is not None and len(attachment) == 33
            source = struct.unpack_from("<q", attachment, 8)[0]
        if self._kind == "Twist":
            return Seen(msg.linear.x, msg.angular.z, source_stamp_ns=source)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        return Seen(msg.twist.linear.x, msg.twist.angular.z, stamp, msg.header.frame_id, source)


class DdsRobot:
    """The robot's end of the ``dds`` backend: a Cyclone participant reading ``rt/tb3_0/cmd_vel`` with ROS's QoS."""

    backend = "dds"

    def __init__(self, domain: int) -> None:
        from cyclonedds.domain import DomainParticipant

        from bridge import dds_types

        self.domain = domain
        self._types = dds_types
        self._participant = DomainParticipant(domain)
        self._entities: list[Any] = []
        self._reader: Any = None
        self._seen: list[Seen] = []

    def settings(self, kind: CmdVelType) -> LinkSettings:
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from bridge.dds import ros_qos

        if self._reader is None:
            topic = Topic(self._participant, "rt/tb3_0/cmd_vel", self._types.CMD_VEL_TYPES[kind], qos=ros_qos())
            self._reader = DataReader(self._participant, topic, qos=ros_qos())
            self._entities += [self._reader, topic]
        return LinkSettings("tb3_0", kind, ros_domain_id=self.domain, v_max=V_MAX, w_max=W_MAX)

    def matched(self, link: RobotLink) -> bool:
        from bridge.dds import DdsLink

        assert isinstance(link, DdsLink)
        return link.matched_subscribers() == 1

    def seen(self) -> list[Seen]:
        t = self._types
        for msg in self._reader.take(N=32):
            source = int(msg.sample_info.source_timestamp)
            if isinstance(msg, t.Twist):
                self._seen.append(Seen(msg.linear.x, msg.angular.z, source_stamp_ns=source))
            elif isinstance(msg, t.TwistStamped):
                twist, stamp = msg.twist, msg.header.stamp.to_ns()
                self._seen.append(Seen(twist.linear.x, twist.angular.z, stamp, msg.header.frame_id, source))
        return list(self._seen)

    def close(self) -> None:
        from bridge.dds import delete_entities

        delete_entities(*self._entities, self._participant)


Robot = ZenohRobot | DdsRobot


@pytest.fixture(params=BACKENDS)
def robot(request: pytest.FixtureRequest) -> Iterator[Robot]:
    if request.param == "dds":
        pytest.importorskip("cyclonedds")
        dds = DdsRobot(unused_domain_id())
        try:
            yield dds
        finally:
            dds.close()
        return
    with router_and_client() as (_, bridge_session, endpoint), zenoh_session("client", connect=[endpoint]) as s:
        yield ZenohRobot(request.param, bridge_session, s)


def open_matched(robot: Robot, kind: CmdVelType = "Twist", **changes: Any) -> RobotLink:
    """A link to ``robot`` (``changes`` replace settings), once the robot's end is matched to its ``cmd_vel``."""
    link = open_link(robot.backend, dataclasses.replace(robot.settings(kind), **changes))
    must_happen(lambda: robot.matched(link), what=f"the {robot.backend} link's cmd_vel matched")
    return link


def send_and_see(robot: Robot, link: RobotLink, cmd: VelocityCommand) -> Seen:
    """Send ``cmd`` and wait until the robot's end has decoded it; what it decoded."""
    before = len(robot.seen())
    link.send_velocity(cmd)
    must_happen(lambda: len(robot.seen()) == before + 1, what=f"{cmd} at the robot's end")
    return robot.seen()[-1]


NON_FINITE = [(NAN, 0.1), (INF, 0.1), (-INF, 0.1), (0.1, NAN), (0.1, INF), (0.1, -INF), (NAN, 9.0), (-INF, NAN)]


def test_a_non_finite_field_sends_zero_and_is_counted(robot: Robot) -> None:
    with open_matched(robot) as link:
        for lin, ang in NON_FINITE:
            seen = send_and_see(robot, link, VelocityCommand(lin, ang))
            assert (seen.linear_x, seen.angular_z) == (0.0, 0.0), (lin, ang)
        counts = link.stats.snapshot()
    assert (counts["cmd_sent"], counts["cmd_nonfinite"], counts["cmd_clamped"]) == (len(NON_FINITE), len(NON_FINITE), 0)


def test_over_limit_is_clamped_to_the_settings_limits_in_both_signs(robot: Robot) -> None:
    v_max, w_max = 0.2, 1.5  # tighter than the robot's: the link's own settings bound it
    cases = [
        ((0.5, 0.0), (v_max, 0.0)),
        ((-0.5, 0.0), (-v_max, 0.0)),
        ((0.0, 3.0), (0.0, w_max)),
        ((0.0, -3.0), (0.0, -w_max)),
        ((1e9, -1e9), (v_max, -w_max)),
        ((0.1, -0.2), (0.1, -0.2)),  # within: as is, not counted
        ((-v_max, w_max), (-v_max, w_max)),  # at the limits: as is, not counted
    ]
    with open_matched(robot, v_max=v_max, w_max=w_max) as link:
        for (lin, ang), expected in cases:
            seen = send_and_see(robot, link, VelocityCommand(lin, ang))
            assert (seen.linear_x, seen.angular_z) == expected
        counts = link.stats.snapshot()
    assert (counts["cmd_sent"], counts["cmd_clamped"], counts["cmd_nonfinite"]) == (len(cases), 5, 0)


@pytest.mark.parametrize("kind", ["Twist", "TwistStamped"])
def test_stamps_are_the_callers_or_the_links_wall_clock(robot: Robot, kind: CmdVelType) -> None:
    clock = WallClock(1_750_000_000_123_456_789)
    with open_matched(robot, kind, wall_ns=clock) as link:
        given = send_and_see(robot, link, VelocityCommand(0.1, 0.2, stamp_ns=12_000_000_301, frame_id="tb3_0/base"))
        assert clock.reads == 0  # a stamped command leaves with its own stamp
        unstamped = send_and_see(robot, link, VelocityCommand(0.1, 0.2))
        assert clock.reads == 1
    header = kind == "TwistStamped"
    source = robot.backend in ("rmw_zenoh", "dds")  # the backends whose samples carry a source timestamp
    assert (given.header_stamp_ns, given.frame_id) == ((12_000_000_301, "tb3_0/base") if header else (None, None))
    assert (unstamped.header_stamp_ns, unstamped.frame_id) == ((clock.now_ns, "") if header else (None, None))
    assert given.source_stamp_ns == (12_000_000_301 if source else None)
    assert unstamped.source_stamp_ns == (clock.now_ns if source else None)


def test_close_twice_is_a_no_op_and_a_command_after_close_is_dropped_and_counted(robot: Robot) -> None:
    with open_matched(robot) as link:
        send_and_see(robot, link, VelocityCommand(0.1, 0.0))
        link.close()
        link.close()
        link.send_velocity(VelocityCommand(0.2, 0.0))  # does not raise
        if isinstance(link, ZenohLink):
            assert not link.cmd_vel_matched()
    assert (link.stats.cmd_sent, link.stats.cmd_after_close) == (1, 1)  # leaving the block closed it once more
    with open_matched(robot) as second:  # a command awaited behind the one dropped: nothing else arrived
        send_and_see(robot, second, VelocityCommand(-0.1, 0.0))
    assert [s.linear_x for s in robot.seen()] == [0.1, -0.1]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"v_max": 0.0}, "v_max must be positive and finite, got 0.0"),
        ({"v_max": -0.2}, "v_max must be positive and finite, got -0.2"),
        ({"w_max": NAN}, "w_max must be positive and finite, got nan"),
        ({"w_max": INF}, "w_max must be positive and finite, got inf"),
        ({"cmd_vel_type": "Twisty"}, "cmd_vel_type must be Twist or TwistStamped, got 'Twisty'"),
    ],
)
def test_settings_the_contract_cannot_hold_are_refused_before_any_transport(
    backend: str, changes: dict[str, Any], message: str
) -> None:
    settings = dataclasses.replace(LinkSettings("tb3_0", v_max=V_MAX, w_max=W_MAX), **changes)
    with pytest.raises(
        LinkError, match=f"^{re.escape(f'tb3_0: {message}')}$"
    ):  # no session: refused before it is needed
        open_link(backend, settings)
