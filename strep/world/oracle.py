"""An oracle VLM: the replies a good VLM would give, made from projected ground truth.

It writes ``vlm/source.json``, ``vlm/deploy.json`` and ``vlm/grasps.json`` (SPEC section
6) validating into :mod:`strep.skill.models`. It is honest: everything it hands on is
pixels and words, as a real VLM's reply would be; 3D truth is only used to decide
where to point (projected with the scene camera, perturbed by a seeded pixel noise,
and kept on the visible object by the rendered mask — what a VLM sees in the image).
The representation is the paper's for each task (geometry, phases, orientation).

The deploy reply reads the deployment instruction (:mod:`strep.world.instruction`): the
object to move, the mark to wipe and whether the upright requirement holds are decided
from the text, never from the generator's ``reuse`` argument.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion

from strep.scene import Camera
from strep.skill.geometries import get as get_geometry
from strep.skill.models import (
    DeployPhase,
    DeployReply,
    GraspProposal,
    GraspReply,
    Grounding,
    ManipulatedCue,
    Phase,
    SourceReply,
    TargetCue,
)
from strep.world.render import Frame
from strep.world.tasks.base import Demo, GraspSpec, Layout, PhasePolicy, Task


def _px(uv: np.ndarray) -> list[int]:
    return [round(float(uv[0])), round(float(uv[1]))]


class Pointer:
    """Turns world points into reply pixels for one rendered scene."""

    def __init__(
        self, camera: Camera, frame: Frame, rng: np.random.Generator, sigma: float
    ) -> None:
        self.camera, self.frame, self.rng, self.sigma = camera, frame, rng, sigma

    def mask(self, index: int, *, erode: int = 3) -> np.ndarray:
        m = self.frame.label == index
        em = binary_erosion(m, iterations=erode) if erode > 0 else m
        return em if em.sum() >= 10 else m

    def box(self, mask: np.ndarray, *, pad: int = 2) -> list[int]:
        vs, us = np.nonzero(mask)
        if len(vs) == 0:
            raise ValueError("object not visible: empty mask")
        j = self.rng.integers(-1, 2, 4) if self.sigma > 0 else np.zeros(4, int)
        W, H = self.camera.width, self.camera.height
        return [
            int(max(0, us.min() - pad + j[0])),
            int(max(0, vs.min() - pad + j[1])),
            int(min(W - 1, us.max() + pad + j[2])),
            int(min(H - 1, vs.max() + pad + j[3])),
        ]

    def on_mask(self, uv: np.ndarray, mask: np.ndarray) -> list[int]:
        """A noisy pixel near ``uv`` that lies on ``mask`` (nearest mask pixel otherwise)."""
        for _ in range(10):
            p = np.asarray(uv, float) + (
                self.rng.normal(0, self.sigma, 2) if self.sigma > 0 else 0.0
            )
            u, v = _px(p)
            if 0 <= v < mask.shape[0] and 0 <= u < mask.shape[1] and mask[v, u]:
                return [u, v]
        vs, us = np.nonzero(mask)
        k = int(np.argmin((us - uv[0]) ** 2 + (vs - uv[1]) ** 2))
        return [int(us[k]), int(vs[k])]

    def world(self, p: np.ndarray, mask: np.ndarray) -> list[int]:
        return self.on_mask(self.camera.project_world(np.asarray(p, float)), mask)

    def surface(
        self, index: int, center: np.ndarray, normal: np.ndarray, radius: float, n: int = 8
    ) -> list[list[int]]:
        """``n`` pixels spread over the body's surface near ``center`` facing ``normal``."""
        f = self.frame
        m = self.mask(index)
        cos = np.einsum("hwc,c->hw", np.nan_to_num(f.normal), normal)
        dist = np.linalg.norm(np.nan_to_num(f.points, nan=1e3) - center, axis=-1)
        # a VLM marks the bare surface, not a drawn mark on it
        lum = f.albedo @ np.array([0.299, 0.587, 0.114])
        cand = m & (cos > 0.96) & (dist < radius) & (lum > 0.15)
        vs, us = np.nonzero(cand)
        if len(vs) < n:
            raise ValueError("too few visible target-surface pixels")
        # spread: farthest-point sampling from a random start
        pts = np.stack([us, vs], 1).astype(float)
        chosen = [int(self.rng.integers(len(pts)))]
        d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
        for _ in range(n - 1):
            chosen.append(int(np.argmax(d)))
            d = np.minimum(d, np.linalg.norm(pts - pts[chosen[-1]], axis=1))
        return [[int(us[i]), int(vs[i])] for i in chosen]


def _phase(p: PhasePolicy, window: tuple[int, int]) -> Phase:
    return Phase(
        name=p.name,
        frames=[int(window[0]), int(window[1])],
        motion=p.motion,
        reference=p.reference,
        orientation=p.orientation,
    )


