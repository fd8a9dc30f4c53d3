"""The scene-collision term: the occupancy's distance field, its Jacobians, and plans that
go around what the depth shows (checked with the bench's exact-mesh check)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.grounding.errors import GroundingError
from strep.grounding.occupancy import PAD_M, distance_field, scene_occupancy
from strep.grounding.table import TablePlane
from strep.optimize.collision import load_sphere_model
from strep.optimize.kinematics import compute_kinematics
from strep.optimize.robot import Q_READY, load_panda
from strep.optimize.scene_collision import SceneClearance, scene_clearance, surface_points
from strep.optimize.select import select_grasp
from strep.optimize.settings import OptimizerSettings
from strep.optimize.synthetic import box_points, placement_reference, top_grasps
from strep.optimize.terms import _rowwise_point_jacobian
from strep.scene import Camera, Scene

from .test_optimize_terms_fd import check_fd

TABLE = TablePlane(point=np.zeros(3), normal=np.array([0.0, 0.0, 1.0]), noise_m=5e-4)


@pytest.fixture(scope="module")
def panda():
    return load_panda()


# --------------------------------------------------------------------------- ray-cast scenes


def _render(
    camera: Camera, boxes: list[tuple[np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) m of axis-aligned boxes (centre, half extents) on the table z = 0, and
    the index of the box each pixel sees (-1: table or nothing)."""
    H, W = camera.height, camera.width
    v, u = np.mgrid[0:H, 0:W]
    d_cam = np.stack(
        [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u, float)], -1
    )
    T = camera.T_wc
    d = d_cam @ T[:3, :3].T
    o = T[:3, 3]
    t_best = np.full((H, W), np.inf)
    who = np.full((H, W), -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
        t_best = np.minimum(t_best, t_table)
        for i, (c, h) in enumerate(boxes):
            t1 = (c - h - o) / d
            t2 = (c + h - o) / d
            tn = np.nanmax(np.minimum(t1, t2), axis=-1)
            tf = np.nanmin(np.maximum(t1, t2), axis=-1)
            hit = (tn <= tf) & (tn > 0) & (tn < t_best)
            t_best = np.where(hit, tn, t_best)
            who = np.where(hit, i, who)
    depth = np.where(np.isfinite(t_best), t_best, 0.0).astype(np.float32)
    return depth, who


def _scene(camera: Camera, depth: np.ndarray) -> Scene:
    rgb = np.zeros((camera.height, camera.width, 3), np.uint8)
    return Scene(Path("synthetic"), rgb, depth, camera, None)


CAMERA = Camera.looking_at([1.3, -0.5, 0.7], [0.45, -0.1, 0.1], width=320, height=240, fx=300.0)


# --------------------------------------------------------------------------- distance field


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 60),
    voxel=st.sampled_from([0.01, 0.02]),
)
def test_distance_field_brackets_brute_force_distances(seed: int, n: int, voxel: float) -> None:
    """Outside the points the field lies within [d - 3.5 v, d + 1.8 v] of the exact
    distance d to the nearest point (conservative by construction: never far above it)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.2, 0.2, (n, 3))
    occ = distance_field(pts, voxel_m=voxel)
    q = rng.uniform(-0.3, 0.3, (400, 3))
    exact = np.min(np.linalg.norm(q[:, None] - pts[None], axis=-1), axis=1)
    phi, _ = occ.distance(q, gradient=False)
    near = exact < PAD_M  # everything this close lies inside the grid
    assert np.all(phi[near] <= exact[near] + 1.8 * voxel)
    far = near & (exact > 2 * voxel)
    assert np.all(phi[far] >= exact[far] - 3.5 * voxel)
    # beyond the grid's padding nothing reads closer than the padding (minus a voxel)
    assert np.all(phi[~near] >= PAD_M - 3.5 * voxel)
    # far outside the grid: the distance to the grid is added
    phi_far, _ = occ.distance(np.array([[5.0, 0.0, 0.0]]), gradient=False)
    assert phi_far[0] > 4.0


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_distance_gradient_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    occ = distance_field(rng.uniform(-0.1, 0.1, (30, 3)), voxel_m=0.01)
    q = rng.uniform(-0.2, 0.2, (50, 3))
    # the trilinear interpolant has kinks on the cell faces: test inside the cells
    f = np.mod((q - occ.origin) / occ.voxel_m, 1.0)
    q = q[np.all(np.minimum(f, 1.0 - f) > 1e-3, axis=1)]
    _, g = occ.distance(q)
    h = 1e-7
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (occ.distance(q + e, gradient=False)[0] - occ.distance(q - e, gradient=False)[0]) / (
            2 * h
        )
        np.testing.assert_allclose(g[:, k], fd, atol=1e-5)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), voxel=st.sampled_from([0.01, 0.013, 0.03]))
def test_distance_lipschitz_constant_bounds_the_field(seed: int, voxel: float) -> None:
    """|phi(p) - phi(q)| <= L |p - q| for points inside, outside and across the grid (the
    bound the term's culling relies on)."""
    rng = np.random.default_rng(seed)
    occ = distance_field(rng.uniform(-0.15, 0.15, (int(rng.integers(1, 80)), 3)), voxel_m=voxel)
    lip = occ.lipschitz
    assert np.isfinite(lip) and lip <= np.sqrt(3.0) + 1.0 + 1e-9
    p = rng.uniform(-0.5, 0.5, (2000, 3))
    q = p + rng.normal(0.0, rng.choice([0.003, 0.03, 0.2]), p.shape)
    dp, _ = occ.distance(p, gradient=False)
    dq, _ = occ.distance(q, gradient=False)
    assert np.all(np.abs(dp - dq) <= lip * np.linalg.norm(p - q, axis=1) + 1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), voxel=st.sampled_from([0.01, 0.013, 0.03]))
