"""The scene term's exact near-surface distance (:mod:`strep.optimize.scene_distance`):
conservative against the occupancy's points, exact near them, the voxel field far away
and deep inside, its gradient against finite differences, and a drawer-like clearance it
reads where the voxel field reads a centimetre less."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.grounding.occupancy import distance_field, scene_occupancy
from strep.grounding.table import TablePlane
from strep.optimize.scene_distance import near_surface_field
from strep.scene import Camera, Scene

MARGIN = 0.003


def _cloud(rng: np.random.Generator, kind: str) -> np.ndarray:
    """Random occupied points (N, 3), m: a sampled plane patch (a face seen by a camera,
    a few mm between samples), a box's surface, or a blob."""
    if kind == "plane":
        s = rng.uniform(0.002, 0.006)
        g = np.mgrid[-0.1:0.1:s, -0.1:0.1:s].reshape(2, -1).T
        p = np.c_[g, rng.normal(0.0, 0.0005, len(g))]
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        return p @ R.T
    if kind == "box":
        h = rng.uniform(0.02, 0.1, 3)
        u = rng.uniform(-1, 1, (3000, 3)) * h
        ax = rng.integers(0, 3, 3000)
        u[np.arange(3000), ax] = np.sign(u[np.arange(3000), ax]) * h[ax]
        return u
    return rng.uniform(-0.1, 0.1, (int(rng.integers(1, 300)), 3))


def _brute(pts: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.min(np.linalg.norm(q[:, None] - pts[None], axis=-1), axis=1)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(["plane", "box", "blob"]))
def test_near_surface_distance_is_conservative_exact_near_and_voxel_far(
    seed: int, kind: str
) -> None:
    """phi <= max(v, d - m) everywhere (d the exact distance to the cloud's points, brute
    force; m the sensor margin): so it never over-estimates d by more than the voxel field
    itself does, and never where the voxel field does not. phi >= v. Near the surface (0 <=
    v <= near, v below d - m and the correction within the cap) phi is d - m; far away and
    deep inside it is the voxel field, bit for bit. With ``upto`` it is phi where v reads
    less and v elsewhere."""
    rng = np.random.default_rng(seed)
    pts = _cloud(rng, kind)
    occ = distance_field(pts, voxel_m=0.01)
    f = near_surface_field(occ, margin_m=MARGIN)
    q = np.concatenate(
        [
            pts[rng.integers(0, len(pts), 600)] + rng.normal(0.0, 0.015, (600, 3)),
            rng.uniform(-0.45, 0.45, (400, 3)),
        ]
    )
    d = _brute(pts, q)
    phi, _ = f.distance(q, gradient=False)
    v, _ = occ.distance(q, gradient=False)
    assert np.all(phi <= np.maximum(v, d - MARGIN) + 1e-12)
    assert np.all(phi >= v)
    under = v <= d
    assert np.all(phi[under] <= d[under])
    near = (v >= 0.0) & (v <= f.near_m) & (d - MARGIN >= v) & (d - MARGIN - v < f.cap_m)
    assert near.sum() > 50  # the test has near points
    np.testing.assert_allclose(phi[near], d[near] - MARGIN, rtol=0, atol=1e-12)
    far = (v >= f.far_m) | (v <= -f.inside_m)
    assert far.sum() > 10
    assert np.array_equal(phi[far], v[far])
    upto = rng.uniform(-0.01, 0.05, q.shape[0])
    cut, _ = f.distance(q, gradient=False, upto=upto)
    below = v < upto
    assert 0 < below.sum() < q.shape[0]
    assert np.array_equal(cut[below], phi[below]) and np.array_equal(cut[~below], v[~below])


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), kind=st.sampled_from(["plane", "box", "blob"]))
def test_near_surface_gradient_matches_finite_differences(seed: int, kind: str) -> None:
    """Away from the kinks (voxel cell faces, the ramp's corners, ties between pieces and
    between nearest points) the gradient is the derivative of phi."""
    rng = np.random.default_rng(seed)
    pts = _cloud(rng, kind)
    occ = distance_field(pts, voxel_m=0.01)
    f = near_surface_field(occ, margin_m=MARGIN)
    q = pts[rng.integers(0, len(pts), 800)] + rng.normal(0.0, 0.03, (800, 3))
    fr = np.mod((q - occ.origin) / occ.voxel_m, 1.0)
    ok = np.all(np.minimum(fr, 1.0 - fr) > 1e-3, axis=1)
    v, _ = occ.distance(q, gradient=False)
    for corner in (-f.inside_m, 0.0, f.near_m, f.far_m):
        ok &= np.abs(v - corner) > 1e-4
    dd, _ = f.tree.query(q, k=2)
    ok &= dd[:, 1] - dd[:, 0] > 1e-4
    r, _ = f.ramp(v)
    e = dd[:, 0] - f.margin_m
    cap = v + f.cap_m * r
    ok &= (np.abs(e - cap) > 1e-4) & (np.abs(e - v) > 1e-4) & (np.abs(cap - v) > 1e-4)
    q = q[ok]
    assert len(q) > 100
    _, g = f.distance(q)
    h = 1e-7
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        fd = (f.distance(q + step, gradient=False)[0] - f.distance(q - step, gradient=False)[0]) / (
            2 * h
        )
        np.testing.assert_allclose(g[:, k], fd, atol=1e-5)
    # every piece is exercised: the exact distance, the capped voxel field, the voxel field
    _, gv = occ.distance(q)
    unit = np.abs(np.linalg.norm(g, axis=1) - 1.0) < 1e-9
    assert unit.any() and (~np.isclose(g, gv).all(axis=1)).any()


