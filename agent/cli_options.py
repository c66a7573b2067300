"""Command-line options that several ``triform`` commands share, spelled (and documented) once."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

FleetOption = Annotated[str, typer.Option(metavar="FLEET", help="a fleet file, or the name of one in configs/fleets")]
ConnectOption = Annotated[
    list[str] | None,
    typer.Option(metavar="ENDPOINT", help="Zenoh endpoint to connect to (default: the fleet file's router)"),
]
ReportOption = Annotated[Path | None, typer.Option(metavar="PATH", help="write final counters (JSON) here on exit")]
SafetyOption = Annotated[
    bool,
    typer.Option(
        "--safety/--no-safety",
        help="the safety filter against every robot near (on unless the fleet file's safety.enabled is false); "
        "--no-safety runs the law alone",
    ),
]