def test_distance_gradient_norm_is_at_most_the_lipschitz_constant(seed: int, voxel: float) -> None:
    """The argument behind ``lipschitz``: the field's gradient (inside the grid, clamped
    along some axes, and beyond a corner) is never longer than L; a distance transform's
    L is sqrt(3)."""
    rng = np.random.default_rng(seed)
    occ = distance_field(rng.uniform(-0.15, 0.15, (int(rng.integers(1, 80)), 3)), voxel_m=voxel)
    lip = occ.lipschitz
    assert lip <= np.sqrt(3.0) + 1e-9
    _, g = occ.distance(rng.uniform(-0.6, 0.6, (20_000, 3)))
    assert np.all(np.linalg.norm(g, axis=1) <= lip + 1e-12)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), flat=st.booleans())
def test_inside_distance_on_the_cropped_box_equals_the_whole_grid(seed: int, flat: bool) -> None:
    from scipy.ndimage import distance_transform_edt

    from strep.grounding.occupancy import _edt, _inside_edt_at

    rng = np.random.default_rng(seed)
    shape = (30, 25, 8 if flat else 20)
    idx = rng.integers(0, 20, (int(rng.integers(1, 400)), 3)) % np.array(shape)
    occ = np.zeros(shape, bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    cells = np.argwhere(occ)
    whole = distance_transform_edt(occ)
    assert np.array_equal(_inside_edt_at(occ, idx, cells), whole[tuple(cells.T)])
    # the distances from scipy's feature transform summed in integers: scipy's, bit for bit
    for mask in (occ, ~occ):
        mine, theirs = _edt(mask), distance_transform_edt(mask)
        assert mine.dtype == theirs.dtype and mine.tobytes() == theirs.tobytes()


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), voxel=st.sampled_from([0.005, 0.01, 0.02]))
def test_distance_field_equals_the_whole_grid_formula(seed: int, voxel: float) -> None:
    """The field from the occupied voxels' distances only: the first version's values
    (both distance transforms on whole grids, then ``np.where``), bit for bit."""
    from scipy.ndimage import distance_transform_edt

    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.2, 0.2, (int(rng.integers(1, 2000)), 3)) * rng.uniform(0.1, 1.5, 3)
    occ = distance_field(pts, voxel_m=voxel)
    v = occ.voxel_m
    idx = np.clip(np.round((pts - occ.origin) / v).astype(int), 0, np.array(occ.shape) - 1)
    grid = np.zeros(occ.shape, bool)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    outside = distance_transform_edt(~grid) * v
    inside = distance_transform_edt(grid) * v
    want = (np.where(grid, -(inside - v), outside) - 0.5 * np.sqrt(3.0) * v).astype(float)
    assert occ.sdf.dtype == want.dtype and occ.sdf.tobytes() == want.tobytes()
    assert np.array_equal(occ.points, occ.origin + np.argwhere(grid) * v)


