"""TurtleBot3 stand-ins as real ROS 2 nodes (rclpy), and a ROS 2 node that listens to what a fleet sends them.

Run by the Python of a ROS 2 venv (``scripts/ros2-venvs.sh``), not triform's: rclpy and the message packages
come from the rclpy wheels of that distro, and the script puts this repository on ``sys.path`` itself, so the
robot's model (odometry from zero, last command kept for ever, the board's 0.01 steps and limits) is
:class:`simfleet.standins.tb3.Tb3StandIn`'s, as on the other transports.

``robots SPECS_JSON``: one node per robot, each in a ROS 2 context (a DDS participant) of its own as on separate
robots: node ``turtlebot3_node`` in namespace ``<name>``, subscribing ``cmd_vel`` (``geometry_msgs/Twist`` or
``TwistStamped``, per robot) and publishing ``odom`` (``nav_msgs/Odometry``, frames ``<name>/odom`` ->
``<name>/base_footprint``) about every 50 ms, both with turtlebot3_node's QoS (keep last 10, reliable, volatile).
About once a second each robot notes the publishers of its ``cmd_vel`` in its ROS graph (node, namespace, type), as
``ros2 topic info -v`` would show them on the robot; the report lists every one seen (``cmd_vel_publishers``).

``listen SPECS_JSON``: one node, ``cmd_vel_listener``, subscribing every robot's ``cmd_vel`` with the robot's type
(reliable, volatile, keep all) and recording each command (its DDS source timestamp, header, velocities) as
rclpy decoded it.

Both print ``ready`` on stdout once their nodes exist and run until SIGTERM or SIGINT, then write their report
(JSON) to ``--report``. SPECS_JSON is a list of :class:`~simfleet.standins.tb3.StandInSpec` fields.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import threading
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script by another venv's Python: find the repository
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np

from agent.sources import DriftSpec
from bridge.pose import PoseSource
from simfleet.standins.tb3 import StandInFleet, StandInSpec, Tb3StandIn

QOS_DEPTH = 10
"""turtlebot3_node's ``rclcpp::QoS(rclcpp::KeepLast(10))`` on ``cmd_vel`` and ``odom`` (reliable, volatile)."""
NODE_NAME = "turtlebot3_node"
GRAPH_EVERY = 20
"""Odometry publishes (50 ms apart) between two looks at the graph."""


def _ros() -> tuple[Any, Any, Any]:
    """rclpy, geometry_msgs.msg, nav_msgs.msg (imported late: only a ROS 2 venv has them)."""
    return (
        importlib.import_module("rclpy"),
        importlib.import_module("geometry_msgs.msg"),
        importlib.import_module("nav_msgs.msg"),
    )


def tb3_qos(keep_all: bool = False) -> Any:
    """turtlebot3_node's QoS; ``keep_all`` for a listener that must not lose a sample it was sent when it falls
    behind (history is the reader's own business: it matches the same writers)."""
    qos = importlib.import_module("rclpy.qos")
    return qos.QoSProfile(
        depth=QOS_DEPTH,
        history=qos.HistoryPolicy.KEEP_ALL if keep_all else qos.HistoryPolicy.KEEP_LAST,
        reliability=qos.ReliabilityPolicy.RELIABLE,
        durability=qos.DurabilityPolicy.VOLATILE,
    )


def twist_of(msg: Any) -> Any:
    """The Twist inside ``msg`` (a Twist, or a TwistStamped's)."""
    return msg.twist if hasattr(msg, "header") else msg


class RclpyTurtleBot(Tb3StandIn):
    """One stand-in robot as a ROS 2 node in a context of its own."""

    def __init__(self, spec: StandInSpec) -> None:
        rclpy, geometry_msgs, nav_msgs = _ros()
        super().__init__(spec)
        self._geometry, self._nav = geometry_msgs, nav_msgs
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=spec.domain_id)
        self.node = rclpy.create_node(NODE_NAME, namespace=spec.name, context=self.context)
        cmd_type = geometry_msgs.TwistStamped if spec.cmd_vel_type == "TwistStamped" else geometry_msgs.Twist
        self._inbox: list[tuple[float, float]] = []
        self._inbox_lock = threading.Lock()
        self._sub = self.node.create_subscription(cmd_type, "cmd_vel", self._on_cmd_vel, tb3_qos())
        self._pub = self.node.create_publisher(nav_msgs.Odometry, "odom", tb3_qos())
        self.cmd_vel_publishers: set[tuple[str, str, str]] = set()
        """(namespace, node, type) of every publisher of this robot's cmd_vel its graph has shown."""

    def _on_cmd_vel(self, msg: Any) -> None:
        twist = twist_of(msg)
        with self._inbox_lock:
            self._inbox.append((float(twist.linear.x), float(twist.angular.z)))

    def take_commands(self) -> list[tuple[float, float]]:
        with self._inbox_lock:
            out, self._inbox = self._inbox, []
        return out

    def publish_odometry(self, pose: np.ndarray, v: float, w: float, stamp_ns: int) -> None:
        ns = self.spec.name
        msg = self._nav.Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        msg.header.frame_id = f"{ns}/odom"
        msg.child_frame_id = f"{ns}/base_footprint"
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
        msg.pose.pose.orientation.z = float(np.sin(0.5 * pose[2]))
        msg.pose.pose.orientation.w = float(np.cos(0.5 * pose[2]))
        msg.twist.twist.linear.x, msg.twist.twist.angular.z = float(v), float(w)
        self._pub.publish(msg)
        if self.odom_published % GRAPH_EVERY == 0:
            for info in self.node.get_publishers_info_by_topic(f"/{ns}/cmd_vel"):
                self.cmd_vel_publishers.add((info.node_namespace, info.node_name, info.topic_type))

    def close(self) -> None:
        if self.closed:
            return
        super().close()
        self.node.destroy_node()
        self.context.try_shutdown()


