"""The Foxglove view: :class:`FleetScene` (pure logic, clocks passed in), and :class:`FoxgloveView` on a real
foxglove-sdk WebSocket server read by a client that speaks the protocol (:mod:`tests.bridge.foxglove_client`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.codec import (
    BRIDGE_DRIVING,
    BRIDGE_STOPPED,
    STATE_RUNNING,
    AgentStatus,
    BridgeStatus,
    ControlPoint,
    RelativePosition,
)
from agent.fleetfile import Fleet, load_fleet
from agent.metrics import shape_error
from bridge.watch import TOPIC_SCENE, TOPIC_SHAPE_ERROR, TOPIC_TF, FleetScene, FoxgloveView, base_frame, state_topic
from tests.loopback import must_happen

NS = 1_000_000_000


class Clock:
    def __init__(self) -> None:
        self.ns = 10 * NS

    def __call__(self) -> int:
        return self.ns


def agent_status(robot: str, stamp_ns: int) -> AgentStatus:
    return AgentStatus(robot, stamp_ns, STATE_RUNNING, (), 10, 0, 0, 0, 0, 0)


def bridge_status(robot: str, stamp_ns: int, state: int = BRIDGE_DRIVING, latched: bool = False) -> BridgeStatus:
    return BridgeStatus(robot, stamp_ns, state, 0, 0, 0, 0, 0, 0, 0, 0.001, 0.002, latched=latched)


def fed_scene(fleet: Fleet, clock: Clock, offset: tuple[float, float] = (3.0, -1.0)) -> FleetScene:
    """Every robot at its target moved by ``offset`` (m), heading i * 0.5 rad; tb3_1's bridge stopped (latched)."""
    scene = FleetScene(fleet, heard_s=2.0, mono_ns=clock, wall_ns=lambda: 1_700_000_000 * NS)
    for i, r in enumerate(fleet.robot_names):
        x, y = fleet.formation.targets[i] + np.array(offset)
        scene.on_pose(ControlPoint(r, fleet.spec.frame, 0, 1, float(x), float(y), 0.5 * i), clock.ns)
        scene.status.on_agent(agent_status(r, 1), clock.ns)
        stopped = r == "tb3_1"
        scene.status.on_bridge(bridge_status(r, 1, BRIDGE_STOPPED if stopped else BRIDGE_DRIVING, stopped), clock.ns)
    return scene


def test_the_scene_draws_the_operators_shape_of_a_higher_version_only_if_the_fleet_may_take_it() -> None:
    import json

    from agent import codec
    from agent.codec import FormationShape
    from agent.fleetfile import resolve_formation
    from simfleet.launch.cli import fleet_from_scenario

    fleet, clock = fleet_from_scenario("fig7-rectangle-to-hexagon-live"), Clock()
    scene = fed_scene(fleet, clock)
    hexagon = fleet.shapes[0]

    def shape(version: int, spec: object) -> bytes:
        return codec.encode(FormationShape(1, version, json.dumps(spec)))

    assert scene.frame().version == 0 and scene.frame().edges == [tuple(e) for e in fleet.formation.edges.tolist()]
    square = resolve_formation("square", "square").to_spec()
    assert not scene.on_shape(shape(1, square))  # 4 agents for 6 robots: refused, not drawn
    assert not scene.on_shape(b"\x00\x01")  # does not decode
    assert not scene.on_shape(shape(1, "hexagon"))  # not a formation
    assert scene.shapes_refused == 3 and scene.version == 0
    assert scene.on_shape(shape(1, hexagon.to_spec()))
    f = scene.frame()
    assert f.version == 1 and f.edges == [tuple(e) for e in hexagon.edges.tolist()]
    assert f.shape_error_m is not None and f.shape_error_m == pytest.approx(shape_error(
        np.array([v.point for v in f.robots]), hexagon.targets))  # fmt: skip
    assert not scene.on_shape(shape(1, fleet.formation.to_spec()))  # a repeat of the version drawn
    assert scene.frame().version == 1 and scene.shapes_refused == 3


def test_a_frame_places_every_robot_fits_the_target_shape_and_measures_the_shape_error() -> None:
    fleet, clock = load_fleet("exp1-square-line"), Clock()
    f = fed_scene(fleet, clock).frame()
    L = fleet.spec.control.L
    assert [v.robot for v in f.robots] == fleet.robot_names and f.frame == fleet.spec.frame
    for i, v in enumerate(f.robots):
        assert v.point is not None and v.heading == pytest.approx(0.5 * i)
        base = v.base(L)
        assert base is not None
        assert math.hypot(v.point[0] - base[0], v.point[1] - base[1]) == pytest.approx(L)
        assert v.row.agent == "running"
    assert f.robots[1].row.bridge == "stopped" and f.robots[1].row.latched
    assert f.shape_error_m == pytest.approx(0.0, abs=1e-9)
    assert f.targets is not None
    np.testing.assert_allclose(f.targets, fleet.formation.targets + np.array([3.0, -1.0]), atol=1e-9)
    assert f.edges == [tuple(e) for e in fleet.formation.edges.tolist()]


