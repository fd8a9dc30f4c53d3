"""MuJoCo after release: a body set down on its support stays there; one released with
a sideways push slides off it and the placement check fails."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from strep.bench.checks import _on_support
from strep.bench.physics import scene_xml, settle
from strep.world import WorldTruth, load_truth


@pytest.fixture(scope="module")
def apple(world_case_cached: Callable[..., Path]) -> WorldTruth:
    return load_truth(world_case_cached("apple_placement"))


def _on_plate_pose(truth: WorldTruth) -> tuple[np.ndarray, list[float], float]:
    """The apple's body pose resting on the plate centre (lowest point 1 mm above it)."""
    s = truth.deploy.success
    center = list(s.get("plate_center") or s["target_center"])
    radius = float(s.get("plate_radius") or s["target_radius"])
    T = truth.pose("apple", "deploy").copy()
    verts = np.concatenate([v for v, _ in truth.body_meshes("apple")])
    world = verts @ T[:3, :3].T + T[:3, 3]
    T[:2, 3] += np.asarray(center[:2]) - world.mean(0)[:2]
    T[2, 3] += float(center[2]) + 0.001 - world[:, 2].min()
    return T, center, radius


def test_the_scene_holds_every_static_body(apple: WorldTruth) -> None:
    xml = scene_xml(apple, "apple", np.eye(4))
    for name in apple.deploy.poses:
        if name not in ("apple", "table"):
            assert f'<body name="{name}"' in xml


def test_set_down_on_the_plate_it_stays(apple: WorldTruth) -> None:
    T, center, radius = _on_plate_pose(apple)
    res = settle(apple, "apple", T)
    on, dist, _gap = _on_support(apple, res.T_world_body, center, radius)
    assert res.at_rest and on and dist < 0.01


def test_released_with_a_push_it_slides_off_and_fails(apple: WorldTruth) -> None:
    T, center, radius = _on_plate_pose(apple)
    res = settle(apple, "apple", T, linear_velocity=np.array([1.2, 0.0, 0.0]))
    on, dist, gap = _on_support(apple, res.T_world_body, center, radius)
    assert not on and dist > radius
    assert gap < -0.005  # it ended on the table, below the plate's top
