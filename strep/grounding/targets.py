"""Target geometry Gamma_g from VLM cues and RGB-D (paper Sec. III.C, C_g).

* ``point``: the target pixel back-projected (robust depth, :func:`lift_pixel`).
* ``point_normal``: a plane fitted (RANSAC + least squares) to the lifted
  neighbourhood of the surface pixels — their convex hull grown by 3 px — gives the
  normal, oriented toward the camera (for a table-top target: up, away from the
  table); the position is the lifted ``point`` cue if given, else the centroid of
  the surface region the lifted pixels outline (area centroid of their hull in the
  plane, :func:`region_centroid`), on that plane.
* ``plane``: the same robust fit over the surface region; the reference point is the
  plane point nearest the centroid of that region.
* ``axis``: a RANSAC/PCA line through the lifted ``along`` pixels, its sign from the
  first to the last along pixel; the origin is the lifted origin pixel projected
  onto the line.
* ``full_6D_pose``: the target is segmented (box, + point if given); its frame has
  the cloud centroid as origin and world-parallel axes (not PCA: PCA axes flip sign
  and swap on symmetric shapes, world-parallel axes follow the object-frame
  convention of SPEC section 2). In a deployment scene the source frame is carried
  over by registration (:func:`ground_target_pair`).

All results are world-frame numpy :class:`~strep.geometry.target.Target`.
:func:`ground_target` dispatches to the geometry's module (``strep.skill.geometries``),
which calls the grounding functions here (``ground_point``, ``ground_surface``,
``ground_axis``, ``ground_frame``, ``ground_frame_pair``).
"""

from __future__ import annotations

import cv2
import numpy as np

from strep.geometry.target import Target
from strep.grounding.errors import GroundingError
from strep.grounding.fitting import fit_line_ransac, fit_plane_ransac
from strep.grounding.frames import frame_from_cloud
from strep.grounding.lift import camera_position, check_pixel, lift_pixel, lift_pixels, mask_points
from strep.grounding.match import DEFAULT_MATCHER, Matcher
from strep.grounding.register import register_masks
from strep.grounding.segment import DEFAULT_SEGMENTER, Segmenter, segment_object
from strep.grounding.table import table_plane
from strep.scene import Scene
from strep.skill.geometries import get as get_geometry
from strep.skill.models import TargetCue

#: The surface region is the hull of the surface pixels grown by this many pixels.
SURFACE_PAD_PX = 3
#: Fewer lifted points than this in the surface region: grow it further.
MIN_SURFACE_POINTS = 40


def ground_target(
    scene: Scene,
    geometry: str,
    cue: TargetCue,
    *,
    segmenter: str | Segmenter = DEFAULT_SEGMENTER,
) -> Target:
    """Gamma_g of one scene from the target cue: the geometry's own grounding
    (``strep.skill.geometries``; the module docstring lists the bundled ones)."""
    return get_geometry(geometry).ground(scene, cue, segmenter=segmenter)


def ground_target_pair(
    src_scene: Scene,
    src_cue: TargetCue,
    dep_scene: Scene,
    dep_cue: TargetCue,
    geometry: str,
    *,
    segmenter: str | Segmenter = DEFAULT_SEGMENTER,
    matcher: str | Matcher = DEFAULT_MATCHER,
) -> tuple[Target, Target]:
    """(Gamma_g^s, Gamma_g^d). For ``full_6D_pose`` T_g^d = T_dep_src T_g^s (registration)."""
    return get_geometry(geometry).ground_pair(
        src_scene, src_cue, dep_scene, dep_cue, segmenter=segmenter, matcher=matcher
    )


def ground_deployment_target(
    src_scene: Scene,
    src_cue: TargetCue,
    dep_scene: Scene,
    dep_cue: TargetCue,
    geometry: str,
    *,
    segmenter: str | Segmenter = DEFAULT_SEGMENTER,
    matcher: str | Matcher = DEFAULT_MATCHER,
) -> Target:
    """Gamma_g^d alone (the source scene is used only where g carries a source frame over)."""
    return get_geometry(geometry).ground_deployment(
        src_scene, src_cue, dep_scene, dep_cue, segmenter=segmenter, matcher=matcher
    )


