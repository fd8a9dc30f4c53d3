"""The supporting table plane of a scene, estimated from its depth.

The largest near-horizontal plane (normal within 25 deg of world z) found by RANSAC
over the lifted depth image; its normal points up (+z, away from the table, toward
a camera above it). Segmentation removes it, the object frame measures its contact
offset against it, and grasp grounding rejects anchors on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.grounding.errors import GroundingError
from strep.grounding.fitting import fit_plane_ransac, robust_noise_m
from strep.grounding.lift import world_image
from strep.grounding.memo import Memo, scene_digest
from strep.scene import Scene

#: Hypotheses farther than this from world z are not the table.
MAX_TABLE_TILT_DEG = 25.0
_SAMPLE = 30000


@dataclass(frozen=True)
class TablePlane:
    """Table plane in the world: ``point`` (3,), upward unit ``normal`` (3,), ``noise_m``.

    ``noise_m`` is the robust standard deviation of the depth points about the plane,
    a per-scene estimate of depth noise used to scale thresholds.
    """

    point: np.ndarray
    normal: np.ndarray
    noise_m: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height [m] of world points above the plane (along the upward normal)."""
        return (np.asarray(points) - self.point) @ self.normal


def table_plane(scene: Scene) -> TablePlane:
    """The scene's :class:`TablePlane` (cached per scene content:
    :func:`strep.grounding.memo.scene_digest`, so a scene loaded again reuses it)."""
    key = scene_digest(scene)
    cached = _CACHE.get(key)
    if cached is not None:
        return cached
    pts = world_image(scene)[scene.depth > 0]
    if len(pts) < 100:
        raise GroundingError("scene", f"{scene.path}: too few depth readings to find the table")
    rng = np.random.default_rng(0)
    if len(pts) > _SAMPLE:
        pts = pts[rng.choice(len(pts), _SAMPLE, replace=False)]
    up = np.array([0.0, 0.0, 1.0])
    try:
        fit = fit_plane_ransac(
            pts, threshold=0.01, iterations=300, up=up, max_tilt_deg=MAX_TABLE_TILT_DEG
        )
    except ValueError:
        raise GroundingError(
            "scene", f"{scene.path}: no near-horizontal supporting plane in the depth"
        ) from None
    normal = fit.normal if fit.normal[2] > 0 else -fit.normal
    res = (pts[fit.inliers] - fit.point) @ normal
    # refit with a threshold scaled to the measured noise (tighter where depth is clean)
    noise = max(robust_noise_m(res), 5e-4)
    point = fit.point + normal * float(np.median(res))
    plane = TablePlane(point=point, normal=normal, noise_m=noise)
    return _CACHE.put(key, plane, tag=key)


def _encode(plane: TablePlane) -> list[np.ndarray]:
    return [plane.point, plane.normal, np.array(plane.noise_m)]


def _decode(arrays: list[np.ndarray]) -> TablePlane:
    return TablePlane(point=arrays[0], normal=arrays[1], noise_m=float(arrays[2]))


#: a TablePlane is not written into: no copies
_CACHE = Memo(copy=False, name="table", codec=(_encode, _decode))


def estimate_table_plane(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(point (3,), upward unit normal (3,)) of the supporting table plane, world frame."""
    plane = table_plane(scene)
    return plane.point.copy(), plane.normal.copy()
