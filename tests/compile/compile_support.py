"""Helpers and fixtures of the compile end-to-end tests: world cases, skills, compiles.

World cases (``strep.world.generate_case``) are cached in pytest's cache directory under
a key that hashes the world's source code, so they are regenerated exactly when the world
changes (``pytest --cache-clear`` forces it). Skills are acquired fresh every session
(acquisition is part of what is under test upstream of compile), and every compile runs
``strep compile`` as a real subprocess, two at a time (the machine has two cores).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
#: variant 0 is the source configuration, 1 a moved deployment configuration.
VARIANTS = (0, 1)


def strep_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("strep")
    return (
        [str(exe)]
        if exe.is_file()
        else [sys.executable, "-c", "from strep.cli import main; main()"]
    )


def run_strep(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "STREP_DEBUG"}
    return subprocess.run(
        [*strep_cmd(), *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def _world_key() -> str:
    h = hashlib.sha256()
    for p in sorted((REPO / "strep" / "world").rglob("*.py")):
        h.update(p.relative_to(REPO).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


@pytest.fixture(scope="session")
def world_dir(request: pytest.FixtureRequest) -> Path:
    """The cache of the current world version; caches of older versions are removed."""
    here = Path(request.config.cache.mkdir(f"strep-world-{_world_key()}"))
    for old in here.parent.glob("strep-world-*"):
        if old != here and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
    return here


def world_case(world_dir: Path, task: str, variant: int) -> Path:
    """The cached case directory of (task, variant), generated atomically when missing."""
    from strep.world import generate_case

    case = world_dir / f"{task}_v{variant}"
    if not (case / "truth.json").is_file():
        tmp = world_dir / f".{task}_v{variant}.tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        generate_case(task, tmp, variant=variant, demo=0, seed=0)
        shutil.rmtree(case, ignore_errors=True)
        os.replace(tmp, case)
    return case


@dataclass(frozen=True)
class Compiled:
    task: str
    variant: int
    out: Path
    proc: subprocess.CompletedProcess[str]

    @property
    def plan(self) -> dict[str, Any]:
        return json.loads((self.out / "plan.json").read_text())


def _generate_missing(world_dir: Path) -> None:
    """Generate the missing cases in child processes, two at a time."""
    from strep.world import TASKS

    todo = [
        (t, v)
        for t in TASKS
        for v in VARIANTS
        if not (world_dir / f"{t}_v{v}/truth.json").is_file()
    ]
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); from compile_support import world_case; "
        "from pathlib import Path; world_case(Path(sys.argv[2]), sys.argv[3], int(sys.argv[4]))"
    )

    def gen(tv: tuple[str, int]) -> None:
        subprocess.run(
            [
                sys.executable,
                "-c",
                code,
                str(Path(__file__).parent),
                str(world_dir),
                tv[0],
                str(tv[1]),
            ],
            check=True,
            timeout=600,
        )

    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(gen, todo))


@pytest.fixture(scope="session")
def skills(world_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from strep.stages.acquire import acquire
    from strep.world import TASKS

    _generate_missing(world_dir)
    root = tmp_path_factory.mktemp("skills")
    out: dict[str, Path] = {}
    for task in TASKS:
        case = world_case(world_dir, task, 0)
        acquire(case / "source", root / task, name=task)
        out[task] = root / task
    return out


@pytest.fixture(scope="session")
def deploy_scenes(
    world_dir: Path, skills: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[tuple[str, int], Path]:
    """Fresh copies of every deployment scene (adapt writes deployment.yaml into them)."""
    root = tmp_path_factory.mktemp("deploy")
    out = {}
    for task in skills:
        for v in VARIANTS:
            src = world_case(world_dir, task, v) / "deploy"
            dst = root / f"{task}_v{v}"
            shutil.copytree(src, dst)
            out[(task, v)] = dst
    return out


@pytest.fixture(scope="session")
def compiled(
    skills: dict[str, Path],
    deploy_scenes: dict[tuple[str, int], Path],
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[tuple[str, int], Compiled]:
    """``strep compile`` of every (task, variant), as subprocesses, two at a time."""
    root = tmp_path_factory.mktemp("plans")

    def one(key: tuple[str, int]) -> Compiled:
        task, v = key
        out = root / f"{task}_v{v}"
        # plots only for the source configuration (they cost ~1 s per compile)
        extra = [] if v == 0 else ["--no-plots"]
        proc = run_strep(
            "compile",
            str(skills[task]),
            str(deploy_scenes[key]),
            "-o",
            str(out),
            "--json",
            *extra,
        )
        return Compiled(task, v, out, proc)

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(one, sorted(deploy_scenes)))
    return {(c.task, c.variant): c for c in results}
