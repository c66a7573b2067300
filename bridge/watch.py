"""``triform watch`` and ``fleet up --foxglove``: a running fleet in Foxglove, live, from what its processes publish.

:class:`FleetScene` keeps each robot's control point and heading (its bridge's ``FLEET/ROBOT/pose``; its agent's
``rel/out`` for the position while no pose is heard) and, through :class:`~bridge.fleetstatus.FleetWatch`, every
agent's and bridge's state; :meth:`FleetScene.frame` makes a :class:`SceneFrame` of it (plain data, clock passed in):
the robots, the formation edges, the target shape fitted onto the robots as the shape error measures it, the shape
error. :class:`FoxgloveView` serves frames on the foxglove-sdk WebSocket server (the ``sim`` extra):

=======================  =========================  ===========================================================
topic                    schema                     what
=======================  =========================  ===========================================================
``/tf``                  foxglove.FrameTransforms   fleet frame -> ``ROBOT/base_link`` (axle midpoint, heading)
``/fleet/scene``         foxglove.SceneUpdate       ``robot/ROBOT`` (heading arrow, control point, state label),
                                                    ``edges`` (the formation's), ``targets`` (the fitted shape)
``/fleet/shape_error``   JSON                       ``error_m``, ``tolerance_m``, ``robots_heard``
``/ROBOT/state``         JSON                       agent and bridge state, ``latched``, rates (Hz), latency (ms)
=======================  =========================  ===========================================================
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent import codec, keys
from agent.codec import ControlPoint, RelativePosition
from agent.errors import CodecError
from agent.fleetfile import Fleet
from agent.metrics import fitted_targets, shape_error, shape_tolerance
from agent.transport import Received, Transport
from agent.types import FloatArray
from bridge.errors import BridgeError
from bridge.fleetstatus import FleetWatch, RobotRow, heard_window

NS = 1_000_000_000
DEFAULT_PORT = 8765
PUBLISH_HZ = 10.0
TOPIC_TF, TOPIC_SCENE, TOPIC_SHAPE_ERROR = "/tf", "/fleet/scene", "/fleet/shape_error"


def state_topic(robot: str) -> str:
    return f"/{robot}/state"


def base_frame(robot: str) -> str:
    return f"{robot}/base_link"


@dataclass(frozen=True)
class RobotView:
    """One robot in the fleet frame: control point (x, y) m, heading rad (``None``: not heard lately, or only its
    agent's ``rel/out``, which carries no heading), and its row of ``fleet status``."""

    robot: str
    point: tuple[float, float] | None
    heading: float | None
    row: RobotRow

    def base(self, L: float) -> tuple[float, float] | None:
        """The axle midpoint (m), ``L`` m behind the control point; ``None`` without a heading."""
        if self.point is None or self.heading is None:
            return None
        return self.point[0] - L * math.cos(self.heading), self.point[1] - L * math.sin(self.heading)


@dataclass(frozen=True)
class SceneFrame:
    """What the view shows at ``stamp_ns`` (wall clock); ``targets`` (N, 2) m and ``shape_error_m`` need every
    robot's control point."""

    stamp_ns: int
    frame: str
    L: float
    robots: list[RobotView]
    edges: list[tuple[int, int]]
    targets: FloatArray | None
    shape_error_m: float | None
    tolerance_m: float


class FleetScene:
    """The fleet as the view draws it; thread-safe (Zenoh's threads feed it, the publisher reads it)."""

    def __init__(
        self,
        fleet: Fleet,
        heard_s: float,
        mono_ns: Callable[[], int] = time.monotonic_ns,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.fleet = fleet
        self.names = fleet.robot_names
        self.heard_ns = int(heard_s * NS)
        self._mono, self._wall = mono_ns, wall_ns
        self.status = FleetWatch(fleet.name, self.names, heard_s, mono_ns)
        tol = fleet.spec.run.shape_tolerance
        self.tolerance = tol if tol is not None else shape_tolerance(fleet.formation.targets)
        self._lock = threading.Lock()
        self._pose: dict[str, tuple[int, float, float, float]] = {}
        self._rel: dict[str, tuple[int, float, float]] = {}

    def attach(self, transport: Transport) -> None:
        """Subscribe ``transport`` to every robot's pose, ``rel/out``, statuses, commands and presence."""
        self.status.attach(transport)
        for r in self.names:
            transport.subscribe(keys.pose(self.fleet.name, r), self._on_pose_sample)
            transport.subscribe(keys.rel_out(self.fleet.name, r), self._on_rel_sample)

    def _on_pose_sample(self, rx: Received) -> None:
        try:
            self.on_pose(codec.decode(rx.payload, ControlPoint), rx.received_ns)
        except CodecError:
            return

    def _on_rel_sample(self, rx: Received) -> None:
        try:
            self.on_rel_out(codec.decode(rx.payload, RelativePosition), rx.received_ns)
        except CodecError:
            return

    def on_pose(self, msg: ControlPoint, rx_ns: int) -> None:
        if msg.robot in self.status.robots and msg.frame == self.fleet.spec.frame:
            with self._lock:
                self._pose[msg.robot] = (rx_ns, msg.x, msg.y, msg.heading)

    def on_rel_out(self, msg: RelativePosition, rx_ns: int) -> None:
        if msg.sender in self.status.robots and msg.reference == self.fleet.spec.frame:
            with self._lock:
                self._rel[msg.sender] = (rx_ns, msg.x, msg.y)

    def frame(self) -> SceneFrame:
        now = self._mono()
        rows = {row.robot: row for row in self.status.rows()}
        robots = []
        with self._lock:
            for r in self.names:
                pose, rel = self._pose.get(r), self._rel.get(r)
                if pose is not None and now - pose[0] <= self.heard_ns:
                    robots.append(RobotView(r, (pose[1], pose[2]), pose[3], rows[r]))
                elif rel is not None and now - rel[0] <= self.heard_ns:
                    robots.append(RobotView(r, (rel[1], rel[2]), None, rows[r]))
                else:
                    robots.append(RobotView(r, None, None, rows[r]))
        targets, err = None, None
        if all(v.point is not None for v in robots):
            p = np.array([v.point for v in robots], dtype=np.float64)
            targets = fitted_targets(p, self.fleet.formation.targets)
            err = float(shape_error(p, self.fleet.formation.targets))
        return SceneFrame(
            stamp_ns=self._wall(),
            frame=self.fleet.spec.frame,
            L=self.fleet.spec.control.L,
            robots=robots,
            edges=[(int(a), int(b)) for a, b in self.fleet.formation.edges.tolist()],
            targets=targets,
            shape_error_m=err,
            tolerance_m=self.tolerance,
        )


def state_message(row: RobotRow) -> dict[str, Any]:
    """The JSON of ``/ROBOT/state`` (``None`` where not heard)."""
    return {
        "robot": row.robot,
        "agent": row.agent,
        "bridge": row.bridge,
        "latched": row.latched,
        "agent_hz": row.agent_hz,
        "cmd_hz": row.cmd_hz,
        "odom_hz": row.odom_hz,
        "latency_p50_ms": row.latency_p50_ms,
        "latency_p99_ms": row.latency_p99_ms,
        "command": None if row.command is None else {"ux": row.command[0], "uy": row.command[1]},
        "processes": list(row.alive),
    }


_NUM = {"type": ["number", "null"]}
_TEXT = {"type": ["string", "null"]}
STATE_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "robot": {"type": "string"},
        "agent": _TEXT,
        "bridge": _TEXT,
        "latched": {"type": "boolean"},
        **{k: _NUM for k in ("agent_hz", "cmd_hz", "odom_hz", "latency_p50_ms", "latency_p99_ms")},
        "command": {"type": ["object", "null"], "properties": {"ux": {"type": "number"}, "uy": {"type": "number"}}},
        "processes": {"type": "array", "items": {"type": "string"}},
    },
}
SHAPE_ERROR_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"error_m": _NUM, "tolerance_m": {"type": "number"}, "robots_heard": {"type": "integer"}},
}


