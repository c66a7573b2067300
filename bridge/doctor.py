"""``triform doctor``: does each robot of a fleet answer, and if not, why -- in plain words.

For every robot the doctor listens for a few seconds through the robot's own backend (the same link a bridge
uses, but it never sends a command) and through the fleet's router, then reports:

- **odometry**: how many samples arrived and at what rate (turtlebot3_node publishes about 20 Hz), and how many
  were in other frames than the robot's ``odom``/``base_footprint``;
- **pose source**: where the robot's position comes from (the fleet file's ``pose``: odometry, or AMCL's or a
  motion capture system's topic) and, for a map source, how many poses arrived in its frame, and how many not;
- **clock skew**: the robot's header stamps against this machine's clock (the median of arrival minus stamp,
  so it includes the network latency, a few ms on a LAN);
- **bridge**: whether a ``triform bridge`` for the robot holds its liveliness token on the router, and what
  its last status says (driving, no odometry, no command from its agent); likewise the agent;
- **clocks and refusals**: the clock offsets the robot's agent and bridge have measured (of its bridge and
  each neighbour; of its agent and its odometry) and the messages they refused (stamped outside the window
  of the measured offset, out of range, moving faster than a robot can, over the rate limit);
- **the ROS side**: who subscribes ``cmd_vel`` and publishes ``odom``, seen through DDS discovery (``dds``) or
  the rmw_zenoh graph (``rmw_zenoh``), so a Twist/TwistStamped mismatch or a wrong namespace or domain shows.

Nothing here moves a robot: links are opened without ever calling ``send_velocity``.
"""

from __future__ import annotations

import contextlib
import math
import socket
import statistics
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from agent import codec, keys
from agent.codec import BRIDGE_STATES, AgentStatus, BridgeStatus
from agent.defaults import ODOM_HZ
from agent.errors import CodecError
from agent.fleetfile import Fleet, RobotEntry
from bridge.errors import LinkError
from bridge.link import OdometrySample, RobotLink, fleet_link_settings, open_link
from bridge.rosnames import dds_type_name, fully_qualified, ros_domain, ros_namespace

EXPECTED_ODOM_HZ = ODOM_HZ
MIN_ODOM_HZ = 10.0
MAX_SKEW_S = 0.5
DOCTOR_NODE = "triform_doctor"


@dataclass
class RobotReport:
    """What the doctor found for one robot; ``problems`` in plain words (empty: all is well)."""

    robot: str
    backend: str
    odom_samples: int = 0
    odom_rate_hz: float | None = None
    clock_skew_s: float | None = None
    bridge_alive: bool = False
    agent_alive: bool = False
    bridge_state: str | None = None
    offsets_s: dict[str, float] = field(default_factory=dict)
    """Clock offsets (s) measured by the robot's agent and bridge, by who measured what (``agent: tb3_1``)."""
    refused: dict[str, int] = field(default_factory=dict)
    """Messages the robot's agent and bridge refused, by kind (non-zero kinds only)."""
    pose_source: str = "odometry"
    """``odometry``, or the map source with its topic and frame (``amcl /tb3_0/amcl_pose (map)``)."""
    pose_samples: int | None = None
    """Poses that arrived in the source's frame (``None``: odometry is the source)."""
    ros_side: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass
class _Odometry:
    samples: list[tuple[int, int]] = field(default_factory=list)  # (arrival wall ns, header stamp ns)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, o: OdometrySample) -> None:
        # OdometrySample.received_ns is monotonic: map it onto the wall clock measured alongside
        wall = time.time_ns() - (time.monotonic_ns() - o.received_ns)
        with self.lock:
            self.samples.append((wall, o.stamp_ns))


def router_reachable(endpoint: str, timeout_s: float = 2.0) -> str | None:
    """``None`` if something accepts TCP connections at ``endpoint`` (``tcp/`` or ``tls/host:port``), else why not."""
    try:
        _, address = endpoint.split("/", 1)
        host, port = address.rsplit(":", 1)
        host = host.strip("[]")
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            return None
    except ValueError:
        return f"{endpoint} is not an endpoint like tcp/host:7447"
    except OSError as exc:
        return f"nothing answers at {endpoint} ({exc.strerror or exc})"


def odometry_findings(report: RobotReport, samples: list[tuple[int, int]], duration_s: float) -> None:
    """Fill ``report``'s odometry count, rate and skew from ``samples``, and say what is wrong with them."""
    report.odom_samples = len(samples)
    if not samples:
        report.problems.append(f"no odometry arrived in {duration_s:g} s")
        return
    if len(samples) >= 2:
        span = (samples[-1][0] - samples[0][0]) / 1e9
        report.odom_rate_hz = (len(samples) - 1) / span if span > 0 else None
    skews = [(wall - stamp) / 1e9 for wall, stamp in samples]
    skew = statistics.median(skews)
    report.clock_skew_s = skew
    rate = report.odom_rate_hz
    if rate is not None and rate < MIN_ODOM_HZ:
        report.problems.append(
            f"odometry arrives at {rate:.1f} Hz, turtlebot3_node publishes about {EXPECTED_ODOM_HZ:g} Hz: "
            "a weak Wi-Fi link or an overloaded robot computer"
        )
    if abs(skew) > MAX_SKEW_S:
        side = "behind" if skew > 0 else "ahead of"
        report.problems.append(
            f"the robot's clock is {abs(skew):.2f} s {side} this machine's: run NTP (chrony) on the robot and here "
            "(TwistStamped stamps and recorded bags would be off; the watchdogs use arrival times and still work)"
        )


def _ros_findings_dds(report: RobotReport, link: Any, entry: RobotEntry, want: str) -> None:
    readers, writers = link.discovered(timeout_s=1.0)
    domain, cmd = link.domain_id, link.cmd_topic
    report.ros_side += [f"{cmd} subscribed as {r.type_name}" for r in readers]
    report.ros_side += [f"{link.odom_topic} published as {w.type_name}" for w in writers]
    if not readers:
        report.problems.append(
            f"no DDS node subscribes {cmd} in domain {domain}: is turtlebot3_node running with namespace "
            f"{link.namespace or '(none)'} and ROS_DOMAIN_ID={domain}, on the same network as this machine?"
        )
    elif entry.cmd_vel == "auto":
        problem = link.stats.cmd_vel_refusal
        if problem is not None:
            report.problems.append(f"{report.robot} has cmd_vel: auto, but {problem}")
        else:
            report.notes.append(f"cmd_vel: auto, the robot subscribes cmd_vel as {link.sending}")
    elif all(r.type_name != want for r in readers):
        theirs = readers[0].type_name.split("::")[-1].rstrip("_")
        report.problems.append(
            f"the robot subscribes cmd_vel as {theirs} but the fleet file says {entry.cmd_vel}: set "
            f"cmd_vel: {theirs} for {report.robot} ({'Jazzy or later' if theirs == 'TwistStamped' else 'Humble'})"
        )
    if not writers:
        report.problems.append(f"no DDS node publishes {link.odom_topic} in domain {domain}")
    elif report.odom_samples == 0:
        report.problems.append(
            f"a node publishes {link.odom_topic} but sends nothing: is turtlebot3_node talking to its OpenCR board "
            "(powered, USB connected)?"
        )


def _ros_findings_rmw_zenoh(report: RobotReport, session: Any, entry: RobotEntry, want: str) -> None:
    from bridge.rmw_zenoh import graph

    domain = ros_domain(entry.ros_domain_id, entry.options)
    ns = ros_namespace(entry.name, entry.options)
    cmd, odom = fully_qualified(ns, "cmd_vel"), fully_qualified(ns, "odom")
    entities = [e for e in graph(session, domain) if e.node_name != DOCTOR_NODE]
    subs = [e for e in entities if e.kind == "MS" and e.topic == cmd]
    pubs = [e for e in entities if e.kind == "MP" and e.topic == odom]
    report.ros_side += [f"{cmd} subscribed by {e.namespace.rstrip('/')}/{e.node_name} as {e.type_name}" for e in subs]
    report.ros_side += [f"{odom} published by {e.namespace.rstrip('/')}/{e.node_name}" for e in pubs]
    if not entities:
        report.problems.append(
            f"no rmw_zenoh entity of ROS domain {domain} is reachable: is the robot's Zenoh router (rmw_zenohd) "
            "connected to the fleet's router, and ROS_DOMAIN_ID the same?"
        )
        return
    if not subs:
        report.problems.append(f"nothing subscribes {cmd} in domain {domain}: is turtlebot3_node in namespace /{ns}?")
    elif all(e.type_name != want for e in subs):
        theirs = (subs[0].type_name or "?").split("::")[-1].rstrip("_")
        report.problems.append(
            f"the robot subscribes cmd_vel as {theirs} but the fleet file says {entry.cmd_vel}: set cmd_vel: {theirs}"
        )
    if not pubs:
        report.problems.append(f"nothing publishes {odom} in domain {domain}")


def _fleet_findings(report: RobotReport, alive: set[str], status: dict[str, Any], fleet: Fleet) -> None:
    r = report.robot
    report.bridge_alive = keys.bridge_alive(fleet.name, r) in alive
    report.agent_alive = keys.agent_alive(fleet.name, r) in alive
    bs: BridgeStatus | None = status.get(f"bridge {r}")
    if bs is not None:
        report.bridge_state = BRIDGE_STATES[bs.state] if 0 <= bs.state < len(BRIDGE_STATES) else str(bs.state)
    if not report.bridge_alive:
        report.problems.append(
            f"no triform bridge for {r} is connected to the router: start `triform bridge --fleet FLEET --robot {r}` "
            f"(systemd: triform-bridge@{r}, or triform-robot@{r} for its agent and bridge together)"
        )
    elif report.bridge_state == "odom_stale":
        report.problems.append(f"the bridge of {r} runs but gets no odometry: it keeps the robot stopped")
    elif report.bridge_state == "agent_stale":
        report.notes.append(f"the bridge of {r} gets no fresh command from its agent: it keeps the robot stopped")
    elif report.bridge_state == "stopped":
        report.notes.append(f"{r} is stopped by the operator (`triform fleet stop`) until `triform fleet resume`")
    elif report.bridge_state == "cmd_vel_refused":
        report.problems.append(
            f"the bridge of {r} refuses to drive: the robot's cmd_vel subscription has another type than the fleet "
            f"file's cmd_vel ({fleet.robot(r).cmd_vel}); nothing is sent to it (see its log)"
        )
    elif report.bridge_state == "no_stop_channel":
        report.problems.append(
            f"the bridge of {r} does not hear the stop channel (held by `triform router --fleet FLEET`): "
            "it keeps the robot stopped"
        )
    if not report.agent_alive:
        report.notes.append(f"no agent for {r} is running (`triform agent --fleet FLEET --robot {r}`)")
    status_findings(report, status.get(f"agent {r}"), bs)


def status_findings(report: RobotReport, agent: AgentStatus | None, bridge: BridgeStatus | None) -> None:
    """The clock offsets and refusals the robot's agent and bridge report, and what they suggest."""
    if agent is not None:
        for peer, off in zip(agent.offset_peers, agent.offset_s, strict=True):
            report.offsets_s[f"agent: {'its bridge' if peer == report.robot else peer}"] = off
        kinds = {
            "stamped ahead of the window": agent.stamp_refused,
            "late": agent.late,
            "out of bounds": agent.out_of_bounds,
            "implausible motion": agent.implausible_motion,
            "over the rate limit": agent.rate_limited,
            "out of order": agent.out_of_order,
            "malformed": agent.malformed,
        }
        report.refused.update({f"agent: {k}": n for k, n in kinds.items() if n})
    if bridge is not None:
        if bridge.commands_received:
            report.offsets_s["bridge: its agent"] = bridge.agent_offset_s
        if bridge.odom_received:
            report.offsets_s["bridge: odometry"] = bridge.robot_offset_s
        kinds = {
            "commands stamped ahead of the window": bridge.commands_stamp_refused,
            "commands out of range or too fast": bridge.commands_implausible,
            "commands out of order": bridge.commands_out_of_order,
            "odometry stamped ahead of the window": bridge.odom_stamp_refused,
            "late": bridge.late,
            "odometry implausible": bridge.odom_implausible,
            "odometry and poses in a wrong frame": bridge.frames_refused,
        }
        report.refused.update({f"bridge: {k}": n for k, n in kinds.items() if n})
    if report.offsets_s:
        report.notes.append(
            "clock offsets measured (this side minus the sender's stamps, delivery included): "
            + ", ".join(f"{k} {v:+.3f} s" for k, v in report.offsets_s.items())
        )
    far = [k for k, v in report.offsets_s.items() if abs(v) > MAX_SKEW_S]
    if far:
        report.notes.append(
            f"clocks more than {MAX_SKEW_S:g} s apart ({', '.join(far)}): the runtime measures and allows for it, "
            "but run NTP (chrony) on every robot so that recorded stamps agree"
        )
    if report.refused:
        report.notes.append(
            "refused so far: "
            + ", ".join(f"{k} {n}" for k, n in report.refused.items())
            + " (a few at start or after a restart are normal; a steady count is a fault or an intruder)"
        )


