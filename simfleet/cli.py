"""The commands of simfleet: each subpackage registers its own."""

from __future__ import annotations

import importlib.util

import typer

SIM_EXTRA_MODULES = ("numba", "matplotlib")
"""What the ``sim`` extra (``pip install 'triform[sim]'``) brings and only simfleet imports: the batch simulator's
compiler and the plots. A robot's install has neither; simfleet's commands are listed there but refuse to run."""


def missing_sim_extra() -> list[str]:
    """The modules of :data:`SIM_EXTRA_MODULES` that cannot be imported here (found without importing them)."""
    return [m for m in SIM_EXTRA_MODULES if importlib.util.find_spec(m) is None]


def register(app: typer.Typer) -> None:
    from simfleet.experiments import cli as experiments_cli
    from simfleet.launch import cli as launch_cli
    from simfleet.sim import cli as sim_cli
    from simfleet.standins import cli as standins_cli

    for module in (sim_cli, launch_cli, experiments_cli, standins_cli):
        module.register(app)
