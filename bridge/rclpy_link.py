"""The ``rclpy`` backend: the bridge as a real ROS 2 node, through whatever rclpy and RMW the host's ROS 2 has.

The link is one rclpy node, ``triform_bridge`` (``options.node_name`` overrides it; the guard's is
``triform_guard``) in the robot's namespace (:func:`bridge.rosnames.ros_namespace`), in a ROS 2 context of its own
in the robot's domain (:func:`bridge.rosnames.ros_domain`). So it is in the robot's ROS graph like any other node
(``ros2 node list`` shows ``/tb3_0/triform_bridge``), and it speaks whatever RMW the environment selects
(``RMW_IMPLEMENTATION``: Fast DDS, Cyclone DDS, rmw_zenoh), with none of the wire details the other backends
carry themselves. It subscribes ``<ns>/odom`` (nav_msgs/Odometry) and publishes ``<ns>/cmd_vel`` with
turtlebot3_node's QoS (keep last 10, reliable, volatile). Both go as serialized CDR: odometry is decoded by
:mod:`agent.codec` (so a sample that does not decode is counted, never raised) and commands encoded by it, as on
the Zenoh backends. rclpy cannot set a sample's source timestamp: a command's stamp is in its TwistStamped header
(:func:`bridge.linkbase.command_stamp`), its source timestamp is the RMW's clock at the publish.

The robot's own cmd_vel type is learnt from the node's graph: every :data:`GRAPH_PERIOD_S` the link reads the
subscriptions of ``<ns>/cmd_vel`` (``Node.get_subscriptions_info_by_topic``: every node's, on every RMW) and
judges their types as the ``dds`` backend does (:meth:`bridge.linkbase.LinkBase._judge_cmd_vel`: a mismatch
refuses to drive, ``cmd_vel: auto`` publishes in the type discovered, creating that publisher then).

Callbacks run on a thread of the link's own, a ``SingleThreadedExecutor`` on the link's context. The context is
initialised without rclpy's signal handlers: the bridge process handles SIGTERM itself and must still send its
last zero through the link after the signal. Closing stops the thread, destroys the node and shuts the context
down.

rclpy is not on PyPI under one name (each distro's wheels have their own, see ``docs/interop.md``) and is not a
dependency of triform: the process that opens this link must run in a ROS 2 Python environment (a sourced
``/opt/ros/<distro>/setup.bash``, or a venv with the rclpy wheels). Without rclpy :func:`open_link` raises a
:class:`~bridge.errors.LinkError` saying so, and the module itself still imports.
"""

from __future__ import annotations

import importlib
import logging
import threading
import time
from collections.abc import Callable
from types import ModuleType
from typing import Any

from bridge.errors import LinkError
from bridge.link import CmdVelType, LinkSettings
from bridge.linkbase import LinkBase, OutgoingCommand, cmd_vel_verdict
from bridge.rosnames import dds_type_name, fully_qualified, ros_domain, ros_namespace

log = logging.getLogger(__name__)

NODE_NAME = "triform_bridge"
QOS_DEPTH = 10
"""turtlebot3_node's ``rclcpp::QoS(rclcpp::KeepLast(10))`` on ``cmd_vel`` and ``odom`` (reliable, volatile)."""
GRAPH_PERIOD_S = 0.1
"""How often (s) the link reads the robot's cmd_vel subscriptions from its graph."""
_SPIN_S = 0.05

INSTALL_HINT = (
    "the rclpy backend needs ROS 2's rclpy: run the bridge in the robot's ROS 2 environment "
    "(source /opt/ros/<distro>/setup.bash) or install the rclpy wheels "
    "(pip install 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-geometry-msgs ros-jazzy-nav-msgs; see docs/interop.md)"
)


def require_rclpy() -> ModuleType:
    """The ``rclpy`` module, or :class:`LinkError` saying how to get it."""
    try:
        return importlib.import_module("rclpy")
    except ImportError:
        raise LinkError(INSTALL_HINT) from None


