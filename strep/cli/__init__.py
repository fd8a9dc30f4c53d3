"""The ``strep`` command line (SPEC section 8).

Each command group lives in its own module with a ``register(app)`` function; heavy
libraries (Pinocchio, open3d, OpenCV) are imported inside command bodies only, so
``strep --help`` and ``strep validate`` start fast. Errors of the project's own kind
become a message on stderr and an exit code, never a traceback: 2 for bad input, 1
for an infeasible plan.
"""

from __future__ import annotations

import os
import sys

import typer

from strep.errors import StrepError

app = typer.Typer(
    name="strep",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help="Compile reusable robot skills acquired from generated videos into Panda trajectories.",
)


def _version(value: bool) -> None:
    if value:
        from strep import __version__

        typer.echo(f"strep {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Compile reusable robot skills acquired from generated videos into Panda trajectories."""


def _register_all() -> None:
    from strep.cli import (
        batch_cmd,
        bench_cmd,
        compile_cmd,
        sim_cmd,
        skill_cmds,
        stages,
        track_cmd,
        world_cmd,
    )

    for module in (
        skill_cmds,
        world_cmd,
        track_cmd,
        stages,
        compile_cmd,
        bench_cmd,
        batch_cmd,
        sim_cmd,
    ):
        module.register(app)


_register_all()


def main() -> None:
    """Console entry point: run the app, mapping project errors to exit codes."""
    try:
        app(standalone_mode=True)
    except StrepError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)
    except Exception as exc:  # a bug, not bad input: say so plainly
        if os.environ.get("STREP_DEBUG"):
            raise
        typer.echo(
            f"internal error: {type(exc).__name__}: {exc} (set STREP_DEBUG=1 for a traceback)",
            err=True,
        )
        sys.exit(3)
