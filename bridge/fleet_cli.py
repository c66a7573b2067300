"""``triform fleet stop|resume|status|shape`` and ``triform watch``: the operator's commands to a running fleet
(``fleet up`` is simfleet's).

Each takes the fleet (``--fleet``, a name or a file) and the router (``--connect``) as ``triform doctor`` does; with
the deploy's access control only the ``operator`` identity may stop or resume (``base/operator.yaml``).
"""

from __future__ import annotations

import time
from typing import Annotated, Any

import typer

from agent.cli_options import ConnectOption, FleetOption

FLEET_HELP = "Run a whole fleet as separate processes over Zenoh, and operate it."
TimeoutOption = Annotated[
    float, typer.Option(min=0.1, max=600.0, help="seconds to wait for every robot's acknowledgement")
]


def _connect(fleet_name: str, connect: list[str] | None) -> tuple[Any, Any]:
    from rich.console import Console

    from agent.fleetfile import load_fleet
    from bridge.ops_cli import open_fleet_transport

    fleet = load_fleet(fleet_name)
    transport, why = open_fleet_transport(fleet, connect, timeout_s=10.0)
    if transport is None:
        Console(stderr=True).print(f"[red]router:[/red] {why}")
        raise typer.Exit(1)
    return fleet, transport


def run_operator(fleet_name: str, connect: list[str] | None, action: int, timeout_s: float) -> bool:
    """Stop or resume every robot; print who acknowledged; ``True`` when every robot did."""
    from rich.console import Console

    from agent.codec import BRIDGE_STATES, OPS_ACTIONS
    from bridge.estop import OperatorChannel

    fleet, transport = _connect(fleet_name, connect)
    try:
        res = OperatorChannel(fleet.name, fleet.robot_names, transport).send(action, timeout_s)
    finally:
        transport.close()
    console = Console()
    verb = OPS_ACTIONS[action]
    for r in fleet.robot_names:
        st = res.acknowledged.get(r)
        if st is not None:
            console.print(f"{r}: {verb} acknowledged (bridge {BRIDGE_STATES[st.state]})")
    if res.missing:
        console.print(
            f"[red]not acknowledged within {timeout_s:g} s:[/red] {', '.join(res.missing)} "
            "(bridge not running, not reachable, or this identity may not command the fleet)"
        )
    else:
        console.print(f"fleet {fleet.name}: every robot ({len(fleet.robot_names)}) acknowledged the {verb}")
    return res.ok


def run_status(fleet_name: str, connect: list[str] | None, once: bool, wait_s: float) -> bool:
    """The table of every robot: once (after every robot was heard, or ``wait_s``), or live until Ctrl-C.
    ``True`` when every robot was heard."""
    from rich.console import Console
    from rich.live import Live

    from bridge.fleetstatus import FleetWatch, heard_window, status_table

    fleet, transport = _connect(fleet_name, connect)
    watch = FleetWatch(fleet.name, fleet.robot_names, heard_window(fleet))
    console = Console()
    try:
        watch.attach(transport)
        end = time.monotonic() + wait_s
        # two statuses of each make a rate: wait for them, or for wait_s
        while time.monotonic() < end and not all(r.heard and r.cmd_hz is not None for r in watch.rows()):
            time.sleep(0.05)
        if once:
            console.print(status_table(fleet.name, watch.rows()))
            return watch.all_heard()
        with Live(status_table(fleet.name, watch.rows()), console=console, refresh_per_second=4) as live:
            try:
                while True:
                    time.sleep(0.25)
                    live.update(status_table(fleet.name, watch.rows()))
            except KeyboardInterrupt:
                pass
        return watch.all_heard()
    finally:
        transport.close()


def run_watch(fleet_name: str, connect: list[str] | None, host: str, port: int) -> None:
    """Serve the Foxglove view of the fleet until Ctrl-C or SIGTERM."""
    import signal
    import threading

    from bridge.watch import serve

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    fleet, transport = _connect(fleet_name, connect)
    try:
        view = serve(fleet, transport, host, port)
        try:
            typer.echo(f"fleet {fleet.name}: Foxglove view on {view.url} (open it in Foxglove: Open connection)")
            threading.Event().wait()
        except KeyboardInterrupt:
            pass
        finally:
            view.close()
    finally:
        transport.close()


def fleet_group(app: typer.Typer) -> typer.Typer:
    """The ``fleet`` command group of ``app``, added the first time it is asked for (simfleet adds ``up`` to it)."""
    for group in app.registered_groups:
        if group.name == "fleet" and group.typer_instance is not None:
            return group.typer_instance
    fleet_app = typer.Typer(help=FLEET_HELP, no_args_is_help=True)
    app.add_typer(fleet_app, name="fleet")
    return fleet_app


def register(app: typer.Typer) -> None:
    from agent.codec import OPS_RESUME, OPS_STOP

    fleet_app = fleet_group(app)
    from bridge.shape_cli import register as register_shape

    register_shape(fleet_app)

    @fleet_app.command("stop")
    def stop(fleet: FleetOption, connect: ConnectOption = None, timeout: TimeoutOption = 5.0) -> None:
        """Stop every robot (zero velocity, latched across agent and bridge restarts) until `triform fleet resume`.
        Lists the robots that acknowledged; exit code 1 naming any that did not."""
        if not run_operator(fleet, connect, OPS_STOP, timeout):
            raise typer.Exit(1)

    @fleet_app.command("resume")
    def resume(fleet: FleetOption, connect: ConnectOption = None, timeout: TimeoutOption = 5.0) -> None:
        """Release the operator's stop: every bridge obeys its agent again. Exit code 1 naming any robot that did not
        acknowledge."""
        if not run_operator(fleet, connect, OPS_RESUME, timeout):
            raise typer.Exit(1)

    @fleet_app.command("status")
    def status(
        fleet: FleetOption,
        connect: ConnectOption = None,
        once: Annotated[bool, typer.Option(help="print one table and exit (code 1 if a robot was not heard)")] = False,
        wait: Annotated[
            float,
            typer.Option(
                min=0.0, max=60.0, help="seconds to wait at most for every robot (ends as soon as each was heard twice)"
            ),
        ] = 10.0,
    ) -> None:
        """A live table of every robot: agent and bridge state (stopped, latched), rates, command latency, last
        command; robots not heard marked."""
        if not run_status(fleet, connect, once, wait) and once:
            raise typer.Exit(1)

    @app.command("watch")
    def watch(
        fleet: FleetOption,
        connect: ConnectOption = None,
        port: Annotated[int, typer.Option(min=0, max=65535, help="WebSocket port (0: a free one, printed)")] = 8765,
        host: Annotated[str, typer.Option(help="address to serve on (0.0.0.0: every interface)")] = "127.0.0.1",
    ) -> None:
        """Serve a live Foxglove view of a running fleet (foxglove-sdk WebSocket): robots' poses and headings,
        formation edges and the fitted target shape, each agent's and bridge's state, the shape error over time."""
        run_watch(fleet, connect, host, port)
