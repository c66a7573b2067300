"""``triform watch`` and ``fleet up --foxglove``: a running fleet in Foxglove, live, from what its processes publish.

:class:`FleetScene` keeps each robot's control point and heading (its bridge's ``FLEET/ROBOT/pose``; its agent's
``rel/out`` for the position while no pose is heard) and, through :class:`~bridge.fleetstatus.FleetWatch`, every
agent's and bridge's state; :meth:`FleetScene.frame` makes a :class:`SceneFrame` of it (plain data, clock passed in):
the robots, the formation edges, the target shape fitted onto the robots as the shape error measures it, the shape
error. :class:`FoxgloveView` serves frames on the foxglove-sdk WebSocket server (the ``foxglove`` extra):

=======================  =========================  ===========================================================
topic                    schema                     what
=======================  =========================  ===========================================================
``/tf``                  foxglove.FrameTransforms   fleet frame -> ``ROBOT/base_link`` (axle midpoint, heading)
``/fleet/scene``         foxglove.SceneUpdate       ``robot/ROBOT`` (heading arrow, control point, state label),
                                                    ``edges`` (the formation's), ``targets`` (the fitted shape)
``/fleet/shape_error``   JSON                       ``error_m``, ``tolerance_m``, ``robots_heard``, ``version``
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
from agent.codec import ControlPoint, RelativePosition, quaternion_from_yaw
from agent.defaults import plausible_position
from agent.errors import CodecError
from agent.fleetfile import Fleet, ShapeLatch
from agent.metrics import fitted_targets, shape_error, tolerance_of
from agent.transport import Received, Transport
from agent.types import FloatArray
from bridge.errors import BridgeError
from bridge.fleetstatus import FleetWatch, RobotRow, heard_window

NS = 1_000_000_000
DEFAULT_PORT = 8765
PUBLISH_HZ = 10.0
TOPIC_TF, TOPIC_SCENE, TOPIC_SHAPE_ERROR = "/tf", "/fleet/scene", "/fleet/shape_error"
TOPIC_MARKERS = "/fleet/markers"
"""The scene as visualization_msgs/MarkerArray, in a bag (:func:`ros_scene`)."""
ARROW_M, POINT_M, LABEL_Z_M, EDGE_M, TARGET_M = 0.18, 0.06, 0.25, 0.02, 0.01
"""Drawing sizes (m): heading arrow length, control point diameter, label height, edge and target line widths."""
SCENE_TOPICS = frozenset({TOPIC_TF, TOPIC_MARKERS, TOPIC_SHAPE_ERROR})
"""What :func:`ros_scene` writes: none is a fleet key's topic (``/KEY``: ``ROBOT/odom``, ``ROBOT/cmd_vel``, or three
parts and more)."""
EDGE_RGBA, TARGET_RGBA = (0.2, 0.5, 1.0, 1.0), (1.0, 0.6, 0.0, 0.8)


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

    @property
    def label(self) -> str:
        text = f"{self.robot}: agent {self.row.agent or 'not heard'}, bridge {self.row.bridge or 'not heard'}"
        return text + " (latched)" if self.row.latched else text

    @property
    def colour(self) -> tuple[float, float, float]:
        """RGB: grey not heard, red stopped or not running, green driving."""
        row = self.row
        if not row.heard:
            return 0.5, 0.5, 0.5
        if row.latched or row.bridge in ("stopped", "no_stop_channel") or row.agent != "running":
            return 0.9, 0.2, 0.1
        return 0.1, 0.7, 0.3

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
    version: int = 0
    """The formation version drawn (0: the fleet file's; above: the operator's, ``triform fleet shape``)."""

    def edge_segments(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """The formation's edges between the robots' control points (m), those of robots placed."""
        out = []
        for a, b in self.edges:
            pa, pb = self.robots[a].point, self.robots[b].point
            if pa is not None and pb is not None:
                out.append((pa, pb))
        return out

    def target_segments(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """The formation's edges between the fitted targets (m); none until every robot is placed."""
        if self.targets is None:
            return []
        tg = [(float(x), float(y)) for x, y in self.targets]
        return [(tg[a], tg[b]) for a, b in self.edges]

    @property
    def robots_heard(self) -> int:
        return sum(v.point is not None for v in self.robots)


