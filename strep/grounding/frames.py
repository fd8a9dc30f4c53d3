"""Consistent manipulated-object frames across scenes (SPEC section 2, paper Sec. III.C).

Source: the object frame has its origin at the segmented point-cloud centroid and
axes parallel to the world axes. Deployment: the source frame carried over by the
object's source -> deployment registration, ``T_world_obj^d = T_dep_src T_world_obj^s``,
so an object axis means the same physical direction in both scenes.

``contact_offset_m`` is the distance along world z (the table normal) from the frame
origin down to the object's lowest point, used by the plane transfer rule (SPEC
section 5). The lowest 6 mm of an object resting on the table are removed with the
table by segmentation, so when the cloud's lowest points (2nd height percentile) lie
within 2.5 cm of the table plane the object is taken to rest on it and the offset is
measured to the table plane itself; otherwise it is measured to that percentile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.grounding.errors import GroundingError
from strep.grounding.lift import mask_points
from strep.grounding.match import DEFAULT_MATCHER, Matcher
from strep.grounding.memo import Memo, array_codec, digest, scene_digest
from strep.grounding.register import Registration, register_masks
from strep.grounding.segment import DEFAULT_SEGMENTER, Segmenter, segment_object
from strep.grounding.table import table_plane
from strep.interrupts import interrupts_deferred
from strep.scene import Scene
from strep.skill.models import ManipulatedCue

#: Object clouds handed on are subsampled to at most this many points.
MAX_POINTS = 2000
#: Lowest points closer than this to the table plane mean "resting on the table".
RESTING_GAP_M = 0.025


@dataclass(frozen=True)
class ObjectFrame:
    """An object's frame in one scene.

    ``T_world_obj`` (4, 4); ``points_obj`` (K <= 2000, 3) the segmented cloud in the
    object frame [m]; ``mask`` (H, W) bool segment; ``contact_offset_m`` distance along
    world z from the origin to the lowest point (>= 0 for an object above its contact).
    ``registration`` is set for a deployment frame.
    """

    T_world_obj: np.ndarray
    points_obj: np.ndarray
    mask: np.ndarray
    contact_offset_m: float
    registration: Registration | None = None

    @property
    def origin(self) -> np.ndarray:
        return self.T_world_obj[:3, 3].copy()


def object_cloud(scene: Scene, mask: np.ndarray, *, cue: str) -> np.ndarray:
    """World points (N, 3) of a mask with statistical outliers (flying pixels) removed.

    Statistical outlier removal (as PCL / open3d): a point goes when its mean distance to
    its 16 nearest neighbours exceeds the cloud's mean of that by 2.5 standard deviations.
    scipy's KD-tree does it without loading open3d on the compile path. Memoized by the
    scene's content and the mask (:mod:`strep.grounding.memo`): adapt, grasp grounding
    and a first compile's ground stage lift the same segment; a compile's prefetch child
    may have computed it ahead (:mod:`strep.grounding.prefetch`).
    """
    from scipy.spatial import cKDTree

    from strep.grounding import prefetch

    tag = scene_digest(scene)
    key = digest(tag, np.asarray(mask, dtype=bool))
    cached = _CLOUDS.get(key)
    if cached is not None:
        return cached
    ahead = prefetch.take(key)  # a compile's prefetch child computed it (cloud_job)
    if ahead is not prefetch.MISSING:
        return _CLOUDS.put(key, np.asarray(ahead), tag=tag)
    pts = mask_points(scene, mask)
    if len(pts) < 20:
        raise GroundingError(cue, f"only {len(pts)} depth points in the object segment")
    # the point itself and 16 neighbours; each query is independent of the others, so the
    # threads (``workers``) give the one-thread result bit for bit
    with interrupts_deferred():  # threads: Ctrl-C after they are joined
        dist, _ = cKDTree(pts).query(pts, k=17, workers=-1)
    mean_d = dist[:, 1:].mean(axis=1)
    keep = np.flatnonzero(mean_d <= mean_d.mean() + 2.5 * mean_d.std())
    return _CLOUDS.put(key, pts[keep] if len(keep) >= 20 else pts, tag=tag)


_CLOUDS = Memo(name="clouds", codec=array_codec())


def cloud_job(scene: Scene, mask: np.ndarray) -> tuple[str, np.ndarray]:
    """(key, cloud) of :func:`object_cloud` (the prefetch child's job,
    :mod:`strep.grounding.prefetch`; raises as it does)."""
    pts = object_cloud(scene, mask, cue="prefetch")
    return digest(scene_digest(scene), np.asarray(mask, dtype=bool)), pts


def subsample(points: np.ndarray, n: int = MAX_POINTS, *, seed: int = 0) -> np.ndarray:
    """At most ``n`` rows of ``points``, a seeded uniform random subset."""
    if len(points) <= n:
        return points
    idx = np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))
    return points[idx]


def contact_offset(scene: Scene, origin: np.ndarray, world_points: np.ndarray) -> float:
    """Distance along world z from ``origin`` to the object's lowest point (see module doc)."""
    plane = table_plane(scene)
    low = float(np.percentile(world_points[:, 2], 2.0))
    # height of the table plane below the origin (the plane is near-horizontal)
    n = plane.normal
    table_z = (
        plane.point[2]
        - (n[0] * (origin[0] - plane.point[0]) + n[1] * (origin[1] - plane.point[1])) / n[2]
    )
    if low - table_z < RESTING_GAP_M:
        low = table_z
    return float(origin[2] - low)


