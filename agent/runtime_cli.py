"""``triform agent`` (one robot's controller process) and ``triform router`` (the fleet's Zenoh router)."""

from __future__ import annotations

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

if TYPE_CHECKING:
    from agent.fleetfile import Fleet
    from agent.process import NodeSpec
    from agent.transport import Transport


def run_agent(fleet_name: str, robot: str, connect: list[str] | None, report: Path | None, safety: bool = True) -> None:
    """Load the fleet file, cut this robot's :class:`LocalView` from it, and run until SIGTERM/SIGINT.

    ``safety=False`` turns the safety filter off whatever the fleet file says."""
    run_agents(fleet_name, [Hosted(robot, connect, report)], safety)


def run_agents(fleet_name: str, hosted: list[Hosted], safety: bool = True) -> None:
    """:func:`run_agent` for each robot of ``hosted`` in this one process, those connecting to the same endpoints on
    one session (:func:`agent.process.run_nodes`): an agent uses nothing of its session but keys of its own."""
    from agent.fleetfile import load_fleet
    from agent.process import run_nodes

    run_nodes(agent_specs(load_fleet(fleet_name), hosted, safety))


def agent_specs(
    fleet: Fleet, hosted: list[Hosted], safety: bool = True, share: Callable[[Hosted], str] | None = None
) -> list[NodeSpec]:
    """The agents of ``hosted`` as nodes of one process: on one session per endpoints (:attr:`Hosted.endpoints`), or
    per ``share(hosted)`` (``triform robot`` puts a robot's agent on its bridge's session)."""
    from agent.node import AgentNode, LocalView
    from agent.process import NodeSpec
    from agent.zconfig import node_config

    if not safety:
        fleet = fleet.with_safety(False)

    def spec(h: Hosted) -> NodeSpec:
        view = LocalView.from_fleet(fleet, h.robot)

        def start(t: Transport) -> AgentNode:
            return AgentNode(view, t, reshape=reshaper(fleet, h.robot))

        cfg = node_config(fleet.spec.zenoh, h.connect, source=fleet.source)
        return NodeSpec(f"agent {h.robot}", cfg, start, h.report, share=h.endpoints if share is None else share(h))

    return [spec(h) for h in hosted]


def reshaper(fleet: Any, robot: str) -> Any:
    """The agent's :data:`agent.node.Reshape`: the operator's formation validated for ``fleet`` as its fleet file's
    is (:meth:`agent.fleetfile.Fleet.reshaped`), then ``robot``'s view of it (the agent keeps that view only)."""
    from agent.node import LocalView

    def cut(formation: dict[str, Any]) -> LocalView:
        return LocalView.from_fleet(fleet.reshaped(formation, "operator shape"), robot)

    return cut


def run_router(
    listen: list[str], fleet_name: str | None, config: Path | None, connect: list[str] | None = None
) -> None:
    """A Zenoh session in router mode until SIGTERM/SIGINT; with ``fleet_name``, holding the fleet's stop channel
    token (:func:`agent.keys.stop_channel`) and its shape latch; ``connect``: other routers to link to."""
    import zenoh

    from agent.errors import ConfigError
    from agent.process import stop_on_signals
    from agent.zconfig import ZenohSettings, load_zenoh_file, router_config, zenoh_reason

    if config is not None:
        cfg = load_zenoh_file(config)
        if listen:
            import json

            cfg.insert_json5("listen/endpoints", json.dumps(listen))
        if connect:
            import json

            from agent.zconfig import check_endpoint

            try:
                cfg.insert_json5("connect/endpoints", json.dumps([check_endpoint(e) for e in connect]))
            except ValueError as exc:
                raise ConfigError("router", [f"connect: {exc}"]) from None
    else:
        settings = ZenohSettings()
        source = "router"
        if fleet_name is not None:
            from agent.fleetfile import ShapeLatch, load_fleet

            fleet = load_fleet(fleet_name)
            settings, source = fleet.spec.zenoh, fleet.source
        cfg = router_config(settings, listen or None, source=source, connect=connect)
    stop = stop_on_signals()
    try:
        session: Any = zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise ConfigError("router", [f"listen: cannot open the router: {zenoh_reason(exc)}"]) from None
    declared: list[Any] = []
    try:
        if fleet_name is not None:
            from agent import keys
            from agent.fleetfile import ShapeLatch, load_fleet

            fleet = load_fleet(fleet_name)
            # the stop channel's liveliness: every bridge of the fleet hears it while this router lives
            declared.append(session.liveliness().declare_token(keys.stop_channel(fleet.name)))
            latch, key = ShapeLatch(fleet), keys.shape(fleet.name)
            declared.append(session.declare_subscriber(key, lambda s: latch.on_shape(s.payload.to_bytes())))
            declared.append(session.declare_queryable(key, lambda q: [q.reply(*r) for r in latch.replies(key)]))
        print(f"router {session.zid()} listening", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        for entity in reversed(declared):
            entity.undeclare()
        session.close()


def register(app: typer.Typer) -> None:
    @app.command("agent")
    def agent(
        fleet: FleetOption,
        robot: Annotated[
            list[str],
            typer.Option(help="the robot this agent controls (e.g. tb3_0); repeated, one process hosts several"),
        ],
        connect: ConnectOption = None,
        robot_router: RobotRouterOption = None,
        report: ReportOption = None,
        report_dir: ReportDirOption = None,
        safety: SafetyOption = True,
    ) -> None:
        """Run ROBOT's controller: the law at a fixed rate on its own control point and its neighbours' messages,
        then the safety filter against every robot near. With --robot repeated, one process hosts the controllers
        of several robots, each with its own state, on one Zenoh session per router they connect to."""
        run_agents(fleet, hosted_robots("agent", robot, connect, robot_router, report, report_dir), safety)

    @app.command("router")
    def router(
        listen: Annotated[
            list[str] | None,
            typer.Option(help="endpoint to listen on (default: the fleet file's, or tcp/127.0.0.1:7447)"),
        ] = None,
        fleet: Annotated[
            str | None, typer.Option(help="take endpoints, TLS and access control from this fleet")
        ] = None,
        config: Annotated[Path | None, typer.Option(help="a Zenoh configuration file (configs/zenoh/*.json5)")] = None,
        connect: Annotated[
            list[str] | None,
            typer.Option(help="another router of the fleet to link to (repeated: a chain or a mesh of routers)"),
        ] = None,
    ) -> None:
        """Run the fleet's Zenoh router (a Zenoh session in router mode): the only server a fleet needs; with
        --connect, one of several linked routers (each machine's processes on its own)."""
        run_router(listen or [], fleet, config, connect)
