"""A conservative occupancy of the deployment scene from its RGB-D only, as a distance field.

The optimizer's scene-collision term (:mod:`strep.optimize.scene_collision`) keeps the
robot's link spheres and the held object away from everything the deployment camera sees
except the table (handled by the table term) and the manipulated object (grasped, moving
with the hand). No model of the scene's bodies is used: the depth image is all there is.

Rules (frames: world = Panda base, metres):

1. **Surfaces.** Every depth pixel with a reading is back-projected. Removed: pixels of
   the manipulated object's segment dilated by ``exclude_dilate_px`` (segmentation
   leaves a rim, and the fingers close on the object); points lower than ``table_band_m``
   above the table plane (the table term owns the table; the band is ``max(1 cm, 4 x the
   plane's depth noise)``); points outside the workspace box ``WORKSPACE`` (beyond the
   Panda's reach nothing can collide).
2. **Occlusion.** A depth reading occludes what lies behind it, so the segment of each
   pixel's ray from the surface to ``shadow_m`` behind it (stopping at the table) is
   occupied too. A surface seen from the front is therefore a slab at least
   ``shadow_m`` thick: a sphere that gets through the visible face is pushed back out
   toward the camera, never deeper. Space farther behind and space no pixel sees stay
   free: treating all unseen space as occupied would make the space behind every object
   (where grasps reach) infeasible. The manipulated object's pixels occlude nothing.
3. **Depth holes.** Pixels without a reading (0, NaN, inf) carry no information. A hole
   of at most ``hole_fill_px`` pixels to the nearest reading takes the *nearest* (the
   smallest) depth around it, i.e. the surface is assumed to continue (conservative);
   larger holes stay free and are counted in ``unknown_fraction``.
4. **Distance field.** The occupied points are voxelised at ``voxel_m``; the Euclidean
   distance transforms of the grid and its complement (``scipy.ndimage``) give a signed
   distance at voxel centres (positive outside, negative inside), lowered by half a voxel
   diagonal so that it never exceeds the distance to the points themselves
   (conservative by at most one voxel diagonal). Queries interpolate trilinearly; the
   gradient is the interpolant's exact derivative. The grid spans the points plus
   ``PAD_M``; outside it the distance is the boundary value plus the distance to the
   grid, which exceeds ``PAD_M`` and so never matters to a centimetre margin.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from strep.grounding.errors import GroundingError
from strep.grounding.table import TablePlane
from strep.scene import Scene

#: Workspace box in the world (Panda base frame), m: [[x_lo, y_lo, z_lo], [x_hi, y_hi, z_hi]].
WORKSPACE = np.array([[-0.6, -1.1, -0.2], [1.3, 1.1, 1.4]])
#: Grid padding around the occupied points, m (queries outside read >= this).
PAD_M = 0.12
#: At most this many voxels (the voxel grows when the scene is larger).
MAX_VOXELS = 4_000_000


@dataclass(frozen=True)
class SceneOccupancy:
    """Signed distance field of the scene's occupancy on a regular grid.

    ``origin`` (3,) world position of voxel (0, 0, 0)'s centre, m; ``voxel_m`` edge, m;
    ``sdf`` (nx, ny, nz) float signed distance at voxel centres, m (negative inside);
    ``n_points`` surface points used; ``unknown_fraction`` of the workspace pixels with
    no depth reading after hole filling; ``points`` (N, 3) the occupied voxel centres
    (for plots and the plan stage's line checks); ``cloud`` (M, 3) the occupied points
    themselves, before voxelisation (the readings and their occlusion samples: the scene
    term's exact near-surface distance, :mod:`strep.optimize.scene_distance`).
    """

    origin: np.ndarray
    voxel_m: float
    sdf: np.ndarray
    n_points: int
    unknown_fraction: float
    points: np.ndarray
    cloud: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def shape(self) -> tuple[int, int, int]:
        nx, ny, nz = self.sdf.shape
        return int(nx), int(ny), int(nz)

    @functools.cached_property
    def _flat(self) -> np.ndarray:
        """``sdf`` as a flat C-order array (for the corner look-ups of :meth:`distance`)."""
        return np.ascontiguousarray(self.sdf, dtype=float).ravel()

    @functools.cached_property
    def lipschitz(self) -> float:
        """A Lipschitz constant of :meth:`distance` (dimensionless, m per m): how fast the
        field can change between two points, so ``distance(p) >= distance(c) - L |p - c|``.

        The field is continuous and piecewise polynomial, so L is the largest norm of its
        gradient. Inside the grid the trilinear interpolant's partial derivative along an
        axis is a convex combination of the grid's differences along that axis over one
        voxel: at most ``La`` (the largest grid difference along axis a per metre: 1 for a
        distance transform), so the gradient is at most ``sqrt(S)``, S = Lx^2 + Ly^2 +
        Lz^2. Outside the grid, along each clamped axis the interpolant is constant and
        the distance to the grid's box adds a unit vector lying in the clamped axes: the
        two parts are orthogonal, so the gradient's square is at most S - La^2 + 1 for a
        clamped axis a. L = sqrt(max(S, S - min_a La^2 + 1)) (sqrt(3) for a distance
        transform; inf when the field is not finite).
        """
        g = self.sdf
        sq = [
            (float(np.max(np.abs(np.diff(g, axis=a)), initial=0.0)) / self.voxel_m) ** 2
            for a in range(3)
        ]
        S = sum(sq)
        L = float(np.sqrt(max(S, S - min(sq) + 1.0)))
        return L if np.isfinite(L) and np.all(np.isfinite(g)) else float("inf")

    @functools.cached_property
    def _grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per axis as (3, 1) columns: the first and last voxel centre (m), the largest
        cell index and the flat-index stride; (8, 1) the flat offsets of a cell's corners
        from its first, in the order 000, 010, 001, 011, 100, 110, 101, 111 (xyz): the
        x pairs are rows [:4] and [4:], then the y pairs of those [0::2] and [1::2]."""
        n = np.array(self.shape)
        lo = np.asarray(self.origin, dtype=float).reshape(3, 1)
        hi = lo + (n.reshape(3, 1) - 1) * self.voxel_m
        stride = np.array([n[1] * n[2], n[2], 1])
        dx, dy, dz = stride * (n >= 2)  # a single-voxel axis: both corners the same
        off = np.array([0, dy, dz, dy + dz, dx, dx + dy, dx + dz, dx + dy + dz])
        return lo, hi, np.maximum(n - 2, 0).reshape(3, 1), stride.reshape(3, 1), off[:, None]

    def distance(self, p: np.ndarray, *, gradient: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (N,) m and its gradient (N, 3) at world points ``p`` (N, 3).

        Trilinear interpolation of the voxel-centre values; the gradient is exact for
        the interpolant (zeros when ``gradient`` is False). Computed on (3, N) and (8, N)
        arrays, one numpy call per step for all axes or corners: each value is the same,
        bit for bit, as per axis and per corner.
        """
        p = np.asarray(p, dtype=float).reshape(-1, 3)
        v = self.voxel_m
        lo, hi, top, stride, off = self._grid
        P = np.ascontiguousarray(p.T)  # (3, N)
        pc = np.minimum(np.maximum(P, lo), hi)  # = np.clip(p, origin, hi)
        u = (pc - lo) / v
        # u >= 0 (pc >= lo), so truncation is floor (NaN: the lower clamp, as before)
        i = np.minimum(np.maximum(u.astype(int), 0), top)
        # u - i >= 0 (pc >= lo, i <= floor(u)); the upper clamp catches u just above the
        # last cell's far face (hi - lo rounded)
        f = np.minimum(u - i, 1.0)
        o = P - pc
        ox, oy, oz = o
        # = np.linalg.norm(out, axis=1); every point in the grid (the usual case): all 0
        outside = np.sqrt(ox * ox + oy * oy + oz * oz) if o.any() else np.zeros(1)
        # the cell's corners at flat index ((x0 + i) ny + y0 + j) nz + z0 + k
        c = self._flat.take((i[0] * stride[0] + i[1] * stride[1]) + i[2] + off)  # (8, N)
        fx, fy, fz = f
        ex = c[4:] - c[:4]  # x differences of the y-z corners 00, 10, 01, 11
        cx = np.multiply(ex, fx)
        cx += c[:4]  # c00, c10, c01, c11 (= c[:4] + ex * fx)
        ey = cx[1::2] - cx[0::2]  # c10 - c00, c11 - c01
        c01 = np.multiply(ey, fy)
        c01 += cx[0::2]
        c0, c1 = c01
        gz = c1 - c0
        d = np.multiply(gz, fz)
        d += c0
        d += outside  # = c0 + gz * fz + outside
        grad = np.zeros(p.shape)
        if gradient:
            gx = (
                (1 - fy) * (1 - fz) * ex[0]
                + fy * (1 - fz) * ex[1]
                + (1 - fy) * fz * ex[2]
                + fy * fz * ex[3]
            )
            gy = (1 - fz) * ey[0] + fz * ey[1]
            # clamped axes: the interpolant is constant there, the distance to the grid grows
            grad[:, 0] = gx / v * (ox == 0.0)
            grad[:, 1] = gy / v * (oy == 0.0)
            grad[:, 2] = gz / v * (oz == 0.0)
            beyond = outside > 0.0
            if np.any(beyond):
                grad[beyond] += o[:, beyond].T / outside[beyond, None]
        return d, grad


def distance_field(
    points: np.ndarray, *, voxel_m: float = 0.01, unknown_fraction: float = 0.0
) -> SceneOccupancy:
    """The :class:`SceneOccupancy` of world points (N, 3) (rule 4 of the module docstring).

    With no points the field is +inf-free and everywhere ``PAD_M`` or more (an empty scene).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if voxel_m <= 0 or not np.isfinite(voxel_m):
        raise ValueError(f"distance_field: voxel_m must be positive, got {voxel_m}")
    if pts.shape[0] == 0:
        sdf = np.full((2, 2, 2), PAD_M, dtype=float)
        return SceneOccupancy(
            np.zeros(3), float(voxel_m), sdf, 0, float(unknown_fraction), np.zeros((0, 3))
        )
    lo = pts.min(axis=0) - PAD_M
    hi = pts.max(axis=0) + PAD_M
    v = float(voxel_m)
    while np.prod(np.ceil((hi - lo) / v) + 1) > MAX_VOXELS:
        v *= 1.25
    n = (np.ceil((hi - lo) / v) + 1).astype(int)
    idx = np.clip(np.round((pts - lo) / v).astype(int), 0, n - 1)
    occ = np.zeros(tuple(n), dtype=bool)
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    # voxel-centre distances, made conservative: a point lies within half a voxel
    # diagonal of its voxel's centre. Free voxels: outside * v - half_diag; occupied ones:
    # -(inside * v - v) - half_diag (the same operations as on whole grids, elementwise)
    half_diag = 0.5 * np.sqrt(3.0) * v
    sdf = _edt(~occ)
    sdf *= v
    sdf -= half_diag
    cells = np.argwhere(occ)
    inside = _inside_edt_at(occ, idx, cells) * v
    inside -= v
    sdf[tuple(cells.T)] = -inside - half_diag
    centres = lo + cells * v
    return SceneOccupancy(lo, v, sdf, int(pts.shape[0]), float(unknown_fraction), centres, pts)


def _squared_distances(ft: np.ndarray, cells: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
    """Squared distances (int32, voxels^2) from voxels to their feature voxels ``ft``
    (``(ndim, *shape)`` int32, scipy's feature transform); at the voxels ``cells`` (a tuple
    of index arrays) only, or on the whole grid. Integers: exact, whatever the order."""
    shape = ft.shape[1:]
    d2: np.ndarray | None = None
    for a in range(len(shape)):
        if cells is None:
            along = np.arange(shape[a], dtype=np.int32).reshape(
                [-1 if b == a else 1 for b in range(len(shape))]
            )
            diff = ft[a] - along
        else:
            diff = ft[a][cells] - cells[a].astype(np.int32)
        diff *= diff
        d2 = diff if d2 is None else np.add(d2, diff, out=d2)
    assert d2 is not None
    return d2


def _edt(mask: np.ndarray) -> np.ndarray:
    """``scipy.ndimage.distance_transform_edt(mask)`` (float64, voxels), bit for bit:
    scipy's feature transform, then the squared distances summed in integers (exact, as
    scipy's float64 sums of squared integers are) and one ``sqrt``; fewer passes over the
    grid than scipy's own distances."""
    from scipy.ndimage import distance_transform_edt

    ft = distance_transform_edt(mask, return_distances=False, return_indices=True)
    return np.sqrt(_squared_distances(ft), dtype=np.float64)


def _inside_edt_at(occ: np.ndarray, idx: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """``distance_transform_edt(occ)[tuple(cells.T)]`` (voxels) at the occupied voxels
    ``cells`` (K, 3), computed on the occupied voxels' bounding box grown by one free
    layer when that fits in the grid (``idx`` (N, 3) the occupied voxel indices): the
    nearest free voxel of an occupied one is then always in the box (clamping a voxel
    outside onto the box's free layer does not lengthen its distance), so the result is
    the same, on a smaller grid."""
    from scipy.ndimage import distance_transform_edt

    lo = idx.min(axis=0) - 1
    hi = idx.max(axis=0) + 2
    if np.any(lo < 0) or np.any(hi > np.array(occ.shape)):
        lo, hi = np.zeros(3, dtype=int), np.array(occ.shape)
    box = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
    ft = distance_transform_edt(occ[box], return_distances=False, return_indices=True)
    local = tuple((cells - lo).T)
    return np.sqrt(_squared_distances(ft, local), dtype=np.float64)


def _fill_small_holes(depth: np.ndarray, radius_px: int) -> tuple[np.ndarray, np.ndarray]:
    """(depth with holes of at most ``radius_px`` to a reading set to the nearest (smallest)
    depth around them, the mask of pixels still without a reading)."""
    from scipy.ndimage import grey_erosion

    d = np.asarray(depth, dtype=float)
    valid = np.isfinite(d) & (d > 0)
    if radius_px <= 0 or valid.all():
        return np.where(valid, d, 0.0), ~valid
    big = np.where(valid, d, np.inf)
    size = 2 * radius_px + 1
    nearest = grey_erosion(big, size=(size, size), mode="nearest")
    fill = ~valid & np.isfinite(nearest)
    out = np.where(valid, d, np.where(fill, nearest, 0.0))
    return out, ~(valid | fill)


def scene_occupancy(
    scene: Scene,
    *,
    exclude: np.ndarray | None,
    table: TablePlane | None,
    exclude_dilate_px: int = 6,
    shadow_m: float = 0.06,
    hole_fill_px: int = 2,
    voxel_m: float = 0.01,
    table_band_m: float | None = None,
    contact_planes: tuple[TablePlane, ...] = (),
) -> SceneOccupancy:
    """The scene's conservative occupancy minus ``exclude`` (H, W) bool (the manipulated
    object's segment) and minus the ``table`` plane; rules in the module docstring.

    ``contact_planes`` are surfaces the skill is meant to touch (a plane target: the board
    a sponge wipes): their readings within the table's band (at least 1 cm) of the plane
    are left out as the table's are, since the plane rule's press depth, not the obstacle
    term, governs the contact face there.

    Raises :class:`GroundingError` when the depth image and the exclusion mask disagree
    in shape.
    """
    from scipy.ndimage import binary_dilation

    depth = np.asarray(scene.depth)
    H, W = depth.shape
    if exclude is not None and np.asarray(exclude).shape != (H, W):
        raise GroundingError(
            "occupancy", f"exclusion mask {np.asarray(exclude).shape} != depth {(H, W)}"
        )
    filled, unknown = _fill_small_holes(depth, hole_fill_px)
    keep = filled > 0
    if exclude is not None and exclude_dilate_px > 0:
        grown = binary_dilation(np.asarray(exclude, bool), iterations=exclude_dilate_px)
        keep &= ~grown
        unknown &= ~grown
    elif exclude is not None:
        keep &= ~np.asarray(exclude, bool)
    cam = scene.camera
    # every second pixel in each direction: a few mm apart at a metre, far below a voxel
    keep[1::2, :] = False
    keep[:, 1::2] = False
    v, u = np.nonzero(keep)
    d = filled[v, u]
    uv = np.stack([u, v], axis=1).astype(float)
    surf = cam.pixels_to_world(uv, d)
    origin = cam.T_wc[:3, 3]
    ray = surf - origin
    ray /= np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)
    band = table_band_m
    if band is None:
        band = max(0.01, 4.0 * table.noise_m) if table is not None else 0.0
    in_ws = np.all((surf >= WORKSPACE[0]) & (surf <= WORKSPACE[1]), axis=1)
    if table is not None:
        in_ws &= table.height(surf) >= band
    for plane in contact_planes:
        in_ws &= np.abs(plane.height(surf)) >= max(band, 0.01)
    surf, ray = surf[in_ws], ray[in_ws]
    # rule 2: the ray behind each reading, sampled at half a voxel, up to the table
    steps = np.arange(1, int(np.ceil(shadow_m / (0.5 * voxel_m))) + 1) * 0.5 * voxel_m
    steps = steps[steps <= shadow_m]
    behind = surf[:, None, :] + ray[:, None, :] * steps[None, :, None]
    if table is not None:
        behind = behind[table.height(behind.reshape(-1, 3)).reshape(behind.shape[:2]) >= 0.0]
    pts = np.concatenate([surf, behind.reshape(-1, 3)])
    frac = float(np.count_nonzero(unknown)) / float(H * W)
    return distance_field(pts, voxel_m=voxel_m, unknown_fraction=frac)


def contact_planes(geometry: Any, target: Any, table: TablePlane) -> tuple[TablePlane, ...]:
    """The surface a surface-contact target's held object is meant to touch (world frame;
    ``plane`` targets): ``target`` a binding's target (``point``, ``normal``), the noise
    that of the ``table``; empty for other geometries."""
    from strep.skill.geometries import get as get_geometry

    if not get_geometry(geometry).surface_contact:
        return ()
    if target.point is None or target.normal is None:
        return ()
    n = np.asarray(target.normal, float)
    return (TablePlane(np.asarray(target.point, float), n / np.linalg.norm(n), table.noise_m),)
