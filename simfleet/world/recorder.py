"""A rosbag2 MCAP recorder of a fleet: every odometry, cmd_vel and fleet message, as the CDR bytes that went by.

Topics are the Zenoh keys with a leading ``/`` (``/tb3_0/odom``, ``/square/tb3_0/rel/out``), typed from
:func:`agent.keys.typename_for`, so the bag opens in Foxglove or PlotJuggler like a ROS 2 recording, the
fleet's own messages included (their ``.msg`` definitions travel in the bag). A payload that is not valid
CDR of its key's type (garbage someone injected, or relayed) is counted and left out of the bag: a bag
must stay readable. :meth:`Recorder.received` is what arrived per key, valid or not; :meth:`recorded`
is what was written.

With ``scene`` the bag also carries the live view's scene (:func:`bridge.watch.ros_scene`: ``/tf``,
``/fleet/markers``, ``/fleet/shape_error``), derived from the robots' poses at most ``SCENE_HZ`` times a second as
their poses arrive, so a replay in Foxglove looks like ``triform watch``; :meth:`Recorder.scene_written` counts them,
apart from the fleet's own messages.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from agent import codec, keys
from agent.errors import CodecError
from agent.fleetfile import Fleet
from agent.transport import Received, Transport

SCENE_HZ = 10.0


class Recorder:
    """Subscribe to ``FLEET/**``, ``ROBOT/odom``, ``ROBOT/cmd_vel`` and the map-frame pose topic (``pose``) of every
    robot; write ``path`` (a new folder)."""

    def __init__(self, path: Path, fleet: Fleet, transport: Transport, scene: bool = False) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = path
        self._cmd_types = {r.name: codec.CMD_VEL_TYPENAMES[r.cmd_vel_guess] for r in fleet.spec.robots}
        self._pose_types: dict[str, str] = {}
        """Key of each robot's map-frame pose topic (its ``pose`` source, on Zenoh as ros2dds maps it) -> ROS type."""
        for r in fleet.robot_names:
            source = fleet.pose(r)
            topic, ros_type = source.resolved_topic(r), source.ros_type
            if topic is not None and ros_type is not None:
                self._pose_types[topic.strip("/")] = ros_type
        self._writer: Any = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._conns: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._received: dict[str, int] = {}
        self._recorded: dict[str, int] = {}
        self._malformed: dict[str, int] = {}
        self._closed = False
        self._listeners: list[Any] = []
        self._scene: Any = None
        self._scene_at = 0
        self._scene_written: dict[str, int] = {}
        if scene:
            from bridge.fleetstatus import heard_window
            from bridge.watch import FleetScene

            self._scene = FleetScene(fleet, heard_window(fleet))
            self._scene.attach(transport)
        transport.subscribe(keys.all_fleet(fleet.name), self._on_sample)
        for r in fleet.robot_names:
            transport.subscribe(keys.odom(r), self._on_sample)
            transport.subscribe(keys.cmd_vel(r), self._on_sample)
        for key in self._pose_types:
            transport.subscribe(key, self._on_sample)

    def add_listener(self, fn: Any) -> None:
        """Also hand every valid sample to ``fn(key, typename, message)`` (the live monitor uses this)."""
        self._listeners.append(fn)

    def _typename(self, key: str) -> str | None:
        robot = key.split("/", 1)[0]
        return self._pose_types.get(key) or keys.typename_for(key, self._cmd_types.get(robot))

    def _on_sample(self, rx: Received) -> None:
        typename = self._typename(rx.key)
        with self._lock:
            self._received[rx.key] = self._received.get(rx.key, 0) + 1
        if typename is None:
            with self._lock:
                self._malformed[rx.key] = self._malformed.get(rx.key, 0) + 1
            return
        try:
            msg = codec.deserialize(rx.payload, typename)
        except CodecError:
            with self._lock:
                self._malformed[rx.key] = self._malformed.get(rx.key, 0) + 1
            return
        stamp = time.time_ns()
        with self._lock:
            if self._closed:
                return
            conn = self._conns.get(rx.key)
            if conn is None:
                conn = self._conns[rx.key] = self._writer.add_connection(
                    "/" + rx.key, typename, typestore=codec.typestore()
                )
            self._writer.write(conn, stamp, rx.payload)
            self._recorded[rx.key] = self._recorded.get(rx.key, 0) + 1
            if self._scene is not None and typename == codec.ControlPoint.TYPENAME:
                self._write_scene(stamp)
        for fn in self._listeners:
            fn(rx.key, typename, msg)

    def _write_scene(self, stamp: int) -> None:
        """The scene now, if the last was written ``1 / SCENE_HZ`` s ago or more (under the lock)."""
        from bridge.watch import ros_scene

        if stamp - self._scene_at < int(1e9 / SCENE_HZ):
            return
        self._scene_at = stamp
        for topic, typename, raw in ros_scene(self._scene.frame()):
            conn = self._conns.get(topic)
            if conn is None:
                conn = self._conns[topic] = self._writer.add_connection(topic, typename, typestore=codec.typestore())
            self._writer.write(conn, stamp, raw)
            self._scene_written[topic] = self._scene_written.get(topic, 0) + 1

    def scene_version(self) -> int | None:
        """The formation version the bag's scene draws (``None``: no scene recorded)."""
        return None if self._scene is None else int(self._scene.version)

    def scene_written(self) -> dict[str, int]:
        """Scene messages written per topic."""
        with self._lock:
            return dict(self._scene_written)

    def received(self) -> dict[str, int]:
        with self._lock:
            return dict(self._received)

    def recorded(self) -> dict[str, int]:
        with self._lock:
            return dict(self._recorded)

    def malformed(self) -> dict[str, int]:
        with self._lock:
            return dict(self._malformed)

    def close(self) -> None:
        """Finish the bag (idempotent); samples arriving later are counted as received only."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.close()


def bag_counts(path: Path, scene: bool = False) -> dict[str, int]:
    """Messages per topic of a rosbag2 folder, read back with rosbags (every message is deserialized); the scene's
    topics (:data:`bridge.watch.SCENE_TOPICS`) only with ``scene``."""
    from rosbags.rosbag2 import Reader

    from bridge.watch import SCENE_TOPICS

    counts: dict[str, int] = {}
    ts = codec.typestore()
    with Reader(path) as reader:
        for conn, _t, raw in reader.messages():
            ts.deserialize_cdr(raw, conn.msgtype)
            if scene or conn.topic not in SCENE_TOPICS:
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts
