"""``triform bridge``: one robot's bridge process (its odometry to its agent, its agent's command to cmd_vel)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from agent.cli_options import (
    ConnectOption,
    FleetOption,
    Hosted,
    ReportDirOption,
    ReportOption,
    RobotRouterOption,
    SafetyOption,
    hosted_robots,
)
from agent.clock import WallClock, wall_clock
from agent.fleetfile import Fleet, FleetSpec
from agent.runner import Periodic
from agent.transport import Received, Transport

if TYPE_CHECKING:
    from agent.process import NodeSpec

StateDirOption = Annotated[
    Path | None,
    typer.Option(
        envvar="STATE_DIRECTORY",
        help="keep the operator's stop here, so a restarted bridge is still stopped (systemd's StateDirectory)",
    ),
]


class BridgeNode:
    """The bridge process: a Zenoh session, the robot link of the robot's backend, a :class:`Tb3Bridge`, a timer."""

    def __init__(
        self,
        fleet: Fleet,
        robot: str,
        transport: Transport,
        wall_ns: WallClock | None = None,
        state_dir: Path | None = None,
    ) -> None:
        """``state_dir``: where the operator's latch is kept (:func:`bridge.estop.latch_file`), so that a restarted
        bridge is still stopped; ``None`` keeps it in memory only."""
        from agent import codec, keys
        from agent.peers import fleet_bound_m, point_speed_m_s
        from bridge.errors import LinkError
        from bridge.estop import latch_file, read_latch
        from bridge.link import fleet_link_settings, open_link
        from bridge.tb3 import BridgeSettings, Placement, Tb3Bridge

        self.wall_ns = wall = wall_clock(robot) if wall_ns is None else wall_ns
        entry = fleet.robot(robot)
        v_max, w_max = fleet.limits(robot)
        s = fleet.spec
        self.fleet, self.robot, self.t = fleet.name, robot, transport
        self.backend = entry.backend
        self.rate_hz, self.status_hz = s.rates.bridge_hz, s.rates.status_hz
        self._codec = codec
        link_settings = fleet_link_settings(fleet, robot, transport.session, wall_ns=wall)
        self.link_pose = link_settings.pose
        self.link = open_link(entry.backend, link_settings)
        pose_pub = transport.publisher(keys.pose(fleet.name, robot))
        self._status_pub = transport.publisher(keys.bridge_status(fleet.name, robot))
        self.latch_path = None if state_dir is None else latch_file(state_dir, fleet.name, robot)
        latched, operator_seq = read_latch(self.latch_path)
        self.core = Tb3Bridge(
            BridgeSettings(
                fleet=fleet.name,
                robot=robot,
                frame=s.frame,
                placement=Placement(*entry.start),
                L=s.control.L,
                v_max=v_max,
                w_max=w_max,
                command_timeout_s=s.timeouts.command_s,
                odom_timeout_s=s.timeouts.odom_s,
                loop_timeout_s=loop_timeout_s(s),
                bound_m=fleet_bound_m(fleet),
                point_speed_m_s=point_speed_m_s(entry.model, s.control.L),
                odom_hz=s.rates.odom_hz,
                command_hz=max(s.rates.odom_hz, s.rates.agent_hz),
                pose_timeout_s=None if self.link_pose is None else self.link_pose.timeout_s,
            ),
            self.link,
            pose_pub.put,
            wall,
            time.monotonic_ns,
            latched=latched,
            operator_seq=operator_seq,
            stop_channel=s.ops.stop_channel,
        )
        self._status_lock = threading.Lock()
        transport.subscribe(keys.operator_command(fleet.name), self._on_operator)
        transport.watch_liveliness(keys.stop_channel(fleet.name), lambda key, heard: self.core.on_stop_channel(heard))
        transport.subscribe(keys.command(fleet.name, robot), self._on_command, handoff=True)  # from an agent beside it
        self.link.set_odometry_handler(self.core.on_odometry)
        if self.link_pose is not None:
            set_pose_handler = getattr(self.link, "set_pose_handler", None)
            if set_pose_handler is None:
                self.link.close()
                raise LinkError(f"{robot}: the {entry.backend} backend cannot take a pose source")
            set_pose_handler(self.core.on_pose)
        transport.token(keys.bridge_alive(fleet.name, robot))
        self.loop = Periodic(self.rate_hz)
        self.started = time.monotonic()

    def _on_command(self, rx: Received) -> None:
        self.core.on_command(rx.payload, rx.received_ns)

    def _on_operator(self, rx: Received) -> None:
        """A stop or resume: zero at once (in the core), the latch kept on disk, then the status acknowledging it."""
        from bridge.estop import write_latch

        if self.core.on_operator(rx.payload) and self.latch_path is not None:
            write_latch(self.latch_path, *self.core.latched)
        self._publish_status()

    def _publish_status(self) -> None:
        with self._status_lock:
            published = sum(self.t.published().values()) + 1
            self._status_pub.put(self._codec.encode(self.core.status(published)))

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """The watchdog at ``bridge_hz`` and status at ``status_hz`` until ``stop``; zero velocity on the way out."""
        status_every = max(1, round(self.rate_hz / self.status_hz))

        def tick(n: int) -> None:
            self.core.tick()
            if n % status_every == 0:
                self._publish_status()

        self.loop.run(tick, stop, duration_s)
        self.core.stop()
        self.link.set_odometry_handler(None)

    def close(self) -> None:
        """Close the robot link (after the report, which reads the link's counters)."""
        self.link.close()

    def report(self) -> dict[str, Any]:
        from agent.defaults import NS
        from agent.process import cpu_seconds
        from bridge.tb3 import LatencySample

        c, cmd, odo, cmd_offset, odo_offset = self.core.snapshot()
        p50, p99 = self.core.latency_quantiles(recent=False)
        samples = self.core.latency_samples()
        published = self.t.published()
        link = self.link.stats.snapshot()
        from bridge.link import zenoh_published

        published.update(zenoh_published(self.backend, self.robot, link["cmd_sent"]))
        return {
            "role": "bridge",
            "robot": self.robot,
            "session": self.t.zid,
            "published": published,
            "received": self.t.received(),
            "link": link,
            "cmd_vel_refusal": self.link.stats.cmd_vel_refusal,
            "counters": {
                "odom_received": c.odom_received,
                "commands_received": cmd.accepted,
                "commands_malformed": c.commands_malformed,
                "commands_out_of_order": cmd.out_of_order,
                "cmd_sent": c.cmd_sent,
                "zero_sent": c.zero_sent,
                "poses_sent": c.poses_sent,
                "operator_commands": c.operator_commands,
                "operator_malformed": c.operator_malformed,
                "commands_held": c.commands_held,
                "poses_applied": c.poses_applied,
                "callback_errors": self.t.callback_errors,
            },
            "commands": {**vars(cmd), "offset_s": cmd_offset},
            "odometry": {**vars(odo), "offset_s": odo_offset},
            "latency_s": {
                "p50": p50,
                "p99": p99,
                "n": c.latencies_measured,
                "samples": [x.total_s for x in samples],
                "at_s": [x.odom_rx_ns / NS for x in samples],
            },
            "latency_ns": {f: [getattr(x, f) for x in samples] for f in LatencySample.__dataclass_fields__},
            "loop": self.loop.stats.as_dict(),
            "cpu_s": cpu_seconds(),
            "wall_s": time.monotonic() - self.started,
        }


def loop_timeout_s(s: FleetSpec) -> float | None:
    """``timeouts.loop_s``, plus an agent period where the agent computes on a timer (its command answers the
    odometry of up to a period before, by design)."""
    loop = s.timeouts.loop_s
    if loop is None or s.rates.agent_mode == "arrival":
        return loop
    return loop + 1.0 / s.rates.agent_hz


def run_bridge(
    fleet_name: str, robot: str, connect: list[str] | None, report: Path | None, state_dir: Path | None = None
) -> None:
    """Load the fleet file and drive ``robot`` until SIGTERM/SIGINT (see :func:`agent.process.run_node`)."""
    run_bridges(fleet_name, [Hosted(robot, connect, report)], state_dir)


def run_bridges(fleet_name: str, hosted: list[Hosted], state_dir: Path | None = None) -> None:
    """:func:`run_bridge` for each robot of ``hosted`` in this one process (:func:`agent.process.run_nodes`): the
    robots that connect to the same endpoints on one session where their link allows it
    (:func:`bridge.link.shares_session`), the others on a session each."""
    from agent.fleetfile import load_fleet
    from agent.process import run_nodes

    run_nodes(bridge_specs(load_fleet(fleet_name), hosted, state_dir))


def bridge_specs(
    fleet: Fleet, hosted: list[Hosted], state_dir: Path | None = None, share: Callable[[Hosted], str] | None = None
) -> list[NodeSpec]:
    """The bridges of ``hosted`` as nodes of one process, sessions shared as :func:`run_bridges` says (or per
    ``share(hosted)``)."""
    from agent.process import NodeSpec
    from agent.zconfig import node_config
    from bridge.link import shares_session

    def spec(h: Hosted) -> NodeSpec:
        fleet.robot(h.robot)

        def start(t: Transport) -> BridgeNode:
            return BridgeNode(fleet, h.robot, t, state_dir=state_dir)

        cfg = node_config(fleet.spec.zenoh, h.connect, source=fleet.source)
        if share is not None:
            key: str | None = share(h)
        else:
            key = h.endpoints if shares_session(fleet.robot(h.robot).backend) else None
        return NodeSpec(f"bridge {h.robot}", cfg, start, h.report, share=key)

    return [spec(h) for h in hosted]


def robot_session(fleet: Fleet, h: Hosted) -> str:
    """The session a robot's agent and bridge share in ``triform robot``: one per endpoints where the bridge's link
    allows several robots on a session (:func:`bridge.link.shares_session`), else one for this robot alone."""
    from bridge.link import shares_session

    return h.endpoints if shares_session(fleet.robot(h.robot).backend) else f"{h.endpoints} ({h.robot})"


def run_robots(
    fleet_name: str,
    robots: list[str],
    connect: list[str] | None,
    robot_router: list[str] | None,
    report_dir: Path | None,
    state_dir: Path | None = None,
    safety: bool = True,
) -> None:
    """Each robot's agent and bridge in this one process, on one Zenoh session: its control point and its command
    go from one to the other inside the session, not through a router and back (``docs/runtime.md``). Reports:
    ``report_dir/agent-ROBOT.json`` and ``report_dir/bridge-ROBOT.json``."""
    from agent.fleetfile import load_fleet
    from agent.process import run_nodes
    from agent.runtime_cli import agent_specs

    agents = hosted_robots("robot", robots, connect, robot_router, None, report_dir)
    fleet = load_fleet(fleet_name)

    def in_dir(role: str, h: Hosted) -> Hosted:
        return Hosted(h.robot, h.connect, None if report_dir is None else report_dir / f"{role}-{h.robot}.json")

    def share(h: Hosted) -> str:
        return robot_session(fleet, h)

    specs = bridge_specs(fleet, [in_dir("bridge", h) for h in agents], state_dir, share)
    specs += agent_specs(fleet, [in_dir("agent", h) for h in agents], safety, share)
    run_nodes(specs)


def register(app: typer.Typer) -> None:
    from bridge import guard

    guard.register(app)

    @app.command("bridge")
    def bridge(
        fleet: FleetOption,
        robot: Annotated[
            list[str],
            typer.Option(help="the robot this bridge drives (e.g. tb3_0); repeated, one process hosts several"),
        ],
        connect: ConnectOption = None,
        robot_router: RobotRouterOption = None,
        report: ReportOption = None,
        report_dir: ReportDirOption = None,
        state_dir: StateDirOption = None,
    ) -> None:
        """Drive ROBOT: its odometry to its agent's control point, its agent's command to cmd_vel, with a watchdog;
        zero while the operator's stop holds. With --robot repeated, one process hosts the bridges of several
        robots, on one Zenoh session per router where their link allows it."""
        run_bridges(fleet, hosted_robots("bridge", robot, connect, robot_router, report, report_dir), state_dir)

    @app.command("robot")
    def robot_cmd(
        fleet: FleetOption,
        robot: Annotated[
            list[str],
            typer.Option(help="the robot whose agent and bridge this process runs (e.g. tb3_0); repeated for several"),
        ],
        connect: ConnectOption = None,
        robot_router: RobotRouterOption = None,
        report_dir: ReportDirOption = None,
        state_dir: StateDirOption = None,
        safety: SafetyOption = True,
    ) -> None:
        """Run ROBOT's agent and bridge in one process, on one Zenoh session: the control point and the command
        pass between the two inside the process instead of through the router, which takes about half a
        millisecond off every command (docs/runtime.md). The agent and the bridge are the same as `triform agent`
        and `triform bridge` run; a guard (`triform guard`) beside this process holds the robot at zero if it
        dies."""
        run_robots(fleet, robot, connect, robot_router, report_dir, state_dir, safety)
