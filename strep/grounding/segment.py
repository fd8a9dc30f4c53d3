"""Object segmentation seam: a ``Segmenter`` protocol, a registry, a classical default.

The paper segments objects with SAM2 (Sec. III.C). Learned backends cannot always
run, so segmentation is a seam shaped like qpsolvers' backends: every backend is a
callable object with one signature, registered by name at import (optional ones
inside ``try/except ImportError``). ``box_depth`` is the classical default:

1. the VLM box, clipped to the image;
2. remove the supporting table plane (scene RANSAC plane, :mod:`strep.grounding.table`):
   keep pixels higher above it than ``max(6 mm, 4 sigma)`` of the measured depth noise;
3. cut at depth discontinuities (neighbouring readings differing by more than
   ``1.5 cm + 2 %`` of depth) and keep the 4-connected component at the cue point
   (without a point, the largest component);
4. grow it back over the cut edge pixels and fill enclosed depth holes;
5. optionally refine with colour (OpenCV GrabCut), never adding pixels whose depth
   lies on the table.

The result is an (H, W) bool mask in the pixel grid of the scene.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from strep.backends import Backends
from strep.grounding.errors import GroundingError
from strep.grounding.fitting import fit_plane_ransac
from strep.grounding.lift import check_box, check_pixel, world_image
from strep.grounding.memo import Memo, array_codec, digest, scene_digest
from strep.grounding.table import TablePlane, table_plane
from strep.scene import Scene


@runtime_checkable
class Segmenter(Protocol):
    """Segments one object: ``box`` inclusive ``[u0, v0, u1, v1]``, optional ``point`` [u, v]."""

    def __call__(
        self, scene: Scene, box: Sequence[int], *, point: Sequence[int] | None = None, cue: str
    ) -> np.ndarray:
        """(H, W) bool mask of the object; raise GroundingError naming ``cue``."""
        ...


def _unknown_segmenter(name: str, available: list[str]) -> GroundingError:
    hint = " (install the 'sam2' package to enable it)" if name == "sam2" else ""
    return GroundingError("segmenter", f"unknown backend {name!r}{hint}; available: {available}")


#: The segmenter backends; the learned one (:mod:`strep.grounding.segment_sam2`)
#: registers where its libraries import, on the first look-up.
SEGMENTERS: Backends[Segmenter] = Backends(_unknown_segmenter, ("strep.grounding.segment_sam2",))

#: Backend used when none is named.
DEFAULT_SEGMENTER = "box_depth"


def register_segmenter(name: str, factory: Callable[[], Segmenter]) -> None:
    """Register a segmenter backend under ``name`` (a later registration replaces it)."""
    SEGMENTERS.register(name, factory)


def available_segmenters() -> list[str]:
    return SEGMENTERS.names()


def get_segmenter(name: str) -> Segmenter:
    """A new instance of the backend ``name``; GroundingError if unknown."""
    return SEGMENTERS.get(name)


def segment_object(
    scene: Scene,
    box: Sequence[int],
    *,
    point: Sequence[int] | None = None,
    segmenter: str | Segmenter = DEFAULT_SEGMENTER,
    cue: str = "box",
) -> np.ndarray:
    """(H, W) bool mask of the object inside ``box`` (at ``point`` if given).

    With a backend named by a string the mask is memoized by the scene's content, the
    box and the point (:mod:`strep.grounding.memo`; a first compile segments the
    deployment object in adapt and again in its ground stage); an instance passed in
    is called every time."""
    key, tag = None, scene_digest(scene)
    if isinstance(segmenter, str):
        key = digest(segmenter, _factory_token(segmenter), tag, _cue_key(box), _cue_key(point))
        cached = _MASKS.get(key)
        if cached is not None:
            return cached
    seg = get_segmenter(segmenter) if isinstance(segmenter, str) else segmenter
    mask = np.asarray(seg(scene, box, point=point, cue=cue), dtype=bool)
    if mask.shape != scene.depth.shape:
        raise GroundingError(
            cue, f"segmenter returned a {mask.shape} mask, expected {scene.depth.shape}"
        )
    if int((mask & (scene.depth > 0)).sum()) < 20:
        raise GroundingError(
            cue, "segmentation found fewer than 20 object pixels with depth inside the box"
        )
    return mask if key is None else _MASKS.put(key, mask, tag=tag)


def _factory_token(name: str) -> Any:
    """What identifies the backend registered under ``name`` in a memo key: ``"builtin"``
    for the backends this module registers (the same in every process, so their masks
    can be persisted, :mod:`strep.grounding.source_cache`), else the factory's ``id`` (a
    name registered again is another backend)."""
    factory = SEGMENTERS.factories.get(name)
    return "builtin" if factory is not None and factory is _BUILTIN.get(name) else id(factory)


_MASKS = Memo(name="masks", codec=array_codec())


def _cue_key(values: Sequence[float] | None) -> tuple[float, ...] | None:
    """A box or point as a tuple of floats (a list, a tuple and an array of the same
    numbers segment alike)."""
    return None if values is None else tuple(float(v) for v in np.ravel(np.asarray(values)))


class BoxDepthSegmenter:
    """Classical segmenter: box + table-plane removal + depth-connected component (+ GrabCut)."""

    def __init__(
        self, *, grabcut: bool = False, min_height_m: float = 0.006, attached: str = "plane"
    ) -> None:
        self.grabcut = grabcut
        self.attached = attached
        self.min_height_m = min_height_m

    def __call__(
        self, scene: Scene, box: Sequence[int], *, point: Sequence[int] | None = None, cue: str
    ) -> np.ndarray:
        u0, v0, u1, v1 = check_box(scene, box, cue=cue)
        pt = None if point is None else check_pixel(scene, point, cue=f"{cue} point")
        depth = scene.depth[v0 : v1 + 1, u0 : u1 + 1]
        valid = depth > 0
        plane = table_plane(scene)
        height = plane.height(world_image(scene)[v0 : v1 + 1, u0 : u1 + 1])
        above = valid & (
            np.nan_to_num(height, nan=-1.0) > max(self.min_height_m, 4 * plane.noise_m)
        )
        edge = _depth_edges(depth)
        n, labels = cv2.connectedComponents((above & ~edge).astype(np.uint8), connectivity=4)
        if n <= 1:
            raise GroundingError(cue, "nothing above the table plane inside the box")
        local_pt = None if pt is None else (np.rint(pt).astype(int) - [u0, v0])
        keep = _pick_component(labels, n, local_pt)
        if keep is None:
            raise GroundingError(cue, "no object region above the table near the cue point")
        comp = labels == keep
        # grow back over the cut edge pixels that are above the table, twice
        kernel = np.ones((3, 3), np.uint8)
        for _ in range(2):
            comp = comp | (cv2.dilate(comp.astype(np.uint8), kernel).astype(bool) & above)
        comp = _fill_holes(comp, valid)
        if local_pt is not None and _attached(
            comp, scene, (u0, v0, u1, v1), plane, self.min_height_m
        ):
            if self.attached == "plane":
                comp = _plane_part(
                    world_image(scene)[v0 : v1 + 1, u0 : u1 + 1],
                    comp,
                    local_pt,
                    camera=scene.camera.T_wc[:3, 3],
                )
            elif self.attached == "colour":
                comp = _seeded_cut(scene.rgb[v0 : v1 + 1, u0 : u1 + 1], comp, local_pt)
        if self.grabcut:
            comp = _grabcut(scene.rgb[v0 : v1 + 1, u0 : u1 + 1], comp, valid & ~above)
        mask = np.zeros(scene.depth.shape, dtype=bool)
        mask[v0 : v1 + 1, u0 : u1 + 1] = comp
        return mask


def _depth_edges(depth: np.ndarray) -> np.ndarray:
    """Pixels whose depth differs from a 4-neighbour's by > 1.5 cm + 2 % of depth."""
    d = depth.astype(np.float64)
    edge = np.zeros(d.shape, dtype=bool)
    thr = 0.015 + 0.02 * d
    for axis in (0, 1):
        a = np.swapaxes(d, 0, axis)
        t = np.swapaxes(thr, 0, axis)
        e = np.swapaxes(edge, 0, axis)
        both = (a[1:] > 0) & (a[:-1] > 0)
        jump = both & (np.abs(a[1:] - a[:-1]) > np.minimum(t[1:], t[:-1]))
        e[1:] |= jump
        e[:-1] |= jump
    return edge