def _distance_reference(occ, p):
    """The trilinear look-up written with 3-D indexing (the field's first version)."""
    n = np.array(occ.shape)
    pc = np.clip(p, occ.origin, occ.origin + (n - 1) * occ.voxel_m)
    u = (pc - occ.origin) / occ.voxel_m
    i0 = np.clip(np.floor(u).astype(int), 0, np.maximum(n - 2, 0))
    f = np.clip(u - i0, 0.0, 1.0)
    i1 = np.minimum(i0 + 1, n - 1)
    g = occ.sdf
    (x0, y0, z0), (x1, y1, z1), (fx, fy, fz) = i0.T, i1.T, f.T
    c00 = g[x0, y0, z0] + (g[x1, y0, z0] - g[x0, y0, z0]) * fx
    c10 = g[x0, y1, z0] + (g[x1, y1, z0] - g[x0, y1, z0]) * fx
    c01 = g[x0, y0, z1] + (g[x1, y0, z1] - g[x0, y0, z1]) * fx
    c11 = g[x0, y1, z1] + (g[x1, y1, z1] - g[x0, y1, z1]) * fx
    c0, c1 = c00 + (c10 - c00) * fy, c01 + (c11 - c01) * fy
    return c0 + (c1 - c0) * fz + np.linalg.norm(p - pc, axis=1)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), shape=st.sampled_from([None, (1, 4, 3), (2, 1, 1), (3, 3, 1)]))
def test_distance_flat_lookup_equals_3d_indexing(seed: int, shape) -> None:
    from strep.grounding.occupancy import SceneOccupancy

    rng = np.random.default_rng(seed)
    if shape is None:
        occ = distance_field(rng.uniform(-0.1, 0.1, (40, 3)), voxel_m=0.01)
    else:
        sdf = rng.normal(0.0, 0.05, shape)
        occ = SceneOccupancy(np.zeros(3), 0.02, sdf, 0, 0.0, np.zeros((0, 3)))
    q = rng.uniform(-0.3, 0.3, (500, 3))
    d, _ = occ.distance(q, gradient=True)
    assert np.array_equal(d, _distance_reference(occ, q))


def _distance_per_axis(occ, p):
    """The look-up and its gradient per axis and per corner (the field's version of
    ``8b8766a``), for the bit-for-bit comparison with the (3, N) / (8, N) one."""
    v, flat = occ.voxel_m, np.ascontiguousarray(occ.sdf, dtype=float).ravel()
    nx, ny, nz = occ.shape
    cols = []
    for k, n in enumerate((nx, ny, nz)):
        lo = float(occ.origin[k])
        hi = lo + (n - 1) * v
        pk = np.ascontiguousarray(p[:, k])
        pck = np.minimum(np.maximum(pk, lo), hi)
        uk = (pck - lo) / v
        ik = np.minimum(np.maximum(np.floor(uk).astype(int), 0), max(n - 2, 0))
        fk = np.minimum(np.maximum(uk - ik, 0.0), 1.0)
        cols.append((pk - pck, ik, fk, 1 if n >= 2 else 0))
    (ox, x0, fx, sx), (oy, y0, fy, sy), (oz, z0, fz, sz) = cols
    outside = np.sqrt(ox * ox + oy * oy + oz * oz)
    base = (x0 * ny + y0) * nz + z0
    dx1, dy1, dz1 = sx * ny * nz, sy * nz, sz
    c000, c100 = flat[base], flat[base + dx1]
    c010, c110 = flat[base + dy1], flat[base + dx1 + dy1]
    c001, c101 = flat[base + dz1], flat[base + dx1 + dz1]
    c011, c111 = flat[base + dy1 + dz1], flat[base + dx1 + dy1 + dz1]
    c00, c10 = c000 + (c100 - c000) * fx, c010 + (c110 - c010) * fx
    c01, c11 = c001 + (c101 - c001) * fx, c011 + (c111 - c011) * fx
    c0, c1 = c00 + (c10 - c00) * fy, c01 + (c11 - c01) * fy
    d = c0 + (c1 - c0) * fz + outside
    gx = (
        (1 - fy) * (1 - fz) * (c100 - c000)
        + fy * (1 - fz) * (c110 - c010)
        + (1 - fy) * fz * (c101 - c001)
        + fy * fz * (c111 - c011)
    )
    gy = (1 - fz) * (c10 - c00) + fz * (c11 - c01)
    grad = np.stack([gx / v * (ox == 0.0), gy / v * (oy == 0.0), (c1 - c0) / v * (oz == 0.0)], 1)
    beyond = outside > 0.0
    out = np.stack([ox, oy, oz], axis=1)
    grad[beyond] += out[beyond] / outside[beyond, None]
    return d, grad


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    shape=st.sampled_from([None, (1, 4, 3), (2, 1, 1), (3, 3, 1), (1, 1, 1)]),
    n=st.sampled_from([0, 1, 7, 3000]),
)
def test_distance_on_stacked_axes_equals_the_per_axis_lookup(seed: int, shape, n: int) -> None:
    """The (3, N) / (8, N) look-up gives the per-axis one's distances and gradients bit
    for bit (inside, on cell faces, clamped, outside the grid; and a batch with every
    point inside)."""
    from strep.grounding.occupancy import SceneOccupancy

    rng = np.random.default_rng(seed)
    if shape is None:
        occ = distance_field(rng.uniform(-0.1, 0.1, (40, 3)), voxel_m=0.01)
    else:
        sdf = rng.normal(0.0, 0.05, shape)
        occ = SceneOccupancy(rng.normal(0.0, 0.05, 3), 0.02, sdf, 0, 0.0, np.zeros((0, 3)))
    q = rng.uniform(-0.3, 0.3, (n, 3))
    q[: n // 3] = occ.origin + rng.integers(-3, 12, (n // 3, 3)) * 0.5 * occ.voxel_m
    # and every point in the grid's box (the look-up skips the distance to the box then)
    inside = np.clip(q, occ.origin, occ.origin + (np.array(occ.shape) - 1) * occ.voxel_m)
    for p in (q, inside):
        for gradient in (True, False):
            d, g = occ.distance(p, gradient=gradient)
            d_ref, g_ref = _distance_per_axis(occ, p)
            assert np.array_equal(d, d_ref)
            assert np.array_equal(g, g_ref if gradient else np.zeros_like(p))


def test_occlusion_shadow_makes_a_seen_face_a_slab() -> None:
    """A wall seen from the front: just behind its face the field is negative (inside),
    so a sphere that gets through the face is pushed back toward the camera."""
    wall = (np.array([0.45, -0.1, 0.1]), np.array([0.02, 0.15, 0.1]))
    depth, _ = _render(CAMERA, [wall])
    occ = scene_occupancy(_scene(CAMERA, depth), exclude=None, table=TABLE)
    front = wall[0] + np.array([wall[1][0], 0.0, 0.0])  # the face toward the camera (+x)
    phi, g = occ.distance(
        np.array([front + np.array([0.05, 0, 0]), front - np.array([0.01, 0, 0])])
    )
    assert phi[0] > 0.03 and phi[1] < 0.0
    assert g[1, 0] > 0.5  # the gradient points out of the face, toward the camera
    # the table itself is not in the occupancy (the table term owns it)
    phi_t, _ = occ.distance(np.array([[0.2, 0.3, 0.02]]), gradient=False)
    assert phi_t[0] > 0.05


def test_depth_holes_and_bad_masks() -> None:
    wall = (np.array([0.45, -0.1, 0.1]), np.array([0.02, 0.15, 0.1]))
    depth, who = _render(CAMERA, [wall])
    holed = depth.copy()
    ys, xs = np.nonzero(who == 0)
    cy, cx = int(np.median(ys)), int(np.median(xs))
    holed[cy, cx] = np.nan  # a one-pixel hole: filled from its neighbours
    holed[cy + 1, cx] = np.inf
    holed[cy, cx + 1] = -1.0
    holed[:40, :] = 0.0  # a band with no readings: unknown, counted
    occ = scene_occupancy(_scene(CAMERA, holed), exclude=None, table=TABLE)
    assert np.all(np.isfinite(occ.sdf))
    assert occ.unknown_fraction >= 38 / 240  # the band less the two rows filled from below
    p = CAMERA.pixels_to_world(np.array([[cx, cy]], float), np.array([depth[cy, cx]]))
    phi, _ = occ.distance(p, gradient=False)
    assert phi[0] < 0.01  # the filled hole still blocks
    with pytest.raises(GroundingError, match="exclusion mask"):
        scene_occupancy(_scene(CAMERA, depth), exclude=np.zeros((3, 3), bool), table=TABLE)
    empty = scene_occupancy(_scene(CAMERA, np.zeros_like(depth)), exclude=None, table=TABLE)
    assert empty.n_points == 0 and empty.unknown_fraction == 1.0
    assert empty.distance(np.zeros((1, 3)), gradient=False)[0][0] > 0.05


# --------------------------------------------------------------------------- the term


def _T0(x: float = 0.35, y: float = -0.1, z: float = 0.05) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


HALF = (0.03, 0.03, 0.05)
POINTS = box_points(HALF, 4)


def _term(panda, occ, T0, grasp, ref, **kw) -> SceneClearance:
    s = OptimizerSettings(**kw)
    T_tcp_obj = np.linalg.inv(grasp) @ T0
    T_ref = ref.T_world_obj[np.linspace(0, ref.n_samples - 1, 4).astype(int)]
    return scene_clearance(
        occ,
        load_sphere_model(panda),
        surface_points(panda),
        T_ref=T_ref,
        T_tcp_obj=T_tcp_obj,
        points_obj=POINTS,
        settings=s,
    )


def test_scene_clearance_jacobian_matches_finite_differences(panda) -> None:
    rng = np.random.default_rng(5)
    Q = Q_READY[None] + rng.normal(0.0, 0.2, (4, 7))
    kin = compute_kinematics(panda, Q)
    # occupancy: points around the hand and the held object of the first knot
    T0 = kin.T_world_tcp[0] @ np.eye(4)
    c = np.asarray(kin.T_world_tcp[:, :3, 3])
    pts = np.concatenate([c + rng.normal(0, 0.05, c.shape) for _ in range(20)])
    occ = distance_field(pts, voxel_m=0.01)
    ref = placement_reference(T0, n_samples=20)
    term = _term(panda, occ, T0, kin.T_world_tcp[0], ref, scene_object_margin_m=0.05)
    res = check_fd(panda, term, Q, atol=2e-5)
    rows = {term.link[int(e)] for e in np.nonzero(term.gaps(kin)[0] > 0)[1]}
    assert {"panda_hand", "panda_link7"} <= rows, f"wrist/hand rows missing: {rows}"
    assert res.r.min() > 0


def test_culled_scene_term_equals_the_exhaustive_one(panda) -> None:
    """Skipping the balls of points provably far from the scene changes nothing: the
    active residuals, their gradients and positions, and every penetration are the same
    bit for bit as evaluating every point; and most points are skipped."""
    rng = np.random.default_rng(11)
    Q = Q_READY[None] + rng.normal(0.0, 0.3, (12, 7))
    kin = compute_kinematics(panda, Q)
    c = np.asarray(kin.T_world_tcp[:, :3, 3])
    occ = distance_field(
        np.concatenate([c + rng.normal(0, 0.06, c.shape) for _ in range(6)]), voxel_m=0.01
    )
    term = _term(
        panda,
        occ,
        kin.T_world_tcp[0],
        kin.T_world_tcp[0],
        placement_reference(kin.T_world_tcp[0], n_samples=20),
        scene_object_margin_m=0.02,
    )
    T = kin.n_knots
    term = dataclasses.replace(
        term,
        exempt=np.zeros((T, term.bound.size), bool),
        point_bound=np.full((T, term.points_obj.shape[0]), 0.02),
    )
    full = term._sparse_gaps(kin, gradient=True, cull=False)
    cull = term._sparse_gaps(kin, gradient=True, cull=True)
    act = full.elem > 0
    assert act.sum() > 20 and (full.point > 0).sum() > 5  # the test has active rows
    assert np.array_equal(act, cull.elem > 0)
    assert np.array_equal(full.elem[act], cull.elem[act])
    assert np.array_equal(full.elem_grad[full.slot[act]], cull.elem_grad[cull.slot[act]])
    assert np.array_equal(full.elem_pos[full.slot[act]], cull.elem_pos[cull.slot[act]])
    pa = full.point > 0
    assert np.array_equal(pa, cull.point > 0)
    assert np.array_equal(full.point[pa], cull.point[pa])
    assert np.array_equal(full.point_grad[pa], cull.point_grad[pa])
    for a, b in zip(term.penetrations(kin, cull=False), term.penetrations(kin), strict=True):
        assert np.array_equal(a, b)
    assert (cull.slot >= 0).sum() < 0.9 * cull.slot.size  # points were skipped


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10_000), exact=st.booleans())
def test_gradient_at_the_active_rows_only_equals_the_full_pass(seed: int, exact: bool) -> None:
    """``evaluate`` takes its active rows from the evaluated rows (no dense gaps) and
    looks phi's gradient up there only: the same rows, in the same order, and Jacobians,
    bit for bit, as taking them from the dense gaps of a gradient pass over every
    evaluated point (exempt elements included)."""
    panda = load_panda()
    rng = np.random.default_rng(seed)
    Q = Q_READY[None] + rng.normal(0.0, 0.3, (10, 7))
    kin = compute_kinematics(panda, Q)
    c = np.asarray(kin.T_world_tcp[:, :3, 3])
    occ = distance_field(
        np.concatenate([c + rng.normal(0, 0.06, c.shape) for _ in range(6)]), voxel_m=0.01
    )
    occ = dataclasses.replace(occ, cloud=occ.points)
    T0 = kin.T_world_tcp[0]
    ref = placement_reference(T0, n_samples=20)
    term = _term(panda, occ, T0, T0, ref, scene_object_margin_m=0.02, scene_exact_near=exact)
    T = kin.n_knots
    term = dataclasses.replace(
        term,
        exempt=rng.random((T, term.bound.size)) < 0.2,
        point_bound=np.full((T, term.points_obj.shape[0]), 0.02),
    )
    res = term.evaluate(kin)
    g = term._sparse_gaps(kin, gradient=True, cull=True)
    te, ee = np.nonzero(g.elem > 0)
    tk, kk = np.nonzero(g.point > 0)
    assert te.size > 5 and tk.size > 0  # the test has active rows of both kinds
    rows = g.slot[te, ee]
    Je = _rowwise_point_jacobian(kin, te, g.elem_pos[rows], term.joint[ee])
    Jk = _rowwise_point_jacobian(kin, tk, g.held[tk, kk], np.full(tk.shape, 7))
    J = np.concatenate(
        [
            -np.einsum("ri,rij->rj", g.elem_grad[rows], Je),
            -np.einsum("ri,rij->rj", g.point_grad[tk, kk], Jk),
        ]
    )[:, None, :]
    assert res.J is not None and np.array_equal(res.J, J)
    assert np.array_equal(res.knots, np.concatenate([te, tk]))
    assert np.array_equal(res.r[:, 0], np.concatenate([g.elem[te, ee], g.point[tk, kk]]))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_groups_hold_their_clusters_and_frame_points_match_the_per_point_product(
    seed: int,
) -> None:
    """The culling's first level: every point of a group's clusters lies within the group's
    radius of its centre, and the cluster and group centres in the world
    (``frame_points``, one product per frame) are the per-point products to 1e-12 m."""
    from strep.optimize.scene_collision import frame_points, frame_points_at, make_clusters

    rng = np.random.default_rng(seed)
    joint = rng.integers(0, 3, 400)
    pts = rng.uniform(-0.15, 0.15, (400, 3))
    cl = make_clusters(joint, pts)
    gr = cl.groups
    for c in range(cl.joint.size):
        members = cl.order[cl.start[c] : cl.start[c + 1]]
        g = gr.of[c]
        assert gr.joint[g] == cl.joint[c] == joint[members[0]]
        assert np.all(np.linalg.norm(pts[members] - gr.centre[g], axis=1) <= gr.radius[g] + 1e-12)
    pose = np.repeat(np.eye(4)[None, None], 5, axis=0).repeat(3, axis=1)
    for t in range(5):
        for f in range(3):
            pose[t, f, :3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
            pose[t, f, :3, 3] = rng.normal(size=3)
    got = frame_points(pose, cl.joint, cl.centre)
    M = pose[:, cl.joint]
    want = (M[..., :3, :3] @ cl.centre[:, :, None])[..., 0] + M[..., :3, 3]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the lever test's radius: every point of a cluster within its lever of the group's
    # centre, and never more than the group's radius
    for c in range(cl.joint.size):
        members = cl.order[cl.start[c] : cl.start[c + 1]]
        g = gr.centre[gr.of[c]]
        assert np.all(np.linalg.norm(pts[members] - g, axis=1) <= cl.lever[c] + 1e-12)
    assert np.all(cl.lever <= gr.radius[gr.of] + 1e-12)
    # frame_points_at: the rows (t, c) of frame_points, bit for bit, one frame or several
    t, c = rng.integers(0, 5, 50), rng.integers(0, cl.joint.size, 50)
    assert np.array_equal(frame_points_at(pose, cl.joint, cl.centre, t, c), got[t, c])
    one = np.zeros_like(cl.joint)
    assert np.array_equal(
        frame_points_at(pose, one, cl.centre, t, c), frame_points(pose, one, cl.centre)[t, c]
    )
    assert frame_points_at(pose, one, cl.centre, t[:0], c[:0]).shape == (0, 3)


def test_grasp_penetration_at_one_configuration(panda) -> None:
    """The variant search's check at the grasp: the hand's depth in the scene, fingers
    exempt (one knot)."""
    from types import SimpleNamespace

    from strep.optimize.robot import tcp_pose
    from strep.optimize.scene_variants import grasp_penetration

    T = tcp_pose(panda, Q_READY)
    hand = T[:3, 3] - 0.06 * T[:3, 2]  # behind the TCP: the hand, not the jaws
    ctx = SimpleNamespace(
        occupancy=distance_field(hand + np.random.default_rng(0).uniform(-0.03, 0.03, (4000, 3))),
        panda=panda,
        settings=OptimizerSettings(),
    )
    assert grasp_penetration(ctx, T, Q_READY, T) > 0.005
    ctx.occupancy = distance_field(hand[None] + [0.0, 0.0, 1.0])
    assert grasp_penetration(ctx, T, Q_READY, T) == 0.0


def test_thin_equals_the_plain_farthest_point_loop() -> None:
    from strep.optimize.scene_collision import _thin

    rng = np.random.default_rng(2)
    pts = rng.uniform(-0.1, 0.1, (3000, 3))
    chosen = [0]
    d = np.linalg.norm(pts - pts[0], axis=1)
    while d.max() > 0.02:
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pts - pts[i], axis=1))
    assert np.array_equal(_thin(pts, 0.02), pts[chosen])


