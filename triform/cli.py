"""The composition root of the ``triform`` command: each package owns its commands in its own module.

Domain errors (:class:`agent.errors.TriformError`) become exit code 2 here, one line per problem on
stderr and no traceback; every other module raises them and never exits.
"""

from __future__ import annotations

import gc
import sys
from collections.abc import Callable

import typer
from typer.core import TyperGroup

from agent.errors import TriformError

app = typer.Typer(
    name="triform",
    help="Decentralized formation control for robot fleets (vertex tension + signed-area triplets).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

EXIT_DOMAIN_ERROR = 2


class MissingExtraError(TriformError):
    """A command was run on an install without the optional packages it needs."""


REGISTRARS = ("agent.cli", "agent.runtime_cli", "bridge.cli", "bridge.ops_cli", "simfleet.cli")
"""The modules whose ``register(app)`` adds the commands, in the order they are added (simfleet's add to the groups
of the ones before it)."""
OWNERS: dict[str, tuple[str, ...]] = {
    "agent": ("agent.runtime_cli",),
    "router": ("agent.runtime_cli",),
    "bridge": ("bridge.cli",),
    "guard": ("bridge.cli",),
    "robot": ("bridge.cli",),
    "doctor": ("bridge.ops_cli",),
    "deploy": ("bridge.ops_cli",),
    "watch": ("bridge.ops_cli",),
    "fleet": ("agent.cli", "bridge.ops_cli", "simfleet.cli"),
    "formation": ("agent.cli", "simfleet.cli"),
    "experiment": ("agent.cli", "simfleet.cli"),
    "sim": ("agent.cli", "simfleet.cli"),
    "reproduce": ("agent.cli", "simfleet.cli"),
    "simfleet": ("agent.cli", "simfleet.cli"),
    "dds-robots": ("agent.cli", "simfleet.cli"),
}
"""Per top-level command, the registrars that build it whole (tested against registering them all): a robot's
``triform agent`` then imports its own commands' modules only, not the simulator's or the bridge's (about half a
second of imports on a laptop, more on a robot's computer)."""


def _register(app: typer.Typer = app, only: tuple[str, ...] | None = None) -> None:
    """Add the commands of the registrars ``only`` names (every one by default) to ``app``."""
    import importlib

    for name in REGISTRARS:
        if only is None or name in only:
            importlib.import_module(name).register(app)


def command_of(argv: list[str]) -> str | None:
    """The top-level command ``argv`` (without the program) asks for, if any."""
    return next((a for a in argv if not a.startswith("-")), None)


def _refusal(where: str) -> Callable[..., None]:
    def refuse(**_: object) -> None:
        raise MissingExtraError(f"'{where}' needs the simulation extra: pip install 'triform[sim]'")

    return refuse


def refuse_simfleet_commands(group: TyperGroup, where: str = "triform") -> None:
    """Make every command of ``group`` that simfleet defined raise :class:`MissingExtraError` instead of running.

    They stay listed and their ``--help`` still works (click answers it before the callback).
    """
    for name, cmd in group.commands.items():
        path = f"{where} {name}"
        if isinstance(cmd, TyperGroup):
            refuse_simfleet_commands(cmd, path)
        elif cmd.callback is not None and cmd.callback.__module__.split(".")[0] == "simfleet":
            cmd.callback = _refusal(path)


def main() -> None:
    """Run the CLI; a :class:`TriformError` prints its lines to stderr and exits with code 2."""
    from simfleet.cli import missing_sim_extra

    _register(only=OWNERS.get(command_of(sys.argv[1:]) or ""))
    # What the imports made lives as long as the process: out of the collector's sight, a command that makes many
    # objects (10,000 trial records) does not traverse them again at each full collection.
    gc.freeze()
    cli = typer.main.get_command(app)
    if missing_sim_extra() and isinstance(cli, TyperGroup):
        refuse_simfleet_commands(cli)
    try:
        cli()
    except TriformError as err:
        for line in str(err).splitlines():
            print(f"error: {line}", file=sys.stderr)
        sys.exit(EXIT_DOMAIN_ERROR)
    except KeyboardInterrupt:
        sys.exit(130)
