"""The ``strep`` command line (SPEC section 8).

Each command group lives in its own module with a ``register(app)`` function; heavy
libraries (Pinocchio, open3d, OpenCV) are imported inside command bodies only, so
``strep --help`` and ``strep validate`` start fast. Errors of the project's own kind
become a message on stderr and an exit code, never a traceback: 2 for bad input, 1
for an infeasible plan.

``strep compile`` is handed to a running compile server (``strep serve``,
:mod:`strep.server`) when one answers, before anything heavy is imported here
(:mod:`strep.cli.client`; ``--no-server`` or ``STREP_SERVER=0``: never).
"""

from __future__ import annotations

import os
import sys

# strep uses no pydantic plugin; without this, pydantic's first model scans the entry
# points of every installed distribution for plugins (0.05 s CPU per command here)
os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")


def _is_console_script() -> bool:
    """True when this process is the installed ``strep`` script (``bin/strep``), not a
    test or a program that calls :func:`main` and goes on afterwards."""
    main_file = getattr(sys.modules.get("__main__"), "__file__", None) or ""
    return os.path.basename(main_file) in ("strep", "strep.exe")


if len(sys.argv) > 1 and sys.argv[1] == "compile" and _is_console_script():
    from strep.cli.client import maybe_forward

    maybe_forward(sys.argv)  # ends the process when a compile server ran the command

from typing import Any  # noqa: E402 - after the client, as typer (which imports it anyway)

import typer  # noqa: E402 - after the compile server's client, which must not wait for it

from strep.errors import StrepError  # noqa: E402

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
        serve_cmd,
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
        serve_cmd,
        bench_cmd,
        batch_cmd,
        sim_cmd,
    ):
        module.register(app)


_register_all()


def main() -> None:
    """Console entry point: run the app, mapping project errors to exit codes.

    Run as the ``strep`` console script, the process ends with :func:`_exit_now` once
    the command is done (its files written and closed, its output flushed): the
    interpreter's own teardown of the imported modules (numpy, scipy, Pinocchio, ...)
    costs 0.15-0.2 s CPU per command and does nothing a finished command needs.
    """
    try:
        _run()
    except SystemExit as exc:
        if _is_console_script():
            _exit_now(exc.code)
        raise


#: The click command of :data:`app`, built once by :func:`build_command` (the compile
#: server does, so its forked workers skip typer's 0.03 s of building it per command).
_COMMAND: list[Any] = []


def build_command() -> None:
    """Build :data:`app`'s click command now (what ``app()`` builds on every call)."""
    from typer.main import get_command

    _COMMAND[:] = [get_command(app)]


def _invoke() -> None:
    """``app(standalone_mode=True)``, with the command :func:`build_command` built if any
    (typer's ``Typer.__call__`` otherwise: the same command, built now; its exception
    decoration only matters to typer's pretty tracebacks, which ``app`` disables)."""
    if not _COMMAND:
        app(standalone_mode=True)
        return
    from typer.main import except_hook

    if sys.excepthook != except_hook:
        sys.excepthook = except_hook
    _COMMAND[0](standalone_mode=True)


def _run() -> None:
    from strep.interrupts import note_interrupts, restore_interrupts

    previous = note_interrupts()
    try:
        _invoke()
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
    finally:
        restore_interrupts(previous)


def run_and_exit() -> None:
    """Run the command in ``sys.argv`` and end the process as the console script does
    (a compile server's worker, :func:`strep.server.run_worker`): threads the command
    left running are joined first, then :func:`_exit_now`. Never returns."""
    import threading

    code: object = None
    try:
        _run()
    except SystemExit as exc:
        code = exc.code
    for thread in threading.enumerate():
        if thread is not threading.current_thread() and not thread.daemon:
            thread.join()
    _exit_now(code, force=True)


def _exit_now(code: object, *, force: bool = False) -> None:
    """End the process with ``code`` as ``sys.exit`` would, without interpreter teardown.

    ``atexit`` handlers still run (temporary directories, logging, multiprocessing) and
    stdout/stderr are flushed; skipped is only the finalisation of modules and objects.
    With other threads still running the normal exit (which joins them) is kept,
    unless ``force``.
    """
    import atexit
    import threading

    if threading.active_count() > 1 and not force:
        return
    if code is None:
        status = 0
    elif isinstance(code, int):
        status = code
    else:
        print(code, file=sys.stderr)
        status = 1
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            status = 120  # what the interpreter returns when its final flush fails
    os._exit(status)
