"""Shared synthetic-world cases for tests/world (generated once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

from strep.world import WorldCase, WorldNoise, generate_case


@pytest.fixture(scope="session")
def bottle_case(tmp_path_factory: pytest.TempPathFactory) -> WorldCase:
    """bottle_placement, deployment variant 2, default noise."""
    return generate_case("bottle_placement", tmp_path_factory.mktemp("w") / "bottle", variant=2)


@pytest.fixture(scope="session")
def clean_case(tmp_path_factory: pytest.TempPathFactory) -> WorldCase:
    """microwave_opening without any noise: exact metric tracks, exact depth."""
    out: Path = tmp_path_factory.mktemp("w") / "door_clean"
    return generate_case("microwave_opening", out, demo=1, noise=WorldNoise.clean())
