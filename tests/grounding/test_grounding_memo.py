"""The compile-speed rewrites of issue 18 give the old values bit for bit, and the
content-keyed memo hands out what a fresh computation gives, as copies."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from strep.grounding import memo
from strep.grounding.frames import object_cloud
from strep.grounding.lift import pixel_depth, pixel_depths
from strep.grounding.match import SiftMatcher
from strep.grounding.register import _hypothesis_residuals, kabsch, voxel_down_sample
from strep.grounding.segment import segment_object
from strep.grounding.table import table_plane


def _fresh(scene):
    """The same scene content in new arrays (a scene loaded again)."""
    return replace(scene, rgb=scene.rgb.copy(), depth=scene.depth.copy())


@pytest.mark.parametrize("radius", [2, 4])
def test_pixel_depths_equal_pixel_depth(tabletop, radius: int) -> None:
    scene = tabletop["source"].scene
    mask = tabletop["source"].mask("box")
    h, w = scene.depth.shape
    rng = np.random.default_rng(3)
    uv = np.column_stack([rng.uniform(-0.4, w - 0.6, 600), rng.uniform(-0.4, h - 0.6, 600)])
    uv[:10, 0], uv[10:20, 1] = 0.0, h - 1.0  # image borders
    vv, uu = np.nonzero(mask)
    uv = np.vstack([uv, np.column_stack([uu[::40], vv[::40]]) + 0.3])  # on the object
    for m in (None, mask):
        one = [pixel_depth(scene, p, radius_px=radius, mask=m) for p in uv]
        want = np.array([np.nan if z is None else z for z in one])
        got = pixel_depths(scene, uv, radius_px=radius, mask=m)
        assert np.array_equal(got, want, equal_nan=True)
        assert np.isnan(want).any() and np.isfinite(want).sum() > 50


def _voxel_down_sample_reference(points: np.ndarray, voxel: float) -> np.ndarray:
    """The implementation before issue 18 (np.unique over rows, np.add.at)."""
    origin = points.min(axis=0) - 0.5 * voxel
    idx = np.floor((points - origin) / voxel).astype(np.int64)
    _, inverse, counts = np.unique(idx, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((counts.size, 3))
    np.add.at(sums, inverse.reshape(-1), points)
    return sums / counts[:, None]


@pytest.mark.parametrize("voxel", [0.003, 0.004, 0.02])
def test_voxel_down_sample_bit_identical(tabletop, voxel: float) -> None:
    scene = tabletop["deploy"].scene
    pts = object_cloud(scene, tabletop["deploy"].mask("bottle"), cue="bottle")
    cloud = np.vstack([pts, np.random.default_rng(0).normal(0.4, 0.1, (3000, 3))])
    for p in (cloud, cloud[:1], cloud[:2]):
        assert np.array_equal(voxel_down_sample(p, voxel), _voxel_down_sample_reference(p, voxel))


def test_hypothesis_residuals_match_the_einsum() -> None:
    rng = np.random.default_rng(1)
    P = rng.normal(0.5, 0.1, (300, 3))
    Q = P + rng.normal(0.0, 0.01, P.shape)
    idx = np.stack([rng.choice(len(P), 3, replace=False) for _ in range(200)])
    Ts = kabsch(P[idx], Q[idx])
    ref = np.linalg.norm(
        np.einsum("kij,nj->kni", Ts[:, :3, :3], P) + Ts[:, None, :3, 3] - Q[None], axis=2
    )
    np.testing.assert_allclose(_hypothesis_residuals(Ts, P, Q), ref, rtol=0, atol=1e-15)


def test_memo_gives_fresh_values_as_copies(tabletop) -> None:
    rendered = tabletop["source"]
    box = rendered.box_of("box")
    scene = rendered.scene
    first = segment_object(scene, box, cue="box")
    again = segment_object(_fresh(scene), list(box), cue="box")  # same content, new arrays
    assert again is not first and np.array_equal(again, first)
    again[:] = False  # a caller writing into its mask does not reach the memo
    assert np.array_equal(segment_object(scene, box, cue="box"), first)
    cloud = object_cloud(scene, first, cue="box")
    cloud[:] = 0.0
    fresh = object_cloud(_fresh(scene), first.copy(), cue="box")
    assert not np.array_equal(fresh, cloud)
    # the memo is bypassed for another mask and for another scene
    other = segment_object(scene, rendered.box_of("bottle"), cue="bottle")
    assert not np.array_equal(other, first)
    moved = replace(scene, depth=np.where(first, 0.0, scene.depth).astype(scene.depth.dtype))
    assert memo.scene_digest(moved) != memo.scene_digest(scene)
    assert table_plane(_fresh(scene)) is table_plane(scene)


def test_features_memo_equals_a_fresh_detection(tabletop) -> None:
    rendered = tabletop["deploy"]
    mask = rendered.mask("box")
    m = SiftMatcher()
    uv, des = m._detect(rendered.scene.rgb, mask)
    uv2, des2 = SiftMatcher()._detect(rendered.scene.rgb.copy(), mask.copy())
    fresh_uv, fresh_des = m._detect_now(rendered.scene.rgb, mask)
    assert des is not None and des2 is not None and fresh_des is not None
    assert np.array_equal(uv, fresh_uv) and np.array_equal(des, fresh_des)
    assert np.array_equal(uv2, uv) and np.array_equal(des2, des) and uv2 is not uv


def test_keep_only_drops_what_another_scene_made(tabletop) -> None:
    from strep.grounding import segment as seg

    src, dep = tabletop["source"], tabletop["deploy"]
    segment_object(src.scene, src.box_of("box"), cue="box")
    mask = segment_object(dep.scene, dep.box_of("box"), cue="box")
    object_cloud(dep.scene, mask, cue="box")
    tags = {memo.scene_digest(src.scene), memo.image_digest(src.scene.rgb)}
    assert {tag for tag, _ in seg._MASKS._items.values()} - tags  # the deployment's is there
    memo.keep_only(src.scene)
    for m in memo._ALL:
        assert {tag for tag, _ in m._items.values()} <= tags
    assert any(tag == memo.scene_digest(src.scene) for tag, _ in seg._MASKS._items.values())
