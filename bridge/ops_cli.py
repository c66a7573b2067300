"""``triform doctor`` (does each robot answer?) and ``triform deploy render`` (per-machine configuration)."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Annotated, Any

import typer

from agent.cli_options import ConnectOption, FleetOption


def open_fleet_transport(fleet: Any, connect: list[str] | None, timeout_s: float) -> tuple[Any | None, str | None]:
    """A :class:`Transport` on the fleet's router, or ``None`` and why not (a TLS failure must not hang the doctor)."""
    from agent.transport import Transport
    from agent.zconfig import node_config
    from bridge.doctor import router_reachable

    endpoints = connect or fleet.spec.zenoh.router
    why = [w for w in (router_reachable(e) for e in endpoints) if w is not None]
    if len(why) == len(endpoints):
        return None, (
            f"the fleet's router does not answer ({'; '.join(why)}): start `triform router --fleet FLEET` "
            "(systemd: triform-router) on the base station, and check the address in the fleet file"
        )
    cfg = node_config(fleet.spec.zenoh, connect, source=fleet.source)
    box: dict[str, Any] = {}

    def open_it() -> None:
        try:
            box["t"] = Transport(cfg, "doctor").__enter__()
        except Exception as exc:
            box["error"] = exc

    worker = threading.Thread(target=open_it, daemon=True)
    worker.start()
    worker.join(timeout_s)
    if "t" in box:
        return box["t"], None
    if "error" in box:
        return None, f"cannot open a Zenoh session to the router: {box['error']}"
    return None, (
        f"the router accepts connections but no session opened within {timeout_s:g} s: with TLS, is this machine's "
        "certificate signed by the fleet CA, and is the router's host name in the router's certificate?"
    )


def run_doctor(fleet_name: str, robots: list[str] | None, duration_s: float, connect: list[str] | None) -> bool:
    """Print a report per robot; ``True`` when every robot answered and nothing is wrong."""
    from rich.console import Console
    from rich.table import Table

    from agent.fleetfile import load_fleet
    from bridge.doctor import examine

    fleet = load_fleet(fleet_name)
    for name in robots or []:
        fleet.robot(name)
    console = Console()
    transport, why = open_fleet_transport(fleet, connect, timeout_s=10.0)
    if why is not None:
        console.print(f"[red]router:[/red] {why}")
    try:
        with console.status(f"listening to {len(robots or fleet.robot_names)} robots for {duration_s:g} s"):
            reports = examine(fleet, transport, duration_s, robots)
    finally:
        if transport is not None:
            transport.close()
    table = Table(title=f"fleet {fleet.name}")
    for col in ("robot", "backend", "odometry", "rate", "clock skew", "bridge", "agent", "verdict"):
        table.add_column(col)
    for r in reports:
        table.add_row(
            r.robot,
            r.backend,
            str(r.odom_samples),
            "-" if r.odom_rate_hz is None else f"{r.odom_rate_hz:.1f} Hz",
            "-" if r.clock_skew_s is None else f"{r.clock_skew_s * 1e3:+.0f} ms",
            ("running" + (f" ({r.bridge_state})" if r.bridge_state else "")) if r.bridge_alive else "not running",
            "running" if r.agent_alive else "not running",
            "[green]ok[/green]" if r.ok else "[red]problem[/red]",
        )
    console.print(table)
    for r in reports:
        for line in r.ros_side:
            console.print(f"{r.robot}: {line}")
        for line in r.problems:
            console.print(f"[red]{r.robot}:[/red] {line}")
        for line in r.notes:
            console.print(f"[yellow]{r.robot}:[/yellow] {line}")
    return why is None and all(r.ok for r in reports)


def register(app: typer.Typer) -> None:
    from bridge import fleet_cli

    fleet_cli.register(app)

    @app.command("doctor")
    def doctor(
        fleet: FleetOption,
        robot: Annotated[list[str] | None, typer.Option(help="examine only this robot (repeatable)")] = None,
        duration: Annotated[float, typer.Option(min=0.5, help="seconds to listen to each robot")] = 3.0,
        connect: ConnectOption = None,
    ) -> None:
        """Check that each robot answers: odometry arriving and its rate, clock skew, bridge and agent running,
        who is on the robot's ROS topics; say what is wrong in plain words. Exit code 1 if anything is."""
        if not run_doctor(fleet, robot, duration, connect):
            raise typer.Exit(1)

    deploy_app = typer.Typer(help="Per-robot deployment: configuration from a fleet inventory.", no_args_is_help=True)

    @deploy_app.command("render")
    def render(
        inventory: Annotated[Path, typer.Argument(help="a fleet inventory (deploy/inventory.example.yaml)")],
        out: Annotated[Path, typer.Option(help="output folder: base/, one folder per robot, make-certs.sh")] = Path(
            "deploy/out"
        ),
    ) -> None:
        """Write each machine's fleet file, Zenoh configurations, environment, units and bring-up steps."""
        from bridge.inventory import load_inventory, unguarded
        from bridge.inventory import render as render_inventory

        inv, fleet = load_inventory(inventory)
        written = render_inventory(inv, fleet, out)
        for line in unguarded(inv):
            typer.echo(f"warning: {line}", err=True)
        typer.echo(f"wrote {len(written)} files under {out}/ (base/, {', '.join(r.name for r in inv.robots)})")
        typer.echo(f"next: {out}/make-certs.sh, then copy each folder and its certificates (deploy/README.md)")

    app.add_typer(deploy_app, name="deploy")
