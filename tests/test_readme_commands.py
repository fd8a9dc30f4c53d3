"""The README's command table lists exactly the commands the CLI has (no hand-copied drift)."""

import re
from pathlib import Path

import typer

from strep.cli import app

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_lists_every_command() -> None:
    commands = set(typer.main.get_command(app).commands)  # type: ignore[attr-defined]
    listed = set(re.findall(r"^\| `strep (\w+)", README.read_text(encoding="utf-8"), re.M))
    assert listed == commands, f"README: missing {commands - listed}, unknown {listed - commands}"