class _FleetView:
    """Liveliness tokens and the latest agent and bridge statuses seen on the router."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.alive: set[str] = set()
        self.status: dict[str, Any] = {}

    def on_alive(self, key: str, present: bool) -> None:
        with self.lock:
            (self.alive.add if present else self.alive.discard)(key)

    def on_bridge_status(self, rx: Any) -> None:
        with contextlib.suppress(CodecError):
            msg = codec.decode(rx.payload, BridgeStatus)
            with self.lock:
                self.status[f"bridge {msg.robot}"] = msg

    def on_agent_status(self, rx: Any) -> None:
        with contextlib.suppress(CodecError):
            msg = codec.decode(rx.payload, AgentStatus)
            with self.lock:
                self.status[f"agent {msg.robot}"] = msg

    def watch(self, transport: Any, fleet: Fleet) -> None:
        transport.watch_liveliness(keys.all_alive(fleet.name), self.on_alive)
        for r in fleet.robot_names:
            transport.subscribe(keys.bridge_status(fleet.name, r), self.on_bridge_status)
            transport.subscribe(keys.agent_status(fleet.name, r), self.on_agent_status)

    def snapshot(self) -> tuple[set[str], dict[str, Any]]:
        with self.lock:
            return set(self.alive), dict(self.status)


def examine(
    fleet: Fleet, transport: Any | None, duration_s: float = 3.0, robots: list[str] | None = None
) -> list[RobotReport]:
    """Listen ``duration_s`` seconds to every robot (or ``robots``) and report on each (see the module docstring).

    ``transport`` is an open :class:`agent.transport.Transport` on the fleet's router, or ``None`` when the
    router cannot be reached (then only the ``dds`` robots can be examined, and bridges are not checked).
    """
    names = robots or fleet.robot_names
    entries = [fleet.robot(n) for n in names]
    reports = {e.name: RobotReport(e.name, e.backend) for e in entries}
    links: dict[str, tuple[RobotLink, _Odometry]] = {}
    view = _FleetView()
    session = None if transport is None else transport.session
    if transport is not None:
        view.watch(transport, fleet)
    try:
        for e in entries:
            odo = _Odometry()
            settings = fleet_link_settings(fleet, e.name, session, node_name=DOCTOR_NODE)
            try:
                link = open_link(e.backend, settings)
            except LinkError as exc:
                reports[e.name].problems.append(str(exc))
                continue
            link.set_odometry_handler(odo)
            source = settings.pose
            if source is not None:
                reports[e.name].pose_source = f"{source.kind} {source.topic} ({source.frame})"
            links[e.name] = (link, odo)
        time.sleep(duration_s)
        for e in entries:
            if e.name in links:
                _link_findings(reports[e.name], e, *links[e.name], session, duration_s)
    finally:
        for link, _ in links.values():
            link.close()
    if transport is not None:
        alive, status = view.snapshot()
        for e in entries:
            _fleet_findings(reports[e.name], alive, status, fleet)
    return [reports[n] for n in names]


def _link_findings(
    rep: RobotReport, e: RobotEntry, link: RobotLink, odo: _Odometry, session: Any, duration_s: float
) -> None:
    with odo.lock:
        samples = list(odo.samples)
    odometry_findings(rep, samples, duration_s)
    stats = link.stats.snapshot()
    if link.stats.odom_malformed:
        rep.problems.append(f"{link.stats.odom_malformed} odometry samples could not be decoded")
    if stats.get("odom_wrong_frame"):
        rep.problems.append(
            f"{stats['odom_wrong_frame']} odometry samples were in other frames than odom/base_footprint "
            f"(or {e.name}/odom, {e.name}/base_footprint): dropped"
        )
    pose_findings(rep, stats, duration_s)
    want = dds_type_name(codec.CMD_VEL_TYPENAMES[e.cmd_vel_guess])
    if e.backend == "dds":
        _ros_findings_dds(rep, link, e, want)
    elif e.backend == "rmw_zenoh":
        _ros_findings_rmw_zenoh(rep, session, e, want)
    elif e.backend == "rclpy":
        if not samples:
            rep.problems.append(
                f"no odometry on /{e.name}/odom in the ROS 2 graph: is the robot's ROS 2 up, in ROS domain "
                f"{e.ros_domain_id} (or ROS_DOMAIN_ID) and the same RMW_IMPLEMENTATION as this host?"
            )
    elif not samples:
        rep.problems.append(
            f"nothing arrives on the Zenoh key {keys.odom(e.name)}: is zenoh-bridge-ros2dds running on the robot and "
            f"connected to this router, with the robot's topics under /{e.name}?"
        )
    if e.backend in ("ros2dds", "rclpy") and link.stats.cmd_vel_refusal is not None:
        rep.problems.append(f"{link.stats.cmd_vel_refusal}: its bridge refuses to drive it")


def pose_findings(rep: RobotReport, stats: dict[str, int], duration_s: float) -> None:
    """For a map-frame pose source: how many poses arrived in its frame, and what is wrong with them."""
    if rep.pose_source == "odometry":
        return
    rep.pose_samples = stats.get("pose_received", 0)
    wrong, bad = stats.get("pose_wrong_frame", 0), stats.get("pose_malformed", 0)
    if wrong:
        rep.problems.append(f"{wrong} poses of {rep.pose_source} were in another frame: dropped")
    if bad:
        rep.problems.append(f"{bad} poses of {rep.pose_source} could not be decoded")
    if not rep.pose_samples:
        rep.problems.append(
            f"no pose arrived from {rep.pose_source} in {duration_s:g} s: its bridge keeps the robot stopped"
        )


def summary_line(r: RobotReport) -> str:
    """One line per robot: the numbers, then ``ok`` or the first problem."""
    rate = "-" if r.odom_rate_hz is None else f"{r.odom_rate_hz:.1f} Hz"
    skew = "-" if r.clock_skew_s is None or math.isnan(r.clock_skew_s) else f"{r.clock_skew_s * 1e3:+.0f} ms"
    bridge = ("running" + (f" ({r.bridge_state})" if r.bridge_state else "")) if r.bridge_alive else "not running"
    state = "ok" if r.ok else "PROBLEM"
    offsets = ", ".join(f"{k} {v:+.3f} s" for k, v in r.offsets_s.items()) or "-"
    return (
        f"{r.robot} [{r.backend}]: {state}; odometry {r.odom_samples} samples at {rate}, clock skew {skew}, "
        f"bridge {bridge}; offsets {offsets}; refused {sum(r.refused.values())}; pose {r.pose_source}"
        + ("" if r.pose_samples is None else f", {r.pose_samples} poses")
    )
