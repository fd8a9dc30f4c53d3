"""numpy voxel down-sampling and normals equal open3d's (which adapt no longer imports)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.grounding.register import estimate_normals, voxel_down_sample


def _cloud(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    th = rng.uniform(0.0, 2.0, n)
    z = rng.uniform(0.0, 0.1, n)
    pts = np.c_[0.04 * np.cos(th), 0.04 * np.sin(th), z] + rng.normal(0.0, 5e-4, (n, 3))
    return pts + rng.uniform(-1.0, 1.0, 3)


def _sorted(a: np.ndarray) -> np.ndarray:
    return a[np.lexsort(a.T[::-1])]


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 1500), voxel=st.floats(0.001, 0.01))
def test_voxel_down_sample_matches_open3d(seed: int, n: int, voxel: float) -> None:
    from strep._open3d import o3d

    pts = _cloud(seed, n)
    ref = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(voxel)
    mine = voxel_down_sample(pts, voxel)
    ours, theirs = _sorted(mine), _sorted(np.asarray(ref.points))
    assert ours.shape == theirs.shape
    np.testing.assert_allclose(ours, theirs, atol=1e-12)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 1200))
def test_normals_match_open3d_up_to_sign(seed: int, n: int) -> None:
    from strep._open3d import o3d

    pts = voxel_down_sample(_cloud(seed, n), 0.003)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.015, max_nn=30))
    theirs = np.asarray(pcd.normals)
    mine = estimate_normals(pts, radius=0.015, max_nn=30)
    np.testing.assert_allclose(np.linalg.norm(mine, axis=1), 1.0, atol=1e-12)
    cos = np.abs(np.sum(mine * theirs, axis=1))
    # a neighbourhood of < 3 points, or a degenerate one, has no defined normal
    defined = np.array(
        [
            np.linalg.matrix_rank(np.cov(pts[np.linalg.norm(pts - p, axis=1) <= 0.015].T)) >= 2
            if np.sum(np.linalg.norm(pts - p, axis=1) <= 0.015) >= 3
            else False
            for p in pts
        ]
    )
    assert np.all(cos[defined] > 1 - 1e-9)
