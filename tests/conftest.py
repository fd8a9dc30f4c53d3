"""Shared test fixtures: synthetic-world cases generated once per session.

World generation is deterministic in its arguments, so a case is rendered once into a
session cache and every test gets its own copy (tests may write bindings and outputs).
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest

# The compile's on-disk cache (strep.cache) of this test session, inherited by the CLI
# subprocesses: tests neither read a cache an earlier session or another checkout left in
# ~/.cache/strep nor leave one behind there.
if "STREP_CACHE_DIR" not in os.environ:
    os.environ["STREP_CACHE_DIR"] = tempfile.mkdtemp(prefix="strep-test-cache-")
    atexit.register(shutil.rmtree, os.environ["STREP_CACHE_DIR"], ignore_errors=True)


@pytest.fixture(scope="session")
def _world_cache(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple, Path]:
    return {}


@pytest.fixture(scope="session")
def world_case_cached(
    tmp_path_factory: pytest.TempPathFactory, _world_cache: dict[tuple, Path]
) -> Callable[..., Path]:
    """``world_case_cached(task, variant=0, demo=0, seed=0, reuse=None) -> Path`` (shared,
    read-only: do not write into it)."""
    from strep.world import generate_case

    def make(
        task: str, variant: int = 0, demo: int = 0, seed: int = 0, reuse: str | None = None
    ) -> Path:
        key = (task, variant, demo, seed, reuse)
        if key not in _world_cache:
            root = tmp_path_factory.mktemp("world") / f"{task}_v{variant}_d{demo}_s{seed}_{reuse}"
            generate_case(task, root, variant=variant, demo=demo, seed=seed, reuse=reuse)
            _world_cache[key] = root
        return _world_cache[key]

    return make


@pytest.fixture
def world_case(world_case_cached: Callable[..., Path], tmp_path: Path) -> Callable[..., Path]:
    """``world_case(task, variant=0, demo=0, seed=0, reuse=None) -> Path``: a private copy."""

    def make(
        task: str, variant: int = 0, demo: int = 0, seed: int = 0, reuse: str | None = None
    ) -> Path:
        src = world_case_cached(task, variant, demo, seed, reuse)
        dest = tmp_path / src.name
        if not dest.exists():
            shutil.copytree(src, dest)
        return dest

    return make


@pytest.fixture
def count_sift_detections(monkeypatch: pytest.MonkeyPatch) -> Callable[[], list[int]]:
    """``count()`` starts counting SIFT detections that really run (not served from a
    memo or a skill's source grounding): one entry per run, in the list it returns."""
    from strep.grounding.match import SiftMatcher

    def count() -> list[int]:
        calls: list[int] = []
        fresh = SiftMatcher._detect_now

        def counted(self: SiftMatcher, rgb: object, mask: object) -> object:
            calls.append(1)
            return fresh(self, rgb, mask)

        monkeypatch.setattr(SiftMatcher, "_detect_now", counted)
        return calls

    return count
