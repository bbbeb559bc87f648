"""The `clipswarm-gcs` command line: wiring only, no logic.

Each subcommand is one stage of text -> formation -> plan -> flight -> record,
so that each can be run alone. User mistakes (`UserError`) become one line on
stderr and exit code 2.
"""

from __future__ import annotations

import sys

import click
import typer

from clipswarm_gcs.errors import UserError

cli = typer.Typer(
    name="clipswarm-gcs",
    help="Turn a sentence into a drone-swarm formation (CLIPSwarm) and fly it on PX4.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def app() -> None:
    """Console-script entry point: run the CLI, report user errors in one line."""
    try:
        code = cli(standalone_mode=False)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except click.exceptions.Abort:
        print("aborted", file=sys.stderr)
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)
