"""The fleet monitor, fed real CDR: through its message entry points, and through a real router as ``FleetRun``
feeds it (a recorder's listener and a liveliness watch on one Zenoh session)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agent import codec, keys
from agent.codec import AgentStatus, BridgeStatus, ControlPoint, NetworkStatus, Odometry2D
from agent.fleetfile import Fleet, build_fleet
from agent.metrics import shape_tolerance
from simfleet.launch.monitor import Monitor
from simfleet.world.recorder import Recorder
from tests.loopback import client, must_happen, router_session

STARTS = [(0.0, 0.0, 0.0), (1.0, 0.0, math.pi / 2), (1.0, 1.0, math.pi), (0.0, 1.0, -math.pi / 2)]
"""Start poses (x m, y m, heading rad) facing four ways, so each odometry frame is turned differently."""


@pytest.fixture
def fleet() -> Fleet:
    robots = [{"name": f"tb3_{i}", "start": list(s)} for i, s in enumerate(STARTS)]
    return build_fleet({"name": "sq", "formation": "square", "robots": robots}, "test")


def odometry(x: float, y: float, yaw: float) -> object:
    """A nav_msgs/Odometry as it comes off the wire: encoded, then decoded by the codec."""
    return codec.deserialize(codec.encode_odometry(Odometry2D(x, y, yaw, 0.1, 0.0, 1)), codec.ODOMETRY)


def control_point(robot: str, x: float, y: float, heading: float) -> ControlPoint:
    return codec.decode(codec.encode(ControlPoint(robot, "fleet", 1, 1, x, y, heading)), ControlPoint)


def test_odometry_is_placed_in_the_fleet_frame_from_each_start_pose(fleet: Fleet) -> None:
    m = Monitor(fleet)
    for name in fleet.robot_names[:3]:
        m.on_message(keys.odom(name), codec.ODOMETRY, odometry(0.5, 0.0, 0.0))
    assert m.current_pose() is None and m.sample() is None  # tb3_3 has not reported yet
    m.on_message(keys.odom("tb3_3"), codec.ODOMETRY, odometry(0.5, 0.0, 0.0))
    m.on_message(keys.odom("tb3_9"), codec.ODOMETRY, odometry(9.0, 9.0, 0.0))  # not in the fleet: ignored
    m.on_message(keys.pose("sq", "tb3_0"), ControlPoint.TYPENAME, control_point("tb3_0", 7.0, 7.0, 0.0))  # odom mode
    pose = m.current_pose()
    assert pose is not None
    # half a metre forward of each start, along its start heading
    np.testing.assert_allclose(
        pose, [[0.5, 0.0, 0.0], [1.0, 0.5, math.pi / 2], [0.5, 1.0, math.pi], [0.0, 0.5, -math.pi / 2]], atol=1e-12
    )
    assert m.messages == 6
    assert m.twist == {n: (0.1, 0.0) for n in fleet.robot_names}  # the robots in the fleet, as their odometry says
    m.on_message(keys.odom("tb3_1"), codec.ODOMETRY, odometry(0.0, 0.0, math.pi / 2))  # turned left in place
    pose = m.current_pose()
    assert pose is not None
    np.testing.assert_allclose(pose[1], [1.0, 0.0, math.pi], atol=1e-12)


def test_decoded_odometry_places_robots_as_the_rosbags_message_does(fleet: Fleet) -> None:
    """``on_odometry`` (what ``FleetRun`` feeds from one ``*/odom`` subscription, decoded on the fast path) and
    ``on_message`` (the recorder's rosbags objects) put every robot at the same pose with the same twist."""
    by_msg, by_odom = Monitor(fleet), Monitor(fleet)
    for k, name in enumerate([*fleet.robot_names, "tb3_9"]):
        raw = codec.encode_odometry(Odometry2D(0.1 * k, -0.2, 0.3 * k, 0.05 * k, -0.4, 1))
        by_msg.on_message(keys.odom(name), codec.ODOMETRY, codec.deserialize(raw, codec.ODOMETRY))
        by_odom.on_odometry(keys.odom(name), codec.decode_odometry(raw))
    a, b = by_msg.current_pose(), by_odom.current_pose()
    assert a is not None and b is not None
    np.testing.assert_allclose(b, a, atol=1e-12)
    assert by_odom.twist == by_msg.twist and "tb3_9" not in by_odom.twist
    assert by_odom.messages == by_msg.messages == 5
    bridge = Monitor(fleet, "bridge")  # placed by the bridges' control points: odometry only counted
    bridge.on_odometry(keys.odom("tb3_0"), codec.decode_odometry(codec.encode_odometry(Odometry2D(1, 2, 0, 0, 0, 1))))
    assert bridge.messages == 1 and bridge.twist == {}


def test_bridge_control_points_place_robots_and_the_shape_error_is_sampled(fleet: Fleet) -> None:
    m = Monitor(fleet, "bridge")
    assert m.tolerance == shape_tolerance(fleet.formation.targets)  # the fleet file sets none
    targets = fleet.formation.targets
    headings = [0.3, -1.0, 2.0, math.pi]
    for name, (x, y), h in zip(fleet.robot_names, targets, headings, strict=True):
        m.on_message(keys.pose("sq", name), ControlPoint.TYPENAME, control_point(name, float(x), float(y), h))
    m.on_message(keys.odom("tb3_0"), codec.ODOMETRY, odometry(5.0, 5.0, 0.0))  # bridge mode: odometry ignored
    pose = m.current_pose()
    assert pose is not None
    np.testing.assert_allclose(pose[:, 2], [0.3, -1.0, 2.0, math.pi], atol=1e-12)
    np.testing.assert_allclose(pose[:, :2] + m.L * np.c_[np.cos(pose[:, 2]), np.sin(pose[:, 2])], targets, atol=1e-12)
    assert m.held_for() == 0.0 and m.last_error() is None  # nothing sampled yet
    for _ in range(3):
        err = m.sample()
        assert err is not None and err < 1e-9
    t, poses, points = m.trajectory()
    assert t.shape == (3,) and poses.shape == (3, 4, 3) and points.shape == (3, 4, 2)
    assert t[0] == 0.0 and np.all(np.diff(t) >= 0.0)
    assert m.held_for() == t[-1]  # below tolerance since the first sample
    np.testing.assert_allclose(points[-1], targets, atol=1e-12)
    far = control_point("tb3_2", float(targets[2, 0]) + 1.0, float(targets[2, 1]) + 1.0, 0.0)
    m.on_message(keys.pose("sq", "tb3_2"), ControlPoint.TYPENAME, far)
    err = m.sample()
    assert err is not None and err > m.tolerance and m.last_error() == err
    assert m.held_for() == 0.0
    back = control_point("tb3_2", float(targets[2, 0]), float(targets[2, 1]), 0.0)
    m.on_message(keys.pose("sq", "tb3_2"), ControlPoint.TYPENAME, back)
    m.sample()
    m.sample()
    t, _, _ = m.trajectory()
    assert m.held_for() == t[-1] - t[-2]  # held again since the sample after the excursion


def test_statuses_keep_the_latest_of_each_process_and_tokens_come_and_go(fleet: Fleet) -> None:
    m = Monitor(fleet)
    for seq in (1, 2):
        raw = codec.encode(AgentStatus("tb3_1", seq, codec.STATE_STALE, ("tb3_0",), seq, 0, 0, 0, 0, seq))
        m.on_message(keys.agent_status("sq", "tb3_1"), AgentStatus.TYPENAME, codec.decode(raw, AgentStatus))
    raw = codec.encode(BridgeStatus("tb3_1", 5, codec.BRIDGE_AGENT_STALE, 1, 0, 1, 0, 2, 1, 3, 0.01, 0.02))
    m.on_message(keys.bridge_status("sq", "tb3_1"), BridgeStatus.TYPENAME, codec.decode(raw, BridgeStatus))
    raw = codec.encode(NetworkStatus(6, 10, 8, 2, 8, 0, 0))
    m.on_message(keys.network_status("sq"), NetworkStatus.TYPENAME, codec.decode(raw, NetworkStatus))
    assert list(m.agent_status) == ["tb3_1"] and m.agent_status["tb3_1"].cycles == 2
    assert m.agent_status["tb3_1"].state == codec.STATE_STALE and m.agent_status["tb3_1"].stale_neighbours == ("tb3_0",)
    assert m.bridge_status["tb3_1"].state == codec.BRIDGE_AGENT_STALE and m.bridge_status["tb3_1"].zero_sent == 1
    assert m.network_status.dropped == 2
    assert m.messages == 4 and m.current_pose() is None  # statuses place no robot
    m.on_alive(keys.agent_alive("sq", "tb3_0"), True)
    m.on_alive(keys.agent_alive("sq", "tb3_1"), True)
    m.on_alive(keys.bridge_alive("sq", "tb3_0"), True)
    assert (m.alive_count("/alive/agent"), m.alive_count("/alive/bridge")) == (2, 1)
    m.on_alive(keys.agent_alive("sq", "tb3_1"), False)
    m.on_alive(keys.agent_alive("sq", "tb3_2"), False)  # never seen: nothing to take away
    assert (m.alive_count("/alive/agent"), m.alive_count("/alive/bridge")) == (1, 1)


def test_through_a_router_as_a_fleet_run_feeds_it(fleet: Fleet, tmp_path: Path) -> None:
    m = Monitor(fleet)
    with router_session() as ep, client(ep, "monitor") as observer, client(ep, "fleet") as robots:
        recorder = Recorder(tmp_path / "bag", fleet, observer)
        recorder.add_listener(m.on_message)
        observer.watch_liveliness(keys.all_alive(fleet.name), m.on_alive)
        odom = {n: robots.publisher(keys.odom(n)) for n in fleet.robot_names}
        status = robots.publisher(keys.agent_status(fleet.name, "tb3_0"))
        must_happen(lambda: all(p.matching() for p in [*odom.values(), status]), what="every key routed")
        for pub in odom.values():
            pub.put(codec.encode_odometry(Odometry2D(0.5, 0.0, 0.0, 0.1, 0.0, 1)))
        status.put(codec.encode(AgentStatus("tb3_0", 1, codec.STATE_RUNNING, (), 1, 0, 4, 0, 0, 1)))
        robots.token(keys.agent_alive(fleet.name, "tb3_0"))
        must_happen(lambda: m.messages == 5 and m.alive_count("/alive/agent") == 1, what="five messages and a token")
        recorder.close()
    pose = m.current_pose()
    assert pose is not None
    np.testing.assert_allclose(pose[:, :2], [[0.5, 0.0], [1.0, 0.5], [0.5, 1.0], [0.0, 0.5]], atol=1e-12)
    assert m.agent_status["tb3_0"].state == codec.STATE_RUNNING and m.agent_status["tb3_0"].received == 4


def test_non_finite_and_implausible_odometry_never_reaches_the_trajectory_or_the_outputs(
    fleet: Fleet, tmp_path: Path
) -> None:
    """Issue 10: NaN odometry under fuzzing had put a bare ``NaN`` in summary.json, a wrong convergence time and
    NaN rows in trajectory.npz. Now each such sample is dropped and counted; the pose before it stays."""
    import json

    from simfleet.sim.summary import summarize, write_run_outputs

    m = Monitor(fleet)
    for name in fleet.robot_names:
        m.on_message(keys.odom(name), codec.ODOMETRY, odometry(0.0, 0.0, 0.0))
    assert m.sample() is not None
    bad = [(math.nan, 0.0), (0.0, math.inf), (1e308, 0.0), (0.0, -2e6)]
    for x, y in bad:
        m.on_message(keys.odom("tb3_2"), codec.ODOMETRY, odometry(x, y, 0.0))
        assert m.sample() is not None
    assert m.implausible == len(bad)
    t, pose, points = m.trajectory()
    assert np.isfinite(pose).all() and np.isfinite(points).all() and len(t) == 1 + len(bad)
    np.testing.assert_array_equal(pose[-1], pose[0])
    s = summarize(
        scenario="sq", method="proposed", robot_model="unicycle", formation=fleet.formation, t=t, points=points
    )
    write_run_outputs(tmp_path, s, fleet.formation, t, points, pose)

    def no_constant(name: str) -> float:
        raise AssertionError(f"summary.json holds {name}")

    data = json.loads((tmp_path / "summary.json").read_text(), parse_constant=no_constant)
    assert data["converged"] and data["convergence_time_s"] == 0.0  # the starts are the square; no sample broke it
    with np.load(tmp_path / "trajectory.npz") as npz:
        assert all(np.isfinite(npz[k]).all() for k in ("t", "points", "pose"))