class CommandListener:
    """A ROS 2 node recording every command on the robots' ``cmd_vel`` as rclpy decodes it."""

    def __init__(self, specs: list[StandInSpec]) -> None:
        rclpy, geometry_msgs, _ = _ros()
        domains = {s.domain_id for s in specs}
        if len(domains) != 1:
            raise SystemExit(f"the listener joins one domain, not {sorted(domains)}")
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domains.pop())
        self.node = rclpy.create_node("cmd_vel_listener", context=self.context)
        self.heard: dict[str, list[dict[str, Any]]] = {s.name: [] for s in specs}
        self._subs = []
        for s in specs:
            kind = geometry_msgs.TwistStamped if s.cmd_vel_type == "TwistStamped" else geometry_msgs.Twist
            topic = f"/{s.name}/cmd_vel"
            self._subs.append(
                self.node.create_subscription(
                    kind, topic, lambda m, info, n=s.name: self._on(n, m, info), tb3_qos(keep_all=True)
                )
            )

    def _on(self, robot: str, msg: Any, info: Any) -> None:
        twist = twist_of(msg)
        entry: dict[str, Any] = {
            "source_stamp_ns": int(info["source_timestamp"]),
            "linear": [float(twist.linear.x), float(twist.linear.y), float(twist.linear.z)],
            "angular": [float(twist.angular.x), float(twist.angular.y), float(twist.angular.z)],
        }
        if hasattr(msg, "header"):
            entry["stamp_ns"] = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            entry["frame_id"] = str(msg.header.frame_id)
        self.heard[robot].append(entry)

    def report(self) -> dict[str, Any]:
        return {"role": "cmd_vel-listener", "heard": self.heard}

    def close(self) -> None:
        self.node.destroy_node()
        self.context.try_shutdown()


def load_specs(text: str) -> list[StandInSpec]:
    out = []
    for item in json.loads(text):
        item["start_pose"] = tuple(item.get("start_pose", (0.0, 0.0, 0.0)))
        if "drift" in item:
            item["drift"] = DriftSpec(**item["drift"])
        if item.get("map_pose") is not None:
            item["map_pose"] = PoseSource(**item["map_pose"])
        out.append(StandInSpec(**item))
    return out


def spin(nodes: list[tuple[Any, Any]], stop: threading.Event) -> None:
    """Run every (node, context) pair's callbacks, each context on its own executor thread, until ``stop``."""
    rclpy = importlib.import_module("rclpy")
    executors = importlib.import_module("rclpy.executors")
    threads = []
    for node, context in nodes:
        executor = executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)

        def run(ex: Any = executor, ctx: Any = context) -> None:
            while not stop.is_set() and rclpy.ok(context=ctx):
                ex.spin_once(timeout_sec=0.1)

        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        threads.append(thread)
    print("ready", flush=True)
    stop.wait()
    for thread in threads:
        thread.join(timeout=2.0)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("role", choices=["robots", "listen"])
    parser.add_argument("specs", help="JSON list of StandInSpec fields")
    parser.add_argument("--report", type=Path, required=True)
    args = parser.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, frame: stop.set())
    specs = load_specs(args.specs)
    report: dict[str, Any]
    if args.role == "robots":
        fleet = StandInFleet(specs, RclpyTurtleBot)
        try:
            fleet.start()
            spin([(r.node, r.context) for r in fleet.robots.values()], stop)
        finally:
            fleet.close()
        report = {"role": "rclpy-robots", "robots": fleet.report(), "errors": fleet.errors}
        for name, robot in fleet.robots.items():
            report["robots"][name]["cmd_vel_publishers"] = sorted(robot.cmd_vel_publishers)
    else:
        listener = CommandListener(specs)
        try:
            spin([(listener.node, listener.context)], stop)
        finally:
            listener.close()
        report = listener.report()
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report))


if __name__ == "__main__":
    main()
