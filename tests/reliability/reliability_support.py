"""Shared helpers of the reliability tests: a good skill/scene/plan, and running the CLI.

``run_cli`` runs ``strep`` *in this process* through :func:`strep.cli.main` (the real
entry point, with its exit-code mapping), so a bad-input case costs no interpreter
start; ``run_sub`` runs it as a real subprocess. Both return ``(exit code, stdout,
stderr)``. :func:`assert_refused` is the corpus's one assertion: the expected exit
code, no traceback, no "internal error", and a message naming the input.
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Good:
    """A good skill, its source scene, a deployment scene with a current
    ``deployment.yaml`` and a good compile output of them (read-only: copy first)."""

    root: Path

    @property
    def skill(self) -> Path:
        return self.root / "skill"

    @property
    def source(self) -> Path:
        return self.root / "source"

    @property
    def deploy(self) -> Path:
        return self.root / "deploy"

    @property
    def out(self) -> Path:
        return self.root / "out"

    def copy(self, dest: Path) -> Good:
        """A private copy under ``dest`` (tests write into it)."""
        shutil.copytree(self.root, dest, symlinks=True)
        return Good(dest)


def run_cli(*args: str | os.PathLike[str]) -> tuple[int, str, str]:
    """``strep ARGS`` in this process through the real entry point ``strep.cli.main``."""
    from strep.cli import main

    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["strep", *(str(a) for a in args)]
    env_debug = os.environ.pop("STREP_DEBUG", None)
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "4000"  # rich wraps long paths at the console width
    code = 0
    try:
        with (
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            warnings.catch_warnings(),
        ):
            warnings.simplefilter("default")
            try:
                main()
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
        if columns is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = columns
        if env_debug is not None:
            os.environ["STREP_DEBUG"] = env_debug
    return code, out.getvalue(), err.getvalue()


def strep_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("strep")
    if exe.is_file():
        return [str(exe)]
    return [sys.executable, "-c", "from strep.cli import main; main()"]


def run_sub(
    *args: str | os.PathLike[str], timeout: float = 300.0, prefix: list[str] | None = None
) -> tuple[int, str, str]:
    """``strep ARGS`` as a real subprocess (``prefix``: e.g. a privilege-dropping wrapper)."""
    env = {k: v for k, v in os.environ.items() if k != "STREP_DEBUG"}
    env["COLUMNS"] = "4000"
    proc = subprocess.run(
        [*(prefix or []), *strep_cmd(), *(str(a) for a in args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    return proc.returncode, proc.stdout, proc.stderr


def assert_refused(
    result: tuple[int, str, str], names: str | os.PathLike[str], *, code: int = 2, says: str = ""
) -> None:
    """Exit ``code``, no traceback or internal error, and stderr naming ``names`` (and
    holding ``says``, case-insensitive, when given)."""
    rc, out, err = result
    text = out + err
    assert rc == code, f"exit {rc}, expected {code}:\n{text[-3000:]}"
    assert "Traceback" not in text, text[-3000:]
    assert "internal error" not in text, text[-3000:]
    assert str(names) in text, f"the message does not name {names}:\n{text[-3000:]}"
    if says:
        assert says.lower() in text.lower(), f"expected {says!r} in:\n{text[-3000:]}"


def make_good(root: Path, case: Path) -> Good:
    """Acquire the skill of ``case`` and compile it once into ``root`` (see :class:`Good`)."""
    from strep.stages.acquire import acquire
    from strep.stages.adapt import adapt
    from strep.stages.compile import compile_skill

    root.mkdir(parents=True, exist_ok=True)
    shutil.copytree(case / "source", root / "source")
    shutil.copytree(case / "deploy", root / "deploy")
    acquire(root / "source", root / "skill", name="bottle_placement")
    adapt(root / "skill", root / "deploy")  # compile never writes into the scene
    compile_skill(
        root / "skill",
        root / "deploy",
        root / "out",
        settings={"plots": False, "record_timings": False},
    )
    return Good(root)
