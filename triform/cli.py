"""The composition root of the ``triform`` command: each package owns its commands in its own module.

Domain errors (:class:`agent.errors.TriformError`) become exit code 2 here, one line per problem on
stderr and no traceback; every other module raises them and never exits.
"""

from __future__ import annotations

import sys

import typer

from agent.errors import TriformError

app = typer.Typer(
    name="triform",
    help="Decentralized formation control for robot fleets (vertex tension + signed-area triplets).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

EXIT_DOMAIN_ERROR = 2


def _register() -> None:
    from agent import cli as agent_cli
    from agent import runtime_cli
    from bridge import cli as bridge_cli
    from bridge import ops_cli
    from simfleet import cli as simfleet_cli

    for module in (agent_cli, runtime_cli, bridge_cli, ops_cli, simfleet_cli):
        module.register(app)


def main() -> None:
    """Run the CLI; a :class:`TriformError` prints its lines to stderr and exits with code 2."""
    _register()
    try:
        app()
    except TriformError as err:
        for line in str(err).splitlines():
            print(f"error: {line}", file=sys.stderr)
        sys.exit(EXIT_DOMAIN_ERROR)
    except KeyboardInterrupt:
        sys.exit(130)
