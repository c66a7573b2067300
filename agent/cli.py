"""``triform formation check``: validate formation files (``formation show``, which draws them, is simfleet's)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from agent.formation import load_formations


def register(app: typer.Typer) -> None:
    formation_app = typer.Typer(help="Check and draw formation files.", no_args_is_help=True)

    @formation_app.command("check")
    def check(file: Annotated[Path, typer.Argument(help="a formation YAML file")]) -> None:
        """Validate FILE; print each formation's agents, edges, triplets and solved distances."""
        for f in load_formations(file):
            typer.echo(
                f"{f.source}: ok: {f.name}, {f.n_agents} agents, {len(f.edges)} edges, {len(f.triplets)} triplets, "
                f"delta {f.delta:g} m"
            )
            for (a, b), k, d in zip(f.edges.tolist(), f.edge_k, f.edge_distance, strict=True):
                typer.echo(f"  edge {a}-{b}: k = {k:.5g}, distance = {d:.4f} m")
            for t, z in zip(f.triplets.tolist(), f.tri_area, strict=True):
                typer.echo(f"  triplet {tuple(t)}: Z* = {z:.4g} m^2")
            if f.reconstruction_residual > 1e-3:
                typer.echo(
                    f"  warning: distances and areas disagree: the best target coordinates leave a residual of "
                    f"{f.reconstruction_residual:.3g}"
                )

    app.add_typer(formation_app, name="formation")


def formation_group(app: typer.Typer) -> typer.Typer:
    """The ``formation`` group that :func:`register` added to ``app``, where other packages add their commands."""
    for group in app.registered_groups:
        if group.name == "formation" and group.typer_instance is not None:
            return group.typer_instance
    raise LookupError("agent.cli.register(app) adds the formation group; call it first")