SHAPE_QUERY_S = 2.0
"""How long (s) an attaching scene waits for the router's word on the fleet's current shape."""


class FleetScene:
    """The fleet as the view draws it; thread-safe (Zenoh's threads feed it, the publisher reads it).

    The formation drawn (edges, fitted targets, shape error) follows the operator's shapes as the agents do: one of
    a higher version that is a valid shape of this fleet (:meth:`agent.fleetfile.Fleet.reshaped`) replaces it, on
    the shape key or from the router's latch when the scene attaches.
    """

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
        self._lock = threading.Lock()
        self._pose: dict[str, tuple[int, float, float, float]] = {}
        self._rel: dict[str, tuple[int, float, float]] = {}
        self.shapes = ShapeLatch(fleet)
        """The operator's newest valid shape, as the router keeps it: the formation drawn."""
        self.implausible = 0
        """Positions left out: not finite, or beyond the plausible coordinates (``agent.defaults.MAX_COORD_M``). The
        codec decodes any float; the agents judge their inputs, and so must the view that draws them."""

    @property
    def version(self) -> int:
        """The formation version drawn."""
        return self.shapes.current()[0]

    @property
    def shapes_refused(self) -> int:
        """Operator shapes that did not decode or are no valid shape of this fleet (not drawn)."""
        return self.shapes.refused

    def attach(self, transport: Transport) -> None:
        """Subscribe ``transport`` to every robot's pose, ``rel/out``, statuses, commands and presence, and the
        operator's shapes; ask the router for the current one on a thread of its own (it may not answer)."""
        self.status.attach(transport)
        for r in self.names:
            transport.subscribe(keys.pose(self.fleet.name, r), self._on_pose_sample)
            transport.subscribe(keys.rel_out(self.fleet.name, r), self._on_rel_sample)
        key = keys.shape(self.fleet.name)

        def on_shape_sample(rx: Received) -> None:
            self.on_shape(rx.payload)

        transport.subscribe(key, on_shape_sample)

        def ask() -> None:
            try:
                for rx in transport.query(key, SHAPE_QUERY_S):
                    self.on_shape(rx.payload)
            except Exception:  # the transport closing under the query: the subscription still follows
                return

        threading.Thread(target=ask, name="scene shape query", daemon=True).start()

    def on_shape(self, raw: bytes) -> bool:
        """An operator's :class:`~agent.codec.FormationShape`; ``True`` if the scene now draws it."""
        return self.shapes.on_shape(raw)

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

    def _plausible(self, *values: float) -> bool:
        if plausible_position(*values):
            return True
        with self._lock:
            self.implausible += 1
        return False

    def on_pose(self, msg: ControlPoint, rx_ns: int) -> None:
        ours = msg.robot in self.status.robots and msg.frame == self.fleet.spec.frame
        if ours and self._plausible(msg.x, msg.y, msg.heading):
            with self._lock:
                self._pose[msg.robot] = (rx_ns, msg.x, msg.y, msg.heading)

    def on_rel_out(self, msg: RelativePosition, rx_ns: int) -> None:
        ours = msg.sender in self.status.robots and msg.reference == self.fleet.spec.frame
        if ours and self._plausible(msg.x, msg.y):
            with self._lock:
                self._rel[msg.sender] = (rx_ns, msg.x, msg.y)

    def frame(self) -> SceneFrame:
        now = self._mono()
        rows = {row.robot: row for row in self.status.rows()}
        robots = []
        version, formation = self.shapes.current()
        tolerance = tolerance_of(formation.targets, self.fleet.spec.run.shape_tolerance)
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
            targets = fitted_targets(p, formation.targets)
            err = float(shape_error(p, formation.targets))
        return SceneFrame(
            stamp_ns=self._wall(),
            frame=self.fleet.spec.frame,
            L=self.fleet.spec.control.L,
            robots=robots,
            edges=[(int(a), int(b)) for a, b in formation.edges.tolist()],
            targets=targets,
            shape_error_m=err,
            tolerance_m=tolerance,
            version=version,
        )