def _wall_case():
    T0 = _T0()
    # the carry (x 0.35 -> 0.65) is all transition: the reference leaves room to go around
    ref = placement_reference(T0, n_samples=120, transition_fraction=0.75)
    grasps = top_grasps(T0, 2, height=0.03)
    # a wall across the middle of the carry, 18 cm tall
    wall = (np.array([0.50, -0.1, 0.09]), np.array([0.015, 0.12, 0.09]))
    return T0, ref, grasps, wall


def _exact_penetration(panda, q: np.ndarray, T_world_obj: np.ndarray, wall) -> float:
    """Deepest penetration (m) of the robot links' exact meshes and the held box into the
    wall, with the bench's exact-mesh check (strep.bench.scene_collisions)."""
    import coal
    import pinocchio as pin

    from strep.bench.scene_collisions import _mesh_depth, _robot_hulls, _signed_distance, _tf

    model, geom, hulls = _robot_hulls()
    data, gdata = model.createData(), pin.GeometryData(geom)
    box = coal.Box(*(2 * wall[1]))
    Tb = np.eye(4)
    Tb[:3, 3] = wall[0]
    Tw = _tf(Tb)
    held = coal.Box(*(2 * np.array(HALF)))
    worst = 0.0
    for qi, To in zip(q, T_world_obj, strict=True):
        pin.updateGeometryPlacements(model, data, geom, gdata, qi)
        for g, _link, shape, mesh in hulls:
            Tl = _tf(np.asarray(gdata.oMg[g].homogeneous))
            d = _signed_distance(shape, Tl, box, Tw)
            if d < 0 and mesh is not None:
                d = -_mesh_depth(mesh, Tl, box, Tw)
            worst = max(worst, -d)
        worst = max(worst, -_signed_distance(held, _tf(To), box, Tw))
    return worst