def _colour(row: RobotRow) -> tuple[float, float, float]:
    if not row.heard:
        return 0.5, 0.5, 0.5
    if row.latched or row.bridge in ("stopped", "no_stop_channel") or row.agent != "running":
        return 0.9, 0.2, 0.1
    return 0.1, 0.7, 0.3


class FoxgloveView:
    """Serve :class:`SceneFrame`\\ s on a Foxglove WebSocket server (``host``:``port``; 0: a free port) at
    ``rate_hz`` until :meth:`close`; its own foxglove context, so several views can share a process."""

    def __init__(
        self, scene: FleetScene, host: str = "127.0.0.1", port: int = DEFAULT_PORT, rate_hz: float = PUBLISH_HZ
    ):
        try:
            import foxglove
            from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
        except ImportError as exc:
            raise BridgeError("the Foxglove view needs foxglove-sdk: pip install 'triform[sim]'") from exc
        self.scene = scene
        self._fx = foxglove
        self._ctx = foxglove.Context()
        self._tf = FrameTransformsChannel(TOPIC_TF, context=self._ctx)
        self._scene = SceneUpdateChannel(TOPIC_SCENE, context=self._ctx)
        self._error = foxglove.Channel(TOPIC_SHAPE_ERROR, schema=SHAPE_ERROR_SCHEMA, context=self._ctx)
        self._state = {r: foxglove.Channel(state_topic(r), schema=STATE_SCHEMA, context=self._ctx) for r in scene.names}
        try:
            self._server = foxglove.start_server(
                name=f"triform {scene.fleet.name}", host=host, port=port, context=self._ctx
            )
        except Exception as exc:  # the SDK's own error type for a port in use
            raise BridgeError(f"cannot serve Foxglove on {host}:{port}: {exc}") from exc
        self.host, self.port = host, self._server.port
        self.published = 0
        """Frames published so far."""
        self._period = 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="foxglove view", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self.publish(self.scene.frame())

    def publish(self, f: SceneFrame) -> None:
        m = self._fx.messages
        ts = m.Timestamp(f.stamp_ns // NS, f.stamp_ns % NS)

        def quat(yaw: float) -> Any:
            return m.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))

        def at(x: float, y: float, yaw: float = 0.0) -> Any:
            return m.Pose(position=m.Vector3(x=x, y=y, z=0.0), orientation=quat(yaw))

        def pt(x: float, y: float) -> Any:
            return m.Point3(x=x, y=y, z=0.0)

        transforms, entities = [], []
        for v in f.robots:
            r, g, b = _colour(v.row)
            colour = m.Color(r=r, g=g, b=b, a=1.0)
            base = v.base(f.L)
            if base is not None and v.heading is not None:
                transforms.append(
                    m.FrameTransform(
                        timestamp=ts,
                        parent_frame_id=f.frame,
                        child_frame_id=base_frame(v.robot),
                        translation=m.Vector3(x=base[0], y=base[1], z=0.0),
                        rotation=quat(v.heading),
                    )
                )
            if v.point is None:
                entities.append(m.SceneEntity(timestamp=ts, frame_id=f.frame, id=f"robot/{v.robot}"))
                continue
            label = f"{v.robot}: agent {v.row.agent or 'not heard'}, bridge {v.row.bridge or 'not heard'}"
            if v.row.latched:
                label += " (latched)"
            arrows = []
            if base is not None and v.heading is not None:
                arrows.append(
                    m.ArrowPrimitive(
                        pose=at(base[0], base[1], v.heading),
                        shaft_length=0.12,
                        shaft_diameter=0.03,
                        head_length=0.06,
                        head_diameter=0.07,
                        color=colour,
                    )
                )
            entities.append(
                m.SceneEntity(
                    timestamp=ts,
                    frame_id=f.frame,
                    id=f"robot/{v.robot}",
                    arrows=arrows,
                    spheres=[
                        m.SpherePrimitive(pose=at(*v.point), size=m.Vector3(x=0.06, y=0.06, z=0.06), color=colour)
                    ],
                    texts=[
                        m.TextPrimitive(
                            pose=m.Pose(position=m.Vector3(x=v.point[0], y=v.point[1], z=0.25)),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=colour,
                            text=label,
                        )
                    ],
                )
            )
        edge_points = []
        for a, b in f.edges:
            pa, pb = f.robots[a].point, f.robots[b].point
            if pa is not None and pb is not None:
                edge_points += [pt(*pa), pt(*pb)]
        line_list = m.LinePrimitiveLineType.LineList
        entities.append(
            m.SceneEntity(
                timestamp=ts,
                frame_id=f.frame,
                id="edges",
                lines=[
                    m.LinePrimitive(
                        type=line_list, thickness=0.02, points=edge_points, color=m.Color(r=0.2, g=0.5, b=1.0, a=1.0)
                    )
                ],
            )
        )
        target_lines = []
        if f.targets is not None:
            tg = f.targets
            target_lines.append(
                m.LinePrimitive(
                    type=line_list,
                    thickness=0.01,
                    points=[pt(*tg[i]) for e in f.edges for i in e],
                    color=m.Color(r=1.0, g=0.6, b=0.0, a=0.8),
                )
            )
        entities.append(m.SceneEntity(timestamp=ts, frame_id=f.frame, id="targets", lines=target_lines))
        self._tf.log(m.FrameTransforms(transforms=transforms), log_time=f.stamp_ns)
        self._scene.log(m.SceneUpdate(entities=entities), log_time=f.stamp_ns)
        heard = sum(v.point is not None for v in f.robots)
        self._error.log(
            {"error_m": f.shape_error_m, "tolerance_m": f.tolerance_m, "robots_heard": heard}, log_time=f.stamp_ns
        )
        for v in f.robots:
            self._state[v.robot].log(state_message(v.row), log_time=f.stamp_ns)
        self.published += 1

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join()
        self._server.stop()


def serve(fleet: Fleet, transport: Transport, host: str = "127.0.0.1", port: int = DEFAULT_PORT) -> FoxgloveView:
    """A :class:`FoxgloveView` of ``fleet`` fed by ``transport`` (open on the fleet's router)."""
    scene = FleetScene(fleet, heard_window(fleet))
    scene.attach(transport)
    return FoxgloveView(scene, host, port)