def _pick_component(labels: np.ndarray, n: int, pt: np.ndarray | None) -> int | None:
    counts = np.bincount(labels.ravel(), minlength=n)
    counts[0] = 0
    if pt is None:
        return int(np.argmax(counts))
    h, w = labels.shape
    u, v = int(pt[0]), int(pt[1])
    for r in (0, 3, 6, 12):
        win = labels[max(v - r, 0) : v + r + 1, max(u - r, 0) : u + r + 1]
        ids = win[win > 0]
        if ids.size:
            return int(np.bincount(ids).argmax())
    # the point lies on a hole or the table: the nearest sizable component
    vv, uu = np.nonzero((labels > 0) & (counts[labels] >= 20))
    if vv.size == 0:
        return None
    i = int(np.argmin((uu - u) ** 2 + (vv - v) ** 2))
    if (uu[i] - u) ** 2 + (vv[i] - v) ** 2 > (0.1 * max(h, w) + 10) ** 2:
        return None
    return int(labels[vv[i], uu[i]])


def _fill_holes(comp: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Add depth-hole pixels (no reading) fully enclosed by the component."""
    holes = ~comp & ~valid
    n, lab = cv2.connectedComponents(holes.astype(np.uint8), connectivity=4)
    if n <= 1:
        return comp
    border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    fill = holes & ~np.isin(lab, border)
    # only holes touching the component (not enclosed by other surfaces)
    touch = cv2.dilate(comp.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    ids = np.unique(lab[fill & touch])
    return comp | (fill & np.isin(lab, ids[ids > 0]))


def _attached(
    comp: np.ndarray,
    scene: Scene,
    box: tuple[int, int, int, int],
    plane: TablePlane,
    min_height_m: float,
    *,
    frac: float = 0.08,
    gap_px: int = 4,
) -> bool:
    """Does the component run on out of the box (a part of a larger body, e.g. a drawer)?

    True when more than ``frac`` of the box border is component pixels whose surface
    continues ``gap_px`` outside the box: a reading there, above the table and within
    1.5 cm + 2 % of the depth of the border pixel. A tight box around a free-standing
    object touches it, but just outside lies the table.
    """
    u0, v0, u1, v1 = box
    depth = scene.depth
    h, w = depth.shape
    height = plane.height(world_image(scene))
    hits, total = 0, 0
    sides = (
        (comp[0], v0, slice(u0, u1 + 1), -gap_px, 0),
        (comp[-1], v1, slice(u0, u1 + 1), gap_px, 0),
        (comp[:, 0], u0, slice(v0, v1 + 1), -gap_px, 1),
        (comp[:, -1], u1, slice(v0, v1 + 1), gap_px, 1),
    )
    for on, line, span, step, axis in sides:
        total += on.size
        out = line + step
        if not on.any() or not (0 <= out < (h if axis == 0 else w)):
            continue
        if axis == 0:
            d_in, d_out, h_out = depth[line, span], depth[out, span], height[out, span]
        else:
            d_in, d_out, h_out = depth[span, line], depth[span, out], height[span, out]
        cont = (
            on
            & (d_out > 0)
            & (np.nan_to_num(h_out, nan=-1.0) > min_height_m)
            & (np.abs(d_out - d_in) < 0.015 + 0.02 * d_in)
        )
        hits += int(cont.sum())
    return total > 0 and hits > frac * total


def _plane_part(
    points: np.ndarray,
    comp: np.ndarray,
    pt: np.ndarray,
    *,
    camera: np.ndarray,
    threshold: float = 0.01,
) -> np.ndarray:
    """The planar face through the cue point of a part attached to a larger body.

    A door or drawer front is a slab standing proud of (or turned away from) the body
    it belongs to: fit a plane (RANSAC) to the component's points within 12 px of the
    point, keep the component pixels within ``threshold`` of it that connect to the
    point, then add back what sticks out of that face and touches it (a handle).
    """
    h, w = comp.shape
    u, v = int(np.clip(pt[0], 0, w - 1)), int(np.clip(pt[1], 0, h - 1))
    r = 12
    sl = (slice(max(v - r, 0), v + r + 1), slice(max(u - r, 0), u + r + 1))
    local = points[sl][comp[sl] & np.isfinite(points[sl][..., 0])]
    if len(local) < 20:
        return comp
    fit = fit_plane_ransac(local, threshold=0.004, iterations=200)
    dist = (np.nan_to_num(points, nan=1e3) - fit.point) @ fit.normal
    on = comp & (np.abs(dist) < threshold)
    _, lab = cv2.connectedComponents(on.astype(np.uint8), connectivity=4)
    near = lab[sl][lab[sl] > 0]
    if near.size == 0:
        return comp
    face = lab == np.bincount(near).argmax()
    # protrusions on the camera side of the face that touch it (handles, knobs)
    side = np.sign(float(fit.normal @ (camera - fit.point)))
    toward = comp & ~face & (dist * side > 0)
    _, lab2 = cv2.connectedComponents(toward.astype(np.uint8), connectivity=8)
    ring = cv2.dilate(face.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    for k in np.unique(lab2[ring & toward]):
        if k > 0 and (lab2 == k).sum() < 0.5 * face.sum():
            face |= lab2 == k
    if face.sum() < 0.1 * comp.sum():
        return comp
    return face


def _seeded_cut(rgb: np.ndarray, comp: np.ndarray, pt: np.ndarray) -> np.ndarray:
    """Cut an attached part out of its body by colour: GrabCut seeded at the cue point.

    Inside the depth component only: a 5 px disc at the point is foreground, the
    component pixels near the point probable foreground, the rest of the component
    probable background (the body it is attached to), everything else background.
    Kept only if the cut holds at least 20 % of the component and contains the point.
    """
    h, w = comp.shape
    u, v = int(np.clip(pt[0], 0, w - 1)), int(np.clip(pt[1], 0, h - 1))
    gc = np.full(comp.shape, cv2.GC_BGD, np.uint8)
    gc[comp] = cv2.GC_PR_BGD
    near = np.zeros(comp.shape, np.uint8)
    r = max(6, round(0.2 * min(h, w)))
    cv2.circle(near, (u, v), r, 1, -1)
    gc[comp & near.astype(bool)] = cv2.GC_PR_FGD
    seed = np.zeros(comp.shape, np.uint8)
    cv2.circle(seed, (u, v), 5, 1, -1)
    gc[comp & seed.astype(bool)] = cv2.GC_FGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    cv2.setRNGSeed(0)  # GrabCut's k-means init draws from OpenCV's global RNG
    cv2.grabCut(bgr, gc, None, bgd, fgd, 5, cv2.GC_INIT_WITH_MASK)  # type: ignore[call-overload]
    cut = comp & ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD))
    n, lab = cv2.connectedComponents(cut.astype(np.uint8), connectivity=4)
    if n <= 1 or lab[v, u] == 0:
        return comp
    cut = lab == lab[v, u]
    if cut.sum() < 0.2 * comp.sum():
        return comp
    return _fill_holes(cut, np.ones_like(cut)) | cut


def _grabcut(rgb: np.ndarray, comp: np.ndarray, on_table: np.ndarray) -> np.ndarray:
    """Colour refinement of a depth mask; pixels on the table never become foreground."""
    if comp.sum() < 20 or (~comp).sum() < 20:
        return comp
    gc = np.full(comp.shape, cv2.GC_PR_BGD, np.uint8)
    gc[comp] = cv2.GC_PR_FGD
    core = cv2.erode(comp.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    gc[core] = cv2.GC_FGD
    gc[on_table] = cv2.GC_BGD
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    cv2.setRNGSeed(0)  # GrabCut's k-means init draws from OpenCV's global RNG
    cv2.grabCut(bgr, gc, None, bgd, fgd, 3, cv2.GC_INIT_WITH_MASK)  # type: ignore[call-overload]
    return ((gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)) & ~on_table


register_segmenter("box_depth", BoxDepthSegmenter)
register_segmenter("box_depth_grabcut", lambda: BoxDepthSegmenter(grabcut=True))
_BUILTIN = dict(SEGMENTERS.factories)