def frame_from_cloud(scene: Scene, mask: np.ndarray, *, cue: str) -> ObjectFrame:
    """Centroid + world-parallel axes of the segmented cloud of ``mask``."""
    pts = object_cloud(scene, mask, cue=cue)
    T = np.eye(4)
    T[:3, 3] = pts.mean(axis=0)
    return ObjectFrame(
        T_world_obj=T,
        points_obj=subsample(pts - T[:3, 3]),
        mask=mask,
        contact_offset_m=contact_offset(scene, T[:3, 3], pts),
    )


def object_frame(
    scene: Scene, cue: ManipulatedCue, *, segmenter: str | Segmenter = DEFAULT_SEGMENTER
) -> ObjectFrame:
    """The manipulated object's source frame: segmented-cloud centroid, world-parallel axes."""
    name = f"manipulated.box ({cue.label!r})"
    mask = segment_object(scene, cue.box, point=cue.point, segmenter=segmenter, cue=name)
    return frame_from_cloud(scene, mask, cue=name)


def deployment_object_frame(
    src_scene: Scene,
    src_cue: ManipulatedCue,
    dep_scene: Scene,
    dep_cue: ManipulatedCue,
    *,
    segmenter: str | Segmenter = DEFAULT_SEGMENTER,
    matcher: str | Matcher = DEFAULT_MATCHER,
) -> ObjectFrame:
    """The source object frame carried into the deployment scene by registration.

    ``T_world_obj^d = T_dep_src @ T_world_obj^s``; ``points_obj`` and
    ``contact_offset_m`` come from the deployment cloud expressed in that frame.
    """
    src = object_frame(src_scene, src_cue, segmenter=segmenter)
    name = f"deployment manipulated.box ({dep_cue.label!r})"
    dep_mask = segment_object(
        dep_scene, dep_cue.box, point=dep_cue.point, segmenter=segmenter, cue=name
    )
    reg = register_masks(
        src_scene, src.mask, dep_scene, dep_mask, label=dep_cue.label, matcher=matcher
    )
    return carry_frame(dep_scene, src.T_world_obj, reg, dep_mask, cue=name)


def carry_frame(
    dep_scene: Scene, T_world_src: np.ndarray, reg: Registration, dep_mask: np.ndarray, *, cue: str
) -> ObjectFrame:
    """Frame ``T_dep_src @ T_world_src`` with the deployment cloud of ``dep_mask`` in it."""
    T = reg.T_dep_src @ T_world_src
    pts = object_cloud(dep_scene, dep_mask, cue=cue)
    local = (pts - T[:3, 3]) @ T[:3, :3]
    return ObjectFrame(
        T_world_obj=T,
        points_obj=subsample(local),
        mask=dep_mask,
        contact_offset_m=contact_offset(dep_scene, T[:3, 3], pts),
        registration=reg,
    )
