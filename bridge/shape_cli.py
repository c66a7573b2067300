"""``triform fleet shape``: move a running fleet to another formation of the same robots (:mod:`bridge.shape`)."""

from __future__ import annotations

from typing import Annotated

import typer

from agent.cli_options import ConnectOption, FleetOption, ReportOption


def register(fleet_app: typer.Typer) -> None:
    @fleet_app.command("shape")
    def shape(
        formation: Annotated[
            str, typer.Argument(help="a formation file of the same robots: a path, or a name in configs/formations")
        ],
        fleet: FleetOption,
        connect: ConnectOption = None,
        version: Annotated[
            int | None,
            typer.Option(min=1, help="the formation's version (default: one above the fleet's current)"),
        ] = None,
        timeout: Annotated[
            float, typer.Option(min=0.1, max=600.0, help="seconds to wait for every agent to report the version")
        ] = 10.0,
        report: ReportOption = None,
    ) -> None:
        """Reshape FLEET live: every agent validates FORMATION as its fleet file's, then computes in it under a new
        version (a shape that fails validation is refused before anything is sent). Exit code 1 naming any agent
        that did not take it."""
        from rich.console import Console

        from agent.files import write_json
        from bridge.shape import shape_main, summary

        f, shape_, res = shape_main(fleet, formation, connect, version, timeout)
        if report is not None:
            write_json(report, summary(res))
        console = Console()
        if res.refused:
            console.print(f"[red]refused by:[/red] {', '.join(res.refused)}")
        if res.missing:
            console.print(
                f"[red]not at version {res.version} within {timeout:g} s:[/red] {', '.join(res.missing)} "
                "(agent not running, not reachable, or this identity may not command the fleet)"
            )
            raise typer.Exit(1)
        took = (res.acked_mono_ns - res.sent_mono_ns) / 1e9
        console.print(
            f"fleet {f.name}: every agent ({len(f.robot_names)}) computes in {shape_.name} "
            f"(version {res.version}) after {took:.3f} s"
        )