def state_message(row: RobotRow) -> dict[str, Any]:
    """The JSON of ``/ROBOT/state`` (``None`` where not heard)."""
    return {
        "robot": row.robot,
        "agent": row.agent,
        "version": row.version,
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
        "version": {"type": ["integer", "null"]},
        "bridge": _TEXT,
        "latched": {"type": "boolean"},
        **{k: _NUM for k in ("agent_hz", "cmd_hz", "odom_hz", "latency_p50_ms", "latency_p99_ms")},
        "command": {"type": ["object", "null"], "properties": {"ux": {"type": "number"}, "uy": {"type": "number"}}},
        "processes": {"type": "array", "items": {"type": "string"}},
    },
}
SHAPE_ERROR_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "error_m": _NUM,
        "tolerance_m": {"type": "number"},
        "robots_heard": {"type": "integer"},
        "version": {"type": "integer"},
    },
}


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
            raise BridgeError("the Foxglove view needs foxglove-sdk: pip install 'triform[foxglove]'") from exc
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
            return m.Quaternion(**dict(zip("xyzw", quaternion_from_yaw(yaw), strict=True)))

        def at(x: float, y: float, yaw: float = 0.0) -> Any:
            return m.Pose(position=m.Vector3(x=x, y=y, z=0.0), orientation=quat(yaw))

        def pt(x: float, y: float) -> Any:
            return m.Point3(x=x, y=y, z=0.0)

        transforms, entities = [], []
        for v in f.robots:
            colour = m.Color(r=v.colour[0], g=v.colour[1], b=v.colour[2], a=1.0)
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
            arrows = []
            if base is not None and v.heading is not None:
                arrows.append(
                    m.ArrowPrimitive(
                        pose=at(base[0], base[1], v.heading),
                        shaft_length=ARROW_M * 2 / 3,
                        shaft_diameter=0.03,
                        head_length=ARROW_M / 3,
                        head_diameter=0.07,
                        color=colour,
                    )
                )
            size = m.Vector3(x=POINT_M, y=POINT_M, z=POINT_M)
            entities.append(
                m.SceneEntity(
                    timestamp=ts,
                    frame_id=f.frame,
                    id=f"robot/{v.robot}",
                    arrows=arrows,
                    spheres=[m.SpherePrimitive(pose=at(*v.point), size=size, color=colour)],
                    texts=[
                        m.TextPrimitive(
                            pose=m.Pose(position=m.Vector3(x=v.point[0], y=v.point[1], z=LABEL_Z_M)),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=colour,
                            text=v.label,
                        )
                    ],
                )
            )
        line_list = m.LinePrimitiveLineType.LineList
        for name, segments, thickness, rgba in (
            ("edges", f.edge_segments(), EDGE_M, EDGE_RGBA),
            ("targets", f.target_segments(), TARGET_M, TARGET_RGBA),
        ):
            points = [pt(*p) for seg in segments for p in seg]
            colour = m.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
            lines = [m.LinePrimitive(type=line_list, thickness=thickness, points=points, color=colour)]
            entities.append(m.SceneEntity(timestamp=ts, frame_id=f.frame, id=name, lines=lines))
        self._tf.log(m.FrameTransforms(transforms=transforms), log_time=f.stamp_ns)
        self._scene.log(m.SceneUpdate(entities=entities), log_time=f.stamp_ns)
        self._error.log(
            {
                "error_m": f.shape_error_m,
                "tolerance_m": f.tolerance_m,
                "robots_heard": f.robots_heard,
                "version": f.version,
            },
            log_time=f.stamp_ns,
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


TF_MESSAGE, MARKER_ARRAY, FLOAT64 = (
    "tf2_msgs/msg/TFMessage",
    "visualization_msgs/msg/MarkerArray",
    "std_msgs/msg/Float64",
)


def ros_scene(f: SceneFrame) -> list[tuple[str, str, bytes]]:
    """The scene of ``f`` as ROS 2 messages, (topic, type name, CDR): ``/tf`` (TFMessage, as the live view's),
    ``/fleet/markers`` (MarkerArray: ``robots`` arrows and ``labels`` per robot placed, ``edges``, ``targets``) and,
    once every robot is placed, ``/fleet/shape_error`` (Float64, m)."""
    ts = codec.typestore()
    T = ts.types
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=f.stamp_ns // NS, nanosec=f.stamp_ns % NS), frame_id=f.frame
    )
    vec, point, quat_t = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    marker_t, rgba_t = T["visualization_msgs/msg/Marker"], T["std_msgs/msg/ColorRGBA"]

    def quat(yaw: float) -> Any:
        return quat_t(**dict(zip("xyzw", quaternion_from_yaw(yaw), strict=True)))

    def marker(ns: str, ident: int, kind: int, x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0,
               scale: tuple[float, float, float] = (1.0, 1.0, 1.0), rgba: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0),
               points: list[Any] | None = None, text: str = "") -> Any:  # fmt: skip
        return marker_t(
            header=header, ns=ns, id=ident, type=kind, action=marker_t.ADD,
            pose=T["geometry_msgs/msg/Pose"](position=point(x=x, y=y, z=z), orientation=quat(yaw)),
            scale=vec(x=scale[0], y=scale[1], z=scale[2]), color=rgba_t(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
            points=points or [], colors=[], texture_resource="",
            texture=T["sensor_msgs/msg/CompressedImage"](header=header, format="", data=np.zeros(0, dtype=np.uint8)),
            uv_coordinates=[], text=text, mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False,
        )  # fmt: skip

    transforms, markers = [], []
    for i, v in enumerate(f.robots):
        base = v.base(f.L)
        if base is not None and v.heading is not None:
            transforms.append(
                T["geometry_msgs/msg/TransformStamped"](
                    header=header,
                    child_frame_id=base_frame(v.robot),
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=vec(x=base[0], y=base[1], z=0.0), rotation=quat(v.heading)
                    ),
                )
            )
            markers.append(marker("robots", i, marker_t.ARROW, base[0], base[1], 0.0, v.heading,
                                  (ARROW_M, 0.03, 0.07), (*v.colour, 1.0)))  # fmt: skip
        if v.point is not None:
            markers.append(marker("labels", i, marker_t.TEXT_VIEW_FACING, v.point[0], v.point[1], LABEL_Z_M,
                                  scale=(0.0, 0.0, 0.08), rgba=(*v.colour, 1.0), text=v.label))  # fmt: skip
    for ns, segments, width, rgba in (
        ("edges", f.edge_segments(), EDGE_M, EDGE_RGBA),
        ("targets", f.target_segments(), TARGET_M, TARGET_RGBA),
    ):
        pts = [point(x=p[0], y=p[1], z=0.0) for seg in segments for p in seg]
        markers.append(marker(ns, 0, marker_t.LINE_LIST, scale=(width, 0.0, 0.0), rgba=rgba, points=pts))
    out = [
        (TOPIC_TF, TF_MESSAGE, bytes(ts.serialize_cdr(T[TF_MESSAGE](transforms=transforms), TF_MESSAGE))),
        (TOPIC_MARKERS, MARKER_ARRAY, bytes(ts.serialize_cdr(T[MARKER_ARRAY](markers=markers), MARKER_ARRAY))),
    ]
    if f.shape_error_m is not None:
        out.append((TOPIC_SHAPE_ERROR, FLOAT64, bytes(ts.serialize_cdr(T[FLOAT64](data=f.shape_error_m), FLOAT64))))
    return out