def test_plan_goes_around_a_box_in_its_path(panda) -> None:
    T0, ref, grasps, wall = _wall_case()
    depth, _ = _render(CAMERA, [wall])
    occ = scene_occupancy(_scene(CAMERA, depth), exclude=None, table=TABLE)
    s = OptimizerSettings(max_iterations=40)
    kw = dict(object_points_obj=POINTS, table_z=0.0, settings=s, search_variants=False)
    without = select_grasp(ref, grasps, T0, **kw)
    with_term = select_grasp(ref, grasps, T0, occupancy=occ, **kw)
    assert without.best is not None and with_term.best is not None
    for sel, expect_clear in ((without, False), (with_term, True)):
        best = sel.best
        T_obj = np.stack([panda_tcp(panda, q) for q in best.q]) @ best.T_tcp_obj
        pen = _exact_penetration(panda, best.q, T_obj, wall)
        if expect_clear:
            assert pen < 0.005, f"the plan still goes {pen * 1000:.1f} mm into the wall"
            assert not any(v.startswith("scene") for v in best.violations)
        else:
            assert pen > 0.02, "the straight plan should go through the wall (test setup)"
    # the term is reported in the costs of the plan that had to avoid it
    assert "scene" in with_term.best.term_costs
    # the same occupancy check on a span of plan samples (compile reports the approach and
    # retreat lines with it): the straight plan is in the wall, the avoiding one is not
    from strep.optimize.robot import tcp_pose
    from strep.optimize.scene_collision import line_penetrations

    # retreat: the robot only (the held box is not checked on a line); the straight plan's
    # links clear the wall (the box goes through it, the exact meshes of the links do not
    # touch it), and clear a wall 30 cm tall they do not
    tall = (np.array([0.50, -0.1, 0.15]), np.array([0.015, 0.12, 0.15]))
    occ_tall = scene_occupancy(
        _scene(CAMERA, _render(CAMERA, [tall])[0]), exclude=None, table=TABLE
    )
    far = np.tile(np.eye(4), (len(without.best.q), 1, 1))
    far[:, :3, 3] = 5.0  # the held box out of the way: the links alone
    deep = {}
    for name, sel, o in (
        ("straight", without, occ),
        ("around", with_term, occ),
        ("straight, tall wall", without, occ_tall),
    ):
        q = sel.best.q
        tcp = np.stack([tcp_pose(panda, qi) for qi in q])
        rec = line_penetrations(panda, o, q, tcp, {"retreat": (0, len(q))}, settings=s)
        deep[name] = rec["retreat"]["scene_penetration_m"]
    assert _exact_penetration(panda, without.best.q, far, wall) == 0.0
    assert _exact_penetration(panda, without.best.q, far, tall) > 0.02
    assert deep["straight"] == 0.0 and deep["around"] == 0.0, deep
    assert deep["straight, tall wall"] > 0.02, deep
    # the voxel field alone (before the exact near-surface distance) saw the straight
    # plan's finger 2.6 mm in the wall its exact mesh clears
    voxel = OptimizerSettings(max_iterations=40, scene_exact_near=False)
    q = without.best.q
    tcp = np.stack([tcp_pose(panda, qi) for qi in q])
    rec = line_penetrations(panda, occ, q, tcp, {"retreat": (0, len(q))}, settings=voxel)
    assert rec["retreat"]["scene_penetration_m"] > 0.001


