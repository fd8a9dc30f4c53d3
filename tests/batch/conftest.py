"""Fixtures of the batch tests: small skill and scene folders, a manifest, a Ray cluster."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[None]:
    """A real local Ray cluster (2 CPUs, no dashboard) for the session, shut down after."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield
    finally:
        ray.shutdown()


def make_skill(root: Path, name: str) -> Path:
    d = root / "skills" / name
    (d / "source").mkdir(parents=True)
    (d / "skill.yaml").write_text(f"strep: 1\nname: {name}\n", encoding="utf-8")
    (d / "trajectory.npz").write_bytes(name.encode() * 10)
    (d / "source" / "rgb.png").write_bytes(b"png" + name.encode())
    return d


def make_scene(root: Path, name: str) -> Path:
    d = root / "scenes" / name
    d.mkdir(parents=True)
    (d / "camera.yaml").write_text(f"width: 64\nheight: 48\n# {name}\n", encoding="utf-8")
    (d / "rgb.png").write_bytes(b"rgb" + name.encode())
    return d


@pytest.fixture
def workspace(tmp_path: Path) -> Path:
    """Three skills and two scenes under ``tmp_path`` and a product manifest ``batch.yaml``."""
    for s in ("pour", "place", "insert"):
        make_skill(tmp_path, s)
    for s in ("kitchen", "desk"):
        make_scene(tmp_path, s)
    (tmp_path / "batch.yaml").write_text(
        "strep: 1\nskills: [skills/*]\nscenes: [scenes/*]\npairing: product\n"
        "settings: {rate_hz: 50}\n",
        encoding="utf-8",
    )
    return tmp_path
