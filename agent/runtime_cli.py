"""``triform agent`` (one robot's controller process) and ``triform router`` (the fleet's Zenoh router)."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from agent.cli_options import ConnectOption, FleetOption, ReportOption

EXIT_GRACE_S = 5.0
"""A process asked to stop that is still running this long after prints every thread's stack and exits (code 1)."""
PARENT_ENV = "TRIFORM_EXIT_WITH_PARENT"
"""Set by a launcher (``simfleet.launch.processes``) to its pid: the process also stops when that parent is gone."""


def stop_on_signals() -> threading.Event:
    """An event set by SIGTERM or SIGINT, and (when ``$TRIFORM_EXIT_WITH_PARENT`` names a pid) when the parent dies.

    A launcher that is itself killed with SIGKILL cannot stop its children; this way they notice within
    half a second and end on their own instead of running on as orphans. Once asked to stop, a process that
    hangs in its shutdown (a native call that never returns) leaves its stacks in its log and exits after
    :data:`EXIT_GRACE_S`, rather than waiting for a SIGKILL that tells nobody why.
    """
    import faulthandler

    faulthandler.register(signal.SIGUSR1)  # `kill -USR1 PID` prints every thread's stack to the log
    stop = threading.Event()

    def stopping() -> None:
        if not stop.is_set():
            stop.set()
            faulthandler.dump_traceback_later(EXIT_GRACE_S, exit=True)

    def handler(signum: int, frame: object) -> None:
        stopping()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    parent = os.environ.get(PARENT_ENV, "")
    if parent.isdigit():

        def watch() -> None:
            while not stop.wait(0.5):
                if os.getppid() != int(parent):
                    stopping()
                    return

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()
    return stop


def run_agent(fleet_name: str, robot: str, connect: list[str] | None, report: Path | None) -> None:
    """Load the fleet file, cut this robot's :class:`LocalView` from it, and run until SIGTERM/SIGINT."""
    from agent.fleetfile import load_fleet
    from agent.node import AgentNode, LocalView, write_report
    from agent.transport import Transport, TransportStopped
    from agent.zconfig import node_config

    fleet = load_fleet(fleet_name)
    view = LocalView.from_fleet(fleet, robot)
    cfg = node_config(fleet.spec.zenoh, connect, source=fleet.source)
    del fleet  # the agent keeps its local view only
    stop = stop_on_signals()
    try:
        with Transport(cfg, f"agent {robot}", stop=stop) as t:
            node = AgentNode(view, t)
            node.run(stop)
            time.sleep(0.05)
            if report is not None:
                write_report(report, node.report())
    except TransportStopped:
        return


def run_router(listen: list[str], fleet_name: str | None, config: Path | None) -> None:
    """A Zenoh session in router mode until SIGTERM/SIGINT."""
    import zenoh

    from agent.zconfig import ZenohSettings, load_zenoh_file, router_config

    if config is not None:
        cfg = load_zenoh_file(config)
        if listen:
            import json

            cfg.insert_json5("listen/endpoints", json.dumps(listen))
    else:
        settings = ZenohSettings()
        source = "router"
        if fleet_name is not None:
            from agent.fleetfile import load_fleet

            fleet = load_fleet(fleet_name)
            settings, source = fleet.spec.zenoh, fleet.source
        cfg = router_config(settings, listen or None, source=source)
    stop = stop_on_signals()
    session: Any = zenoh.open(cfg)
    try:
        print(f"router {session.zid()} listening", flush=True)
        while not stop.wait(0.5):
            pass
    finally:
        session.close()


def register(app: typer.Typer) -> None:
    @app.command("agent")
    def agent(
        fleet: FleetOption,
        robot: Annotated[str, typer.Option(help="the robot this agent controls (e.g. tb3_0)")],
        connect: ConnectOption = None,
        report: ReportOption = None,
    ) -> None:
        """Run ROBOT's controller: the law at a fixed rate on its own control point and its neighbours' messages."""
        run_agent(fleet, robot, connect, report)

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
    ) -> None:
        """Run the fleet's Zenoh router (a Zenoh session in router mode): the only server a fleet needs."""
        run_router(listen or [], fleet, config)