def panda_tcp(panda, q):
    from strep.optimize.robot import tcp_pose

    return tcp_pose(panda, q)


def test_the_grasped_object_does_not_block_its_own_grasp(panda) -> None:
    """The object's segment (dilated) is removed from the occupancy: the grasp is free.
    Left in, the object itself blocks the hand at knot 0 (the rule is what makes it free)."""
    T0 = _T0(z=HALF[2])
    obj = (T0[:3, 3], np.array(HALF))
    depth, who = _render(CAMERA, [obj])
    scene = _scene(CAMERA, depth)
    ref = placement_reference(T0, n_samples=60)
    grasp = top_grasps(T0, 1, height=0.0)[0]
    kw = dict(object_points_obj=POINTS, table_z=0.0, search_variants=False)
    free = scene_occupancy(scene, exclude=who == 0, table=TABLE)
    res = select_grasp(ref, [grasp], T0, occupancy=free, **kw).candidates[0]
    assert res.feasible, res.violations
    blocked = scene_occupancy(scene, exclude=None, table=TABLE)
    bad = select_grasp(ref, [grasp], T0, occupancy=blocked, **kw).candidates[0]
    assert any(v.startswith("scene:") for v in bad.violations), bad.violations


def test_only_a_bar_is_turned_about_its_axis() -> None:
    from strep.optimize.scene_variants import is_bar
    from strep.skill.models import GraspUncertainty

    def unc(width: float, along: list[float], ill: bool = False) -> GraspUncertainty:
        return GraspUncertainty(
            opening_sigma_deg=6.0,
            approach_sigma_deg=0.1,
            position_sigma_m=0.003,
            depth_noise_m=0.001,
            width_m=width,
            width_worst_m=width,
            jaw_margin_m=0.08 - width,
            along_m=along,
            ill_posed=ill,
        )

    assert is_bar(unc(0.014, [-0.03, 0.03]))  # a drawer handle
    assert not is_bar(unc(0.06, [-0.03, 0.03]))  # a bottle: thick across the jaws
    assert not is_bar(unc(0.014, [-0.01, 0.01]))  # a knob: short along the jaws
    assert not is_bar(unc(0.014, [-0.03, 0.03], ill=True))
    assert not is_bar(None)


