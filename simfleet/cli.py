"""The commands of simfleet: each subpackage registers its own."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    from simfleet.experiments import cli as experiments_cli
    from simfleet.launch import cli as launch_cli
    from simfleet.sim import cli as sim_cli
    from simfleet.standins import cli as standins_cli

    for module in (sim_cli, launch_cli, experiments_cli, standins_cli):
        module.register(app)