def ground_point(scene: Scene, kind: str, cue: TargetCue) -> Target:
    """A ``point`` target: the lifted target pixel."""
    label = cue.label
    if cue.point is None:
        raise GroundingError(f"target.point ({label!r})", f"missing: geometry {kind} needs it")
    return Target(kind, point=lift_pixel(scene, cue.point, cue=f"target.point ({label!r})"))


def ground_frame(
    scene: Scene, kind: str, cue: TargetCue, *, segmenter: str | Segmenter = DEFAULT_SEGMENTER
) -> Target:
    """A frame target: the segmented target's cloud centroid, world-parallel axes."""
    name = f"target.box ({cue.label!r})"
    mask = segment_object(scene, cue.box, point=cue.point, segmenter=segmenter, cue=name)
    return Target(kind, pose=frame_from_cloud(scene, mask, cue=name).T_world_obj)


def ground_frame_pair(
    src_scene: Scene,
    src_cue: TargetCue,
    dep_scene: Scene,
    dep_cue: TargetCue,
    kind: str,
    *,
    segmenter: str | Segmenter = DEFAULT_SEGMENTER,
    matcher: str | Matcher = DEFAULT_MATCHER,
) -> tuple[Target, Target]:
    """(T_g^s, T_g^d = T_dep_src T_g^s): the source frame carried over by registration."""
    src_name, dep_name = (
        f"target.box ({src_cue.label!r})",
        f"deployment target.box ({dep_cue.label!r})",
    )
    src_mask = segment_object(
        src_scene, src_cue.box, point=src_cue.point, segmenter=segmenter, cue=src_name
    )
    dep_mask = segment_object(
        dep_scene, dep_cue.box, point=dep_cue.point, segmenter=segmenter, cue=dep_name
    )
    T_src = frame_from_cloud(src_scene, src_mask, cue=src_name).T_world_obj
    reg = register_masks(
        src_scene, src_mask, dep_scene, dep_mask, label=dep_cue.label, matcher=matcher
    )
    return Target(kind, pose=T_src), Target(kind, pose=reg.T_dep_src @ T_src)


def surface_region(scene: Scene, pixels: np.ndarray, *, pad_px: int) -> np.ndarray:
    """(H, W) bool: convex hull of ``pixels`` (N, 2) [u, v] grown by ``pad_px``."""
    mask: np.ndarray = np.zeros(scene.depth.shape, np.uint8)
    hull = cv2.convexHull(np.rint(pixels).astype(np.int32).reshape(-1, 1, 2))
    cv2.fillConvexPoly(mask, hull, 1)
    if pad_px > 0:
        k = 2 * pad_px + 1
        mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    return mask.astype(bool)


def fit_surface(
    scene: Scene, pixels: np.ndarray, *, cue: str, pad_px: int = SURFACE_PAD_PX
) -> tuple[np.ndarray, np.ndarray]:
    """Robust plane (point, unit normal toward the camera) over the surface region of pixels."""
    pts = np.zeros((0, 3))
    for pad in (pad_px, 2 * pad_px + 2, 4 * pad_px + 6):
        pts = mask_points(scene, surface_region(scene, pixels, pad_px=pad))
        if len(pts) >= MIN_SURFACE_POINTS:
            break
    if len(pts) < 3:
        raise GroundingError(cue, "no depth readings in the surface region around the pixels")
    noise = table_plane(scene).noise_m
    fit = fit_plane_ransac(pts, threshold=max(0.003, 3.0 * noise), iterations=300)
    if fit.inliers.sum() < 3:
        raise GroundingError(cue, "the surface region has no consistent plane")
    n = fit.normal
    if float(n @ (camera_position(scene) - fit.point)) < 0:
        n = -n
    return fit.point, n