def grounding(task: Task, layout: Layout, pointer: Pointer) -> Grounding:
    """The reply's grounding: the manipulated object and the target cues by geometry."""
    mi = layout.index(layout.manipulated)
    mmask = pointer.mask(mi)
    vs, us = np.nonzero(mmask)
    centre = np.array([us.mean(), vs.mean()])
    manip = ManipulatedCue(
        label=layout.body(layout.manipulated).label,
        point=pointer.on_mask(centre, mmask),
        box=pointer.box(pointer.frame.label == mi),
    )
    cues = layout.cues
    ti = layout.index(cues.body)
    tmask = pointer.mask(ti)
    if task.geometry == "plane":
        # the box of the region to wipe: the drawn mark's neighbourhood on the table
        assert cues.point is not None
        r = 0.06
        ring = cues.point + np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0]])
        uv = pointer.camera.project_world(ring)
        box = [
            int(max(0, uv[:, 0].min())),
            int(max(0, uv[:, 1].min())),
            int(min(pointer.camera.width - 1, uv[:, 0].max())),
            int(min(pointer.camera.height - 1, uv[:, 1].max())),
        ]
    elif task.geometry == "axis":
        fixture = layout.index(layout.target)
        box = pointer.box((pointer.frame.label == fixture) | (pointer.frame.label == ti))
    else:
        box = pointer.box(pointer.frame.label == ti)
    target = TargetCue(label=cues.label, box=box)
    wanted = get_geometry(task.geometry).cues  # the cues the geometry's module asks for
    if "point" in wanted:
        assert cues.point is not None
        target.point = pointer.world(cues.point, tmask)
    if "surface" in wanted:
        s = cues.surface
        assert s is not None
        target.surface = pointer.surface(layout.index(s.body), s.center, s.normal, s.radius)
    if "axis" in wanted:
        assert cues.along is not None and cues.origin is not None
        from strep.skill.models import AxisCue

        target.axis = AxisCue(
            along=[pointer.world(p, tmask) for p in cues.along],
            origin=pointer.world(cues.origin, tmask),
        )
    return Grounding(manipulated=manip, target=target)


def source_reply(task: Task, layout: Layout, demo: Demo, pointer: Pointer) -> SourceReply:
    windows = {name: (a, b) for name, a, b in demo.phases}
    phases = [_phase(p, windows[p.name]) for p in task.phase_policies()]
    return SourceReply(
        geometry=task.geometry,
        phases=phases,
        grounding=grounding(task, layout, pointer),
        rationale=task.rationale,
    )


def resolve_instruction(task: Task, layout: Layout) -> tuple[Layout, str | None, str]:
    """What the deploy reply acts on, read from ``layout.instruction``: the layout with the
    object to move and the target cue the text names, the deploy-policy key of
    ``task.deploy_policies`` (``"relaxed"`` when the text drops the upright requirement)
    and the reply's rationale in words."""
    from dataclasses import replace

    from strep.world.instruction import read_instruction
    from strep.world.tasks.base import SurfaceCue, TargetCues

    labels = [b.label for b in layout.bodies]
    movable = [layout.body(n).label for n in (layout.manipulated, *layout.distractors)]
    reading = read_instruction(layout.instruction, labels, movable=movable)
    why: list[str] = []
    chosen = layout
    by_label = {b.label: b.name for b in layout.bodies}
    if reading.object is not None and by_label.get(reading.object) not in (
        None,
        layout.manipulated,
    ):
        name = by_label[reading.object]
        others = [n for n in (layout.manipulated, *layout.distractors) if n != name]
        chosen = replace(chosen, manipulated=name, distractors=others)
    if reading.object is not None:
        why.append(f"The instruction names the {reading.object}: it is the object to move.")
    else:
        why.append("The instruction names no object I see; the demonstrated one is moved.")
    why += [n[0].upper() + n[1:] + "." for n in reading.notes if n.startswith("left")]
    marks = layout.success.get("marks") or []
    if task.geometry == "plane" and len(marks) > 1:
        pick = 0
        if reading.near is not None and reading.near in by_label:
            at = layout.poses[by_label[reading.near]][:2, 3]
            pick = int(np.argmin([np.linalg.norm(np.asarray(m["center"][:2]) - at) for m in marks]))
            why.append(
                f"Several marks; the instruction selects the one next to the {reading.near}."
            )
        else:
            why.append("Several marks and the instruction does not say which: the first.")
        p = np.asarray(marks[pick]["center"], float)
        cues = layout.cues
        chosen = replace(
            chosen,
            cues=TargetCues(
                body=cues.body,
                label=cues.label,
                point=p,
                surface=SurfaceCue(cues.body, p, np.array([0.0, 0.0, 1.0]), cues.surface.radius)
                if cues.surface is not None
                else None,
            ),
        )
    key = None
    if "relaxed" in getattr(task, "reuses", ()) and reading.upright is False:
        key = "relaxed"
        why.append("The instruction drops the upright requirement: the orientation is free.")
    if len(movable) == 1 and chosen is layout and key is None:
        why = ["Same task in a new configuration: the source policies carry over."]
    return chosen, key, " ".join(why)


def deploy_reply(task: Task, layout: Layout, pointer: Pointer, reuse: str | None) -> DeployReply:
    """The deploy reply, decided from the instruction's text (``reuse`` is not read: it is
    kept for the callers' signature)."""
    del reuse
    chosen, key, why = resolve_instruction(task, layout)
    phases = [
        DeployPhase(name=p.name, orientation=p.orientation if p.reference is not None else None)
        for p in task.deploy_policies(key)
    ]
    return DeployReply(
        geometry=task.geometry,
        phases=phases,
        grounding=grounding(task, chosen, pointer),
        rationale=why,
    )


def grasp_reply(layout: Layout, specs: list[GraspSpec], pointer: Pointer) -> GraspReply:
    """Three proposals: anchor on the object's mask, opening by normal or two pixels."""
    mi = layout.index(layout.manipulated)
    T = layout.poses[layout.manipulated]
    mmask = pointer.mask(mi, erode=1)
    proposals = []
    for s in specs:
        anchor = pointer.world(T[:3, :3] @ s.anchor + T[:3, 3], mmask)
        if isinstance(s.opening, str):
            opening: dict = {"cue": "normal"}
        else:
            uv = pointer.camera.project_world(s.opening @ T[:3, :3].T + T[:3, 3])
            opening = {"cue": "pixels", "pixels": [_px(u) for u in uv]}
        proposals.append(
            GraspProposal.model_validate(
                {"anchor": anchor, "pointing": s.pointing.value, "opening": opening}
            )
        )
    return GraspReply(proposals=proposals)
