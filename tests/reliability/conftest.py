"""Fixtures of the reliability tests (see ``reliability_support``)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from reliability_support import Good, make_good


@pytest.fixture(scope="session")
def good_base(
    world_case_cached: Callable[..., Path], tmp_path_factory: pytest.TempPathFactory
) -> Good:
    """One acquired skill + deployment scene + good plan per session (do not write)."""
    case = world_case_cached("bottle_placement", variant=1)
    return make_good(tmp_path_factory.mktemp("reliability") / "good", case)


@pytest.fixture
def good(good_base: Good, tmp_path: Path) -> Good:
    """A private copy of :func:`good_base`."""
    return good_base.copy(tmp_path / "good")