def _check_surface_pixels(scene: Scene, surface: list[list[int]] | None, cue: str) -> np.ndarray:
    if surface is None or len(surface) < 3:
        got = 0 if surface is None else len(surface)
        raise GroundingError(cue, f"needs at least 3 surface pixels, got {got}")
    px = np.array([check_pixel(scene, uv, cue=f"{cue}[{i}]") for i, uv in enumerate(surface)])
    uniq = np.unique(np.rint(px), axis=0)
    if len(uniq) < 3:
        raise GroundingError(cue, f"needs at least 3 distinct surface pixels, got {len(uniq)}")
    s = np.linalg.svd(uniq - uniq.mean(axis=0), compute_uv=False)
    if s[1] / np.sqrt(len(uniq)) < 0.75:
        raise GroundingError(
            cue, "the surface pixels are collinear; they must span an area of the surface"
        )
    return px


def ground_surface(scene: Scene, kind: str, cue: TargetCue, *, anchor_cue: bool) -> Target:
    """A surface target (point, normal): the robust plane over the surface region; its
    point the plane point nearest the lifted ``point`` cue (``anchor_cue`` and a point
    given) or the region's centroid."""
    name = f"target.surface ({cue.label!r})"
    px = _check_surface_pixels(scene, cue.surface, name)
    lifted = lift_pixels(scene, px, cue="target.surface", label=cue.label)
    point, normal = fit_surface(scene, px, cue=name)
    if anchor_cue and cue.point is not None:
        anchor = lift_pixel(scene, cue.point, cue=f"target.point ({cue.label!r})")
    else:
        anchor = region_centroid(lifted, point, normal)
    # the plane point nearest the anchor: p = a - n n^T (a - p0)
    p = anchor - normal * float(normal @ (anchor - point))
    return Target(kind, point=p, normal=normal)


def region_centroid(lifted: np.ndarray, point: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Centroid of the surface region the lifted pixels outline, in the fitted plane.

    The area centroid of their convex hull (projected into the plane), not the mean of
    the pixels: a VLM spreads surface pixels over the region, often toward its rim, and
    their mean moves with that choice while the region's centre does not. Three pixels
    (a triangle) or a degenerate hull give the mean.
    """
    a = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    rel = lifted - point
    xy = np.stack([rel @ a, rel @ b], axis=1)
    mean = point + a * xy[:, 0].mean() + b * xy[:, 1].mean()
    if len(xy) < 4:
        return mean
    hull = cv2.convexHull(xy.astype(np.float32)).reshape(-1, 2).astype(float)
    x, y = hull[:, 0], hull[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = 0.5 * cross.sum()
    if abs(area) < 1e-8:
        return mean
    cx = float(((x + np.roll(x, -1)) * cross).sum() / (6 * area))
    cy = float(((y + np.roll(y, -1)) * cross).sum() / (6 * area))
    return point + a * cx + b * cy


def ground_axis(scene: Scene, kind: str, cue: TargetCue) -> Target:
    """An axis target (origin as ``point``, unit ``direction``): a robust line through the
    lifted along pixels, its sign first -> last, the origin pixel projected onto it."""
    name = f"target.axis ({cue.label!r})"
    if cue.axis is None:
        raise GroundingError(
            name, f"missing: geometry {kind} needs {{along: [...], origin: [u, v]}}"
        )
    if len(cue.axis.along) < 2:
        raise GroundingError(f"target.axis.along ({cue.label!r})", "needs at least 2 pixels")
    along = lift_pixels(scene, cue.axis.along, cue="target.axis.along", label=cue.label)
    origin = lift_pixel(scene, cue.axis.origin, cue=f"target.axis.origin ({cue.label!r})")
    if np.linalg.norm(along[-1] - along[0]) < 0.01:
        raise GroundingError(
            f"target.axis.along ({cue.label!r})",
            "the first and last along pixels lift to points less than 1 cm apart",
        )
    noise = table_plane(scene).noise_m
    line = fit_line_ransac(along, threshold=max(0.008, 4.0 * noise))
    d = line.direction
    if float(d @ (along[-1] - along[0])) < 0:  # sign: first -> last along pixel
        d = -d
    o = line.point + d * float(d @ (origin - line.point))
    return Target(kind, point=o, direction=d)