def tb3_qos() -> Any:
    """turtlebot3_node's QoS: keep last 10, reliable, volatile."""
    qos = importlib.import_module("rclpy.qos")
    return qos.QoSProfile(
        depth=QOS_DEPTH,
        history=qos.HistoryPolicy.KEEP_LAST,
        reliability=qos.ReliabilityPolicy.RELIABLE,
        durability=qos.DurabilityPolicy.VOLATILE,
    )


def reader_type(ros_type: str) -> str:
    """The DDS type name of a graph endpoint's ``pkg/msg/Name`` (as is when it has another form)."""
    try:
        return dds_type_name(ros_type)
    except ValueError:
        return ros_type


class RclpyLink(LinkBase):
    """A :class:`~bridge.link.RobotLink` that is an rclpy node (see the module docstring)."""

    backend = "rclpy"

    def __init__(self, settings: LinkSettings) -> None:
        self._context: Any = None
        self._node: Any = None
        self._executor: Any = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._publishers: dict[str, Any] = {}
        self._sending: CmdVelType | None = None
        self._next_graph = 0.0
        super().__init__(settings)

    def _open(self) -> None:
        rclpy = require_rclpy()
        settings = self._settings
        try:
            domain = ros_domain(settings.ros_domain_id, settings.options)
            self.namespace = ros_namespace(settings.robot, settings.options)
        except ValueError as exc:
            raise LinkError(f"{settings.robot}: {exc}") from None
        self.node_name = str(settings.options.get("node_name", NODE_NAME))
        self.cmd_topic = fully_qualified(self.namespace, "cmd_vel")
        self.odom_topic = fully_qualified(self.namespace, "odom")
        signals = importlib.import_module("rclpy.signals")
        executors = importlib.import_module("rclpy.executors")
        self._msgs = {
            "Twist": importlib.import_module("geometry_msgs.msg").Twist,
            "TwistStamped": importlib.import_module("geometry_msgs.msg").TwistStamped,
        }
        odometry = importlib.import_module("nav_msgs.msg").Odometry
        self._context = rclpy.Context()
        rclpy.init(args=[], context=self._context, domain_id=domain,
                   signal_handler_options=signals.SignalHandlerOptions.NO)  # fmt: skip
        self._node = rclpy.create_node(self.node_name, namespace=self.namespace or None, context=self._context)
        self._qos = tb3_qos()
        if settings.cmd_vel_auto:
            self._refuse(cmd_vel_verdict(set(), settings.cmd_vel_type, True)[1], mismatch=False)
        else:
            self._sending = settings.cmd_vel_type
            self._publisher_for(settings.cmd_vel_type)
        self._node.create_subscription(odometry, self.odom_topic, self._on_odom, self._qos, raw=True)
        self._executor = executors.SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, name=f"rclpy-{settings.robot}", daemon=True)
        self._thread.start()

    def _subscribe_topic(self, topic: str, ros_type: str, deliver: Callable[[bytes, int], None]) -> None:
        """A raw subscription of ``topic`` (``pkg/msg/Name``, imported from the ROS 2 installation) in the ROS QoS;
        each sample's CDR goes to ``deliver`` from the executor's thread."""
        pkg, _, name = ros_type.split("/")
        try:
            kind = getattr(importlib.import_module(f"{pkg}.msg"), name)
        except (ImportError, AttributeError):
            raise LinkError(f"{self.robot}: this ROS 2 installation has no {ros_type} (for {topic})") from None

        def on_sample(raw: bytes) -> None:
            deliver(bytes(raw), time.monotonic_ns())

        self._node.create_subscription(kind, topic, on_sample, self._qos, raw=True)

    def _publisher_for(self, kind: CmdVelType) -> Any:
        """The ``cmd_vel`` publisher of ``kind``, created on first use (under :attr:`_lock` once the link is open)."""
        pub = self._publishers.get(kind)
        if pub is None:
            pub = self._publishers[kind] = self._node.create_publisher(self._msgs[kind], self.cmd_topic, self._qos)
        return pub

    @property
    def sending(self) -> CmdVelType | None:
        """The cmd_vel type commands go out in now (``None``: none, with ``cmd_vel_auto`` before discovery)."""
        return self._sending

    def _publish(self, cmd: OutgoingCommand) -> None:
        from agent import codec

        kind = self._sending
        pub = None if kind is None else self._publishers.get(kind)
        if kind is None or pub is None:
            return
        pub.publish(codec.encode_cmd_vel(kind, cmd.linear_x, cmd.angular_z, cmd.stamp_ns, cmd.frame_id))

    def matched_subscribers(self) -> int:
        """How many subscriptions the ``cmd_vel`` publisher of the type being sent reaches now."""
        kind = self._sending
        pub = None if kind is None else self._publishers.get(kind)
        return 0 if pub is None else int(pub.get_subscription_count())

    def matched_publishers(self) -> int:
        """How many publishers of ``odom`` the node sees in its graph now."""
        return int(self._node.count_publishers(self.odom_topic))

    def _on_odom(self, raw: bytes) -> None:
        self._deliver_cdr(raw, time.monotonic_ns())

    def _watch_graph(self) -> None:
        """Read the robot's cmd_vel subscriptions from the graph and judge their types (on the spin thread)."""
        seen = {
            bytes(info.endpoint_gid).hex(): reader_type(str(info.topic_type))
            for info in self._node.get_subscriptions_info_by_topic(self.cmd_topic)
        }
        with self._lock:
            if self._closed:
                return
            changed = False
            for key in set(self._cmd_vel_readers) - set(seen):
                changed |= self._cmd_vel_reader(key, None)
            for key, type_name in seen.items():
                changed |= self._cmd_vel_reader(key, type_name)
            if not changed:
                return
            kind = self._judge_cmd_vel()
            if kind is not None:
                self._publisher_for(kind)
                if kind != self._sending:
                    log.info("%s: sending cmd_vel as %s (the robot's subscription)", self.robot, kind)
            self._sending = kind if kind is not None or self._settings.cmd_vel_auto else self._sending

    def _spin(self) -> None:
        rclpy = importlib.import_module("rclpy")
        while not self._stopping.is_set() and rclpy.ok(context=self._context):
            try:
                self._executor.spin_once(timeout_sec=_SPIN_S)
                now = time.monotonic()
                if now >= self._next_graph:
                    self._next_graph = now + GRAPH_PERIOD_S
                    self._watch_graph()
            except Exception:
                if self._stopping.is_set():
                    return
                log.warning("%s: rclpy callback failed", self.robot, exc_info=True)

    def _release(self) -> None:
        """Stop the spin thread, then destroy the node and shut the context down."""
        self._stopping.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        steps: list[tuple[Any, str, dict[str, Any]]] = [
            (self._executor, "shutdown", {"timeout_sec": 1.0}),
            (self._node, "destroy_node", {}),
            (self._context, "try_shutdown", {}),
        ]
        for entity, method, kwargs in steps:
            if entity is None:  # a half-open link
                continue
            try:
                getattr(entity, method)(**kwargs)
            except Exception:  # release the rest regardless
                log.debug("%s: %s failed while closing the rclpy link", self.robot, method, exc_info=True)
        self._publishers.clear()

    def graph_name(self) -> str:
        """The node's fully qualified name in the robot's graph (``/tb3_0/triform_bridge``)."""
        return fully_qualified(self.namespace, self.node_name)


def open_link(settings: LinkSettings) -> RclpyLink:
    """The ``rclpy`` backend's factory (see :data:`bridge.link.BACKEND_MODULES`)."""
    return RclpyLink(settings)
