"""``triform fleet move``: lead a running formation along a path (:mod:`bridge.move`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from agent.cli_options import ConnectOption, FleetOption, ReportOption


def register(fleet_app: typer.Typer) -> None:
    @fleet_app.command("move")
    def move(
        fleet: FleetOption,
        connect: ConnectOption = None,
        by: Annotated[
            tuple[float, float] | None,
            typer.Option(metavar="DX DY", help="move the formation by this much (m, in the fleet frame)"),
        ] = None,
        path: Annotated[
            Path | None,
            typer.Option(
                metavar="FILE", help="a YAML path file: path: waypoints [x, y] (m; only their differences matter)"
            ),
        ] = None,
        speed: Annotated[float, typer.Option(help="the leader's speed (m/s), below every robot's limit")] = 0.05,
        rate: Annotated[float, typer.Option(min=1.0, max=100.0, help="leader messages per second")] = 20.0,
        progress: Annotated[bool, typer.Option(help="show live progress")] = True,
        report: ReportOption = None,
    ) -> None:
        """Lead FLEET's running formation by a virtual leader every agent follows (shape kept); zero at the end."""
        from agent.files import write_json
        from bridge.move import move_main

        res = move_main(fleet, connect, by, path, speed, rate, progress)
        if report is not None:
            write_json(report, res)
        where = "" if res["miss_m"] is None else f", the centroid {res['miss_m']:.3f} m from the path's end"
        typer.echo(f"led {fleet}: {res['messages']} leader messages{where}; ended with zero")
