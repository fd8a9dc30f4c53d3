"""Lifting VLM pixels and image regions to world points (paper Sec. III.C).

The first step of grounding: a cue pixel ``[u, v]`` (column, row) becomes a world
point through the scene's depth and camera. Real depth has holes (0 = no reading),
noise and flying pixels at depth edges, so a pixel is never lifted from its own
reading alone: :func:`lift_pixel` takes the median depth of the valid readings
nearest to it. World frame = ``panda_link0`` (z up), metres.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from strep.grounding.errors import GroundingError
from strep.grounding.memo import Memo, scene_digest
from strep.scene import Scene

#: How many of the nearest valid readings the median of :func:`lift_pixel` uses.
NEAREST_READINGS = 9


def check_pixel(scene: Scene, uv: Sequence[float] | np.ndarray, *, cue: str) -> np.ndarray:
    """``uv`` as a float (2,) array, or :class:`GroundingError` if malformed or off the image."""
    arr = np.asarray(uv, dtype=float).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise GroundingError(cue, f"a pixel must be [u, v], got {list(np.ravel(uv))}")
    cam = scene.camera
    u, v = np.rint(arr).astype(int)
    if not (0 <= u < cam.width and 0 <= v < cam.height):
        raise GroundingError(
            cue,
            f"pixel [{_fmt(arr[0])}, {_fmt(arr[1])}] is off the {cam.width}x{cam.height} image "
            f"(u in 0..{cam.width - 1}, v in 0..{cam.height - 1})",
        )
    return arr


def check_box(scene: Scene, box: Sequence[int] | np.ndarray, *, cue: str) -> tuple[int, ...]:
    """An inclusive box ``[u0, v0, u1, v1]`` clipped to the image; error if inverted or empty."""
    arr = np.asarray(box, dtype=float).reshape(-1)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise GroundingError(cue, f"a box must be [u0, v0, u1, v1], got {list(np.ravel(box))}")
    u0, v0, u1, v1 = (int(x) for x in np.rint(arr))
    if u1 < u0 or v1 < v0:
        raise GroundingError(cue, f"box [{u0}, {v0}, {u1}, {v1}] is inverted (need u0<=u1, v0<=v1)")
    cam = scene.camera
    cu0, cv0 = max(u0, 0), max(v0, 0)
    cu1, cv1 = min(u1, cam.width - 1), min(v1, cam.height - 1)
    if cu1 < cu0 or cv1 < cv0:
        raise GroundingError(
            cue, f"box [{u0}, {v0}, {u1}, {v1}] does not overlap the {cam.width}x{cam.height} image"
        )
    if (cu1 - cu0 + 1) * (cv1 - cv0 + 1) < 16:
        raise GroundingError(cue, f"box [{u0}, {v0}, {u1}, {v1}] is empty (fewer than 16 pixels)")
    return cu0, cv0, cu1, cv1


def lift_pixel(
    scene: Scene, uv: Sequence[float] | np.ndarray, *, cue: str, radius_px: int = 4
) -> np.ndarray:
    """World point (3,) [m] of pixel ``uv``.

    Depth = median of the (up to 9) valid readings nearest to the pixel within
    ``radius_px`` (Chebyshev window), so holes, noise and single flying pixels do not
    move the point; the pixel itself is back-projected at that depth. Raises
    :class:`GroundingError` naming ``cue`` when the pixel is off the image or no
    reading lies within the radius.
    """
    arr = check_pixel(scene, uv, cue=cue)
    z = pixel_depth(scene, arr, radius_px=radius_px)
    if z is None:
        raise GroundingError(
            cue,
            f"no depth reading within {radius_px} px of pixel [{_fmt(arr[0])}, {_fmt(arr[1])}] "
            "(a hole in the depth image)",
        )
    return np.asarray(scene.camera.pixels_to_world(arr, np.asarray(z)), dtype=float)


def pixel_depth(
    scene: Scene, uv: np.ndarray, *, radius_px: int = 4, mask: np.ndarray | None = None
) -> float | None:
    """Robust depth [m] at an in-image pixel: median of the nearest valid readings, or None.

    With ``mask`` (H, W) bool only readings inside the mask count (e.g. the object's
    own surface near an anchor at its silhouette edge).
    """
    h, w = scene.depth.shape
    u, v = (int(x) for x in np.rint(uv))
    r = int(radius_px)
    u0, u1, v0, v1 = max(u - r, 0), min(u + r, w - 1), max(v - r, 0), min(v + r, h - 1)
    win = scene.depth[v0 : v1 + 1, u0 : u1 + 1]
    ok = win > 0
    if mask is not None:
        ok &= mask[v0 : v1 + 1, u0 : u1 + 1]
    vv, uu = np.nonzero(ok)
    if vv.size == 0:
        return None
    d2 = (uu + u0 - uv[0]) ** 2 + (vv + v0 - uv[1]) ** 2
    nearest = np.argsort(d2, kind="stable")[:NEAREST_READINGS]
    return float(np.median(win[vv[nearest], uu[nearest]]))


def pixel_depths(
    scene: Scene, uv: np.ndarray, *, radius_px: int = 4, mask: np.ndarray | None = None
) -> np.ndarray:
    """:func:`pixel_depth` of many in-image pixels ``uv`` (N, 2) at once: depths (N,) [m],
    NaN where no valid reading is in reach. Bit for bit the same values: the window's
    readings in the same row-major order, the same stable nearest-first choice of at
    most ``NEAREST_READINGS``, their median in the depth's own dtype."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    h, w = scene.depth.shape
    r = int(radius_px)
    centre = np.rint(uv).astype(np.int64)
    dv, du = np.mgrid[-r : r + 1, -r : r + 1]
    rows = centre[:, 1, None] + dv.reshape(-1)  # (N, (2r+1)^2), row-major window order
    cols = centre[:, 0, None] + du.reshape(-1)
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    rc, cc = np.clip(rows, 0, h - 1), np.clip(cols, 0, w - 1)
    z = scene.depth[rc, cc]
    ok = inside & (z > 0)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)[rc, cc]
    d2 = (cols - uv[:, 0, None]) ** 2 + (rows - uv[:, 1, None]) ** 2
    order = np.argsort(np.where(ok, d2, np.inf), axis=1, kind="stable")[:, :NEAREST_READINGS]
    count = np.minimum(ok.sum(axis=1), NEAREST_READINGS)
    near = np.take_along_axis(np.where(ok, z, np.inf).astype(z.dtype), order, axis=1)
    near.sort(axis=1)
    k = np.arange(len(uv))
    lo = near[k, np.maximum(count - 1, 0) // 2]
    hi = near[k, np.maximum(count, 1) // 2]
    two = np.asarray(2, dtype=z.dtype)
    med = np.where(count % 2 == 1, lo, (lo + hi) / two)  # np.median: mean of the middle two
    return np.where(count > 0, med.astype(float), np.nan)


def lift_pixels(
    scene: Scene,
    uvs: Sequence[Sequence[float]] | np.ndarray,
    *,
    cue: str,
    label: str | None = None,
    radius_px: int = 4,
) -> np.ndarray:
    """Lift each pixel of a list to (N, 3); errors name it: ``target.surface[2] ('plate')``."""
    tag = "" if label is None else f" ({label!r})"
    return np.array(
        [
            lift_pixel(scene, uv, cue=f"{cue}[{i}]{tag}", radius_px=radius_px)
            for i, uv in enumerate(uvs)
        ]
    ).reshape(-1, 3)


def world_image(scene: Scene) -> np.ndarray:
    """(H, W, 3) world points of every pixel, NaN where there is no reading (cached per
    scene content, :func:`strep.grounding.memo.scene_digest`; callers must not write
    into it)."""
    key = scene_digest(scene)
    cached = _WORLD_CACHE.get(key)
    if cached is not None:
        return cached
    pts = scene.camera.depth_image_to_world(scene.depth)
    return _WORLD_CACHE.put(key, pts, tag=key)


_WORLD_CACHE = Memo(max_entries=8, copy=False)


def mask_points(scene: Scene, mask: np.ndarray) -> np.ndarray:
    """World points (N, 3) of the pixels of ``mask`` (H, W) that have a depth reading."""
    valid = np.asarray(mask, dtype=bool) & (scene.depth > 0)
    return world_image(scene)[valid]


def camera_position(scene: Scene) -> np.ndarray:
    """Camera centre in the world frame (3,)."""
    return scene.camera.T_wc[:3, 3].copy()


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:.1f}"
