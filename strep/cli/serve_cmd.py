"""``strep serve``: the resident compile server (:mod:`strep.server`) in the foreground."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

SocketOpt = Annotated[
    Path | None,
    typer.Option(
        "--socket",
        help="Socket path (default: $STREP_SERVER_SOCKET, else $XDG_RUNTIME_DIR/strep/"
        "compile.sock, else the cache directory's compile.sock).",
    ),
]
RobotsOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--robot",
        help="Robot whose model to build at start (repeatable; default panda). Others are "
        "built by each compile that needs them.",
    ),
]


def serve_command(socket: SocketOpt = None, robot: RobotsOpt = None) -> None:
    """Keep numpy, scipy, Pinocchio and the robot models loaded and run `strep compile`
    for clients of the same user (Ctrl-C stops it once running compiles end)."""
    from strep.cli.client import socket_path
    from strep.robots.description import load_description
    from strep.server import serve

    robots = robot or ["panda"]
    for name in robots:
        load_description(name)  # a bad --robot is refused before the server starts
    path = str(socket) if socket is not None else socket_path()

    def log(line: str) -> None:
        sys.stderr.write(f"strep serve: {line}\n")
        sys.stderr.flush()

    serve(path, robots, log)


def register(app: typer.Typer) -> None:
    """Add ``serve`` to ``app``."""
    app.command("serve")(serve_command)
