"""Overlay pictures: VLM cues and reconstructed geometry drawn on the scene image.

The boxes, points, surface and axis pixels of a grounding; the reconstructed target
(drawn by its geometry's module with a :class:`TargetPen`: point, normal arrow, plane
patch, axis line, frame triad) and grasp candidates
(TCP triad x red / y green / z blue, jaw segment along y) projected with the scene
camera; infeasible candidates grey. Written as a PNG with OpenCV.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from strep.geometry.target import Target
from strep.grounding.grasps import GraspCandidate
from strep.scene import Scene
from strep.skill.geometries import get as get_geometry
from strep.skill.models import Grounding

_RED, _GREEN, _BLUE = (0, 0, 255), (0, 200, 0), (255, 80, 0)  # BGR
_CUE, _TARGET, _GREY, _OBJ = (0, 220, 255), (255, 0, 255), (150, 150, 150), (255, 255, 0)


def draw_overlay(
    scene: Scene,
    *,
    grounding: Grounding | None = None,
    target: Target | None = None,
    grasps: Sequence[GraspCandidate] | None = None,
    object_pose: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    path: str | Path,
) -> Path:
    """Draw what is given onto the scene's RGB and write ``path`` (PNG); returns the path."""
    img = np.ascontiguousarray(scene.rgb[..., ::-1]).copy()
    if mask is not None:
        tint = img.copy()
        tint[np.asarray(mask, bool)] = _OBJ
        img = cv2.addWeighted(img, 0.65, tint, 0.35, 0)
    if grounding is not None:
        _draw_grounding(img, grounding)
    if target is not None:
        _draw_target(img, scene, target)
    if object_pose is not None:
        _triad(img, scene, object_pose, 0.06, thickness=2)
    for g in grasps if grasps is not None else ():
        _draw_grasp(img, scene, g)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), img):
        raise OSError(f"{out}: cannot write the overlay image")
    return out


def _pt(uv: Sequence[float]) -> tuple[int, int]:
    return round(float(uv[0])), round(float(uv[1]))


def _project(scene: Scene, points: np.ndarray) -> np.ndarray | None:
    pts = np.atleast_2d(points)
    cam = scene.camera.world_to_camera(pts)
    if np.any(cam[:, 2] <= 1e-3):
        return None
    return scene.camera.project_camera(cam)


def _draw_grounding(img: np.ndarray, g: Grounding) -> None:
    m, t = g.manipulated, g.target
    cv2.rectangle(img, _pt(m.box[:2]), _pt(m.box[2:]), _OBJ, 1)
    cv2.putText(img, m.label, _pt((m.box[0], m.box[1] - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _OBJ, 1)
    cv2.drawMarker(img, _pt(m.point), _OBJ, cv2.MARKER_CROSS, 10, 2)
    cv2.rectangle(img, _pt(t.box[:2]), _pt(t.box[2:]), _CUE, 1)
    cv2.putText(img, t.label, _pt((t.box[0], t.box[1] - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _CUE, 1)
    if t.point is not None:
        cv2.drawMarker(img, _pt(t.point), _CUE, cv2.MARKER_CROSS, 10, 2)
    for uv in t.surface if t.surface is not None else ():
        cv2.circle(img, _pt(uv), 3, _CUE, -1)
    if t.axis is not None:
        for a, b in zip(t.axis.along[:-1], t.axis.along[1:], strict=True):
            cv2.line(img, _pt(a), _pt(b), _CUE, 1)
        for uv in t.axis.along:
            cv2.circle(img, _pt(uv), 3, _CUE, -1)
        cv2.drawMarker(img, _pt(t.axis.origin), _CUE, cv2.MARKER_DIAMOND, 10, 2)


def _arrow(
    img: np.ndarray, scene: Scene, a: np.ndarray, b: np.ndarray, colour, thickness=2
) -> None:
    uv = _project(scene, np.stack([a, b]))
    if uv is not None:
        cv2.arrowedLine(img, _pt(uv[0]), _pt(uv[1]), colour, thickness, tipLength=0.2)


def _triad(img: np.ndarray, scene: Scene, T: np.ndarray, length: float, thickness=1) -> None:
    for k, colour in enumerate((_RED, _GREEN, _BLUE)):
        _arrow(img, scene, T[:3, 3], T[:3, 3] + length * T[:3, k], colour, thickness)


class TargetPen:
    """What a geometry's ``draw`` (``strep.skill.geometries``) draws Gamma_g with: world
    points (m, world frame) projected by the scene camera onto the BGR image, in the
    target colour."""

    def __init__(self, img: np.ndarray, scene: Scene) -> None:
        self.img, self.scene = img, scene

    def point(self, p: np.ndarray) -> None:
        uv = _project(self.scene, p)
        if uv is not None:
            cv2.circle(self.img, _pt(uv[0]), 5, _TARGET, 2)

    def arrow(self, a: np.ndarray, b: np.ndarray) -> None:
        _arrow(self.img, self.scene, a, b, _TARGET)

    def line(self, a: np.ndarray, b: np.ndarray) -> None:
        uv = _project(self.scene, np.stack([a, b]))
        if uv is not None:
            cv2.line(self.img, _pt(uv[0]), _pt(uv[1]), _TARGET, 1)

    def triad(self, T: np.ndarray, length: float, thickness: int = 1) -> None:
        """The frame T (4, 4): x red, y green, z blue."""
        _triad(self.img, self.scene, T, length, thickness=thickness)

    def plane_patch(self, p: np.ndarray, normal: np.ndarray, half_size: float) -> None:
        """A square of half side ``half_size`` (m) about p in the plane of ``normal``."""
        a = np.cross(normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(a) < 0.1:
            a = np.cross(normal, [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(normal, a)
        s = half_size
        corners = np.array(
            [p + s * (i * a + j * b) for i, j in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        )
        quad = _project(self.scene, corners)
        if quad is not None:
            cv2.polylines(self.img, [np.rint(quad).astype(np.int32)], True, _TARGET, 1)


def _draw_target(img: np.ndarray, scene: Scene, t: Target) -> None:
    get_geometry(t.kind).draw(TargetPen(img, scene), t)


def _draw_grasp(img: np.ndarray, scene: Scene, g: GraspCandidate) -> None:
    if g.T_world_tcp is None:
        if g.anchor_world is not None:
            uv = _project(scene, g.anchor_world)
            if uv is not None:
                cv2.drawMarker(img, _pt(uv[0]), _GREY, cv2.MARKER_TILTED_CROSS, 10, 2)
        return
    T = g.T_world_tcp
    if g.feasible:
        _triad(img, scene, T, 0.04)
    else:
        _arrow(img, scene, T[:3, 3], T[:3, 3] + 0.04 * T[:3, 2], _GREY, 1)
    half = 0.5 * (g.width_m if g.width_m is not None else 0.04)
    jaws = _project(scene, np.stack([T[:3, 3] - half * T[:3, 1], T[:3, 3] + half * T[:3, 1]]))
    if jaws is not None:
        cv2.line(img, _pt(jaws[0]), _pt(jaws[1]), _GREEN if g.feasible else _GREY, 1)
        if not g.flipped:
            label = f"g{g.proposal}" + ("" if g.feasible else " x")
            cv2.putText(img, label, _pt(jaws[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.35, _CUE, 1)