def test_a_contact_plane_is_left_out_of_the_occupancy_but_the_rest_stays() -> None:
    """A raised board whose top is the skill's plane target: the sponge may press onto the
    top (the plane rule governs it), while the block beside it is still an obstacle."""
    board = (np.array([0.45, -0.1, 0.05]), np.array([0.12, 0.12, 0.05]))
    block = (np.array([0.45, 0.15, 0.08]), np.array([0.03, 0.03, 0.08]))
    depth, _ = _render(CAMERA, [board, block])
    top = TablePlane(point=np.array([0.45, -0.1, 0.10]), normal=np.array([0, 0, 1.0]), noise_m=5e-4)
    probe = np.array([[0.45, -0.1, 0.097], [0.45, 0.15, 0.12]])  # 3 mm into the top; in the block
    plain = scene_occupancy(_scene(CAMERA, depth), exclude=None, table=TABLE)
    contact = scene_occupancy(
        _scene(CAMERA, depth), exclude=None, table=TABLE, contact_planes=(top,)
    )
    phi_plain, _ = plain.distance(probe, gradient=False)
    phi_contact, _ = contact.distance(probe, gradient=False)
    assert phi_plain[0] < 0.0 and phi_contact[0] > 0.0
    assert phi_plain[1] < 0.0 and phi_contact[1] < 0.0