def test_a_robot_not_heard_lately_has_no_place_and_the_shape_waits_for_every_robot() -> None:
    fleet, clock = load_fleet("exp1-square-line"), Clock()
    scene = fed_scene(fleet, clock)
    clock.ns += 3 * NS  # past heard_s for everyone; then all but tb3_0 speak again
    for i, r in enumerate(fleet.robot_names[1:], start=1):
        x, y = fleet.formation.targets[i]
        scene.on_pose(ControlPoint(r, fleet.spec.frame, 0, 2, float(x), float(y), 0.0), clock.ns)
    f = scene.frame()
    assert f.robots[0].point is None and f.robots[0].row.agent is None
    assert f.targets is None and f.shape_error_m is None
    # tb3_0's agent still tells its control point on rel/out: placed, without a heading
    scene.on_rel_out(RelativePosition("tb3_0", fleet.spec.frame, 0, 1, 0.5, 0.5), clock.ns)
    f = scene.frame()
    assert f.robots[0].point == (0.5, 0.5) and f.robots[0].heading is None and f.robots[0].base(0.05) is None
    p = np.array([v.point for v in f.robots])
    assert f.shape_error_m == pytest.approx(float(shape_error(p, fleet.formation.targets)))


def test_a_message_in_another_frame_or_of_another_robot_is_left_out() -> None:
    fleet, clock = load_fleet("exp1-square-line"), Clock()
    scene = FleetScene(fleet, heard_s=2.0, mono_ns=clock)
    scene.on_pose(ControlPoint("tb3_0", "odom", 0, 1, 1.0, 1.0, 0.0), clock.ns)
    scene.on_pose(ControlPoint("intruder", fleet.spec.frame, 0, 1, 1.0, 1.0, 0.0), clock.ns)
    scene.on_rel_out(RelativePosition("tb3_1", "elsewhere", 0, 1, 1.0, 1.0), clock.ns)
    assert all(v.point is None for v in scene.frame().robots)


def test_a_hostile_but_well_formed_position_is_counted_and_left_out_so_the_shape_error_stays_finite() -> None:
    fleet, clock = load_fleet("exp1-square-line"), Clock()
    scene = fed_scene(fleet, clock)
    before = scene.frame()
    frame = fleet.spec.frame
    for bad in (1e200, -1e200, math.inf, math.nan, 1000.5):
        scene.on_pose(ControlPoint("tb3_0", frame, 0, 2, bad, 0.0, 0.0), clock.ns)
        scene.on_rel_out(RelativePosition("tb3_2", frame, 0, 2, 0.0, bad), clock.ns)
    scene.on_pose(ControlPoint("tb3_3", frame, 0, 2, 1.0, 1.0, math.nan), clock.ns)
    assert scene.implausible == 11
    after = scene.frame()
    assert [v.point for v in after.robots] == [v.point for v in before.robots]
    assert after.shape_error_m == before.shape_error_m and math.isfinite(after.shape_error_m or math.nan)


def test_the_websocket_server_advertises_every_channel_and_serves_decodable_scene_messages() -> None:
    from tests.bridge.foxglove_client import FoxgloveClient

    fleet, clock = load_fleet("exp1-square-line"), Clock()
    view = FoxgloveView(fed_scene(fleet, clock), port=0, rate_hz=20.0)
    try:
        client = FoxgloveClient(view.url)
        try:
            names = fleet.robot_names
            wanted = {TOPIC_TF, TOPIC_SCENE, TOPIC_SHAPE_ERROR, *(state_topic(r) for r in names)}
            must_happen(lambda: client.server_info is not None and wanted <= client.topics(), what="advertise")
            schemas = {ch["topic"]: ch["schemaName"] for ch in client.channels.values()}
            assert schemas[TOPIC_TF] == "foxglove.FrameTransforms" and schemas[TOPIC_SCENE] == "foxglove.SceneUpdate"
            client.subscribe_all()
            must_happen(lambda: all(client.latest(t) is not None for t in wanted), what="a message on every channel")

            tf = client.latest(TOPIC_TF)
            assert tf is not None
            by_child = {t["child_frame_id"]: t for t in tf["transforms"]}
            assert set(by_child) == {base_frame(r) for r in names}
            t2 = by_child[base_frame("tb3_2")]
            assert t2["parent_frame_id"] == fleet.spec.frame
            assert 2 * math.atan2(t2["rotation"]["z"], t2["rotation"]["w"]) == pytest.approx(1.0)

            scene = client.latest(TOPIC_SCENE)
            assert scene is not None
            ents = {e["id"]: e for e in scene["entities"]}
            assert {f"robot/{r}" for r in names} | {"edges", "targets"} <= set(ents)
            for r in names:
                e = ents[f"robot/{r}"]
                assert e["frame_id"] == fleet.spec.frame and len(e["arrows"]) == 1 and r in e["texts"][0]["text"]
            assert "(latched)" in ents["robot/tb3_1"]["texts"][0]["text"]
            n_edges = len(fleet.formation.edges)
            assert len(ents["edges"]["lines"][0]["points"]) == 2 * n_edges
            assert len(ents["targets"]["lines"][0]["points"]) == 2 * n_edges

            err = client.latest(TOPIC_SHAPE_ERROR)
            assert err is not None and err["error_m"] == pytest.approx(0.0, abs=1e-9)
            assert err["robots_heard"] == len(names)
            st = client.latest(state_topic("tb3_1"))
            assert st is not None and st["bridge"] == "stopped" and st["latched"] and st["agent"] == "running"
        finally:
            client.close()
    finally:
        view.close()