def _box_scene(camera: Camera, c: np.ndarray, h: np.ndarray) -> Scene:
    """The depth (ray-cast) of one axis-aligned box (centre, half extents) on the table."""
    H, W = camera.height, camera.width
    vv, uu = np.mgrid[0:H, 0:W]
    rays = np.stack(
        [(uu - camera.cx) / camera.fx, (vv - camera.cy) / camera.fy, np.ones((H, W))], -1
    )
    d = rays @ camera.T_wc[:3, :3].T
    o = camera.T_wc[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (c - h - o) / d, (c + h - o) / d
        tn = np.nanmax(np.minimum(t1, t2), axis=-1)
        tf = np.nanmin(np.maximum(t1, t2), axis=-1)
        t_table = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
    t = np.where((tn <= tf) & (tn > 0), tn, t_table)
    depth = np.where(np.isfinite(t), t, 0.0).astype(np.float32)
    return Scene(Path("synthetic"), np.zeros((H, W, 3), np.uint8), depth, camera, None)


def test_drawer_like_clearance_reads_near_the_truth() -> None:
    """A box (a pulled-out drawer's front) seen by a camera, its top at four heights a
    quarter voxel apart (the voxel grid's alignment decides how much the voxel field
    loses): points 13-18 mm above the top (the hand's lower edge of Table II drawer v2)
    read within 4 mm of the truth minus the margin with the exact distance and never
    above the truth, while the voxel field reads up to 8 mm or more short."""
    camera = Camera.looking_at([1.3, -0.5, 0.7], [0.45, -0.1, 0.1], width=320, height=240, fx=300.0)
    table = TablePlane(point=np.zeros(3), normal=np.array([0.0, 0.0, 1.0]), noise_m=5e-4)
    rng = np.random.default_rng(0)
    worst_voxel, worst_exact = 0.0, 0.0
    for shift in (0.0, 0.0025, 0.005, 0.0075):
        top = 0.145 + shift
        c, h = np.array([0.5, -0.1, 0.5 * top]), np.array([0.1, 0.15, 0.5 * top])
        occ = scene_occupancy(_box_scene(camera, c, h), exclude=None, table=table)
        f = near_surface_field(occ, margin_m=MARGIN)
        gap = rng.uniform(0.013, 0.018, 200)
        q = np.c_[c[:2] + rng.uniform(-0.6, 0.6, (200, 2)) * h[:2], top + gap]
        phi, _ = f.distance(q, gradient=False)
        v, _ = occ.distance(q, gradient=False)
        assert np.all(phi <= gap)
        assert np.all(phi >= gap - MARGIN - 0.004)  # the margin and the samples' gap
        assert np.all(phi[gap < 0.0135] > 0.005)  # clear of the term's 5 mm surface margin
        worst_voxel = max(worst_voxel, float(np.max(gap - v)))
        worst_exact = max(worst_exact, float(np.max(gap - phi)))
    assert worst_voxel >= 0.008 and worst_exact <= MARGIN + 0.004


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), with_upto=st.booleans())
def test_ramp_on_the_candidates_only_equals_the_ramp_of_every_value(
    seed: int, with_upto: bool
) -> None:
    """``distance`` evaluates the ramp r(v) only where it can be positive: the points it
    keeps, and r and dr/dv there, are the same, bit for bit, as from :meth:`ramp` of every
    value (the ramp's corners, 0 and +-0, included)."""
    rng = np.random.default_rng(seed)
    f = near_surface_field(distance_field(_cloud(rng, "blob"), voxel_m=0.01), margin_m=MARGIN)
    edges = np.array([-f.inside_m, 0.0, -0.0, f.near_m, f.far_m, np.nextafter(f.far_m, 0.0)])
    v = np.concatenate([rng.uniform(-0.05, 0.3, 500), edges, -edges])
    upto = rng.uniform(-0.02, 0.3, v.size) if with_upto else None
    near, r, dr = f._ramped(v, upto)
    r_all, dr_all = f.ramp(v)
    want = r_all > 0.0
    if upto is not None:
        want &= v < upto
    assert np.array_equal(near, np.nonzero(want)[0]) and near.size > 10
    assert r.tobytes() == r_all[near].tobytes() and dr.tobytes() == dr_all[near].tobytes()
