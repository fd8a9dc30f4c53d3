"""An imperfect VLM: named error levels applied to the oracle's replies.

The oracle (:mod:`strep.world.oracle`) answers from projected ground truth, as a very good
VLM would. A real VLM sees only keyframes of the video, points with a few pixels of error
and sometimes at the wrong thing, and now and then picks the wrong orientation policy or
grasp direction. :data:`VLM_LEVELS` names four levels of these errors; :func:`perturb`
applies one to the three replies with a seeded generator and says in words what it did
(recorded in the case's truth, never shown to the pipeline).

Errors (per reply, independently):

- phase boundaries: each boundary between two phases moves to a keyframe (every
  ``keyframe_step`` frames) and then by up to ``phase_shift_keyframes`` keyframes;
- cue pixels: every pointed pixel gets ``cue_sigma_px`` more Gaussian noise, and with
  probability ``cue_miss`` lands anywhere in the image (a miss);
- orientation policy: with probability ``wrong_policy`` a phase's policy is swapped
  (a constrained one becomes ``free``, a ``free`` one ``full_tracking``);
- grasp pointing: with probability ``wrong_pointing`` a proposal's pointing is swapped
  (``down`` <-> ``inward``).

One kind alone: ``"<level>-<kind>"`` (e.g. ``severe-windows``; kinds :data:`KINDS`) applies
only that kind of the level's errors. The random draws are the same as the full level's,
so ``severe-windows`` shifts exactly the boundaries ``severe`` shifts and leaves the rest
of the reply exact: the per-kind runs split the full level's cost by kind.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from strep.skill.models import (
    DeployPhase,
    DeployReply,
    GraspReply,
    OrientationPolicy,
    Phase,
    SourceReply,
)
from strep.vocab import OrientationMode, Pointing


@dataclass(frozen=True)
class VlmErrors:
    """One error level (see the module docstring); the default is the exact oracle."""

    keyframe_step: int = 1
    phase_shift_keyframes: int = 0
    cue_sigma_px: float = 0.0
    cue_miss: float = 0.0
    wrong_policy: float = 0.0
    wrong_pointing: float = 0.0
    #: apply only this kind of :data:`KINDS` (None: all); the draws stay the full level's
    only: str | None = None

    def __post_init__(self) -> None:
        if self.only is not None and self.only not in KINDS:
            raise ValueError(f"unknown VLM error kind {self.only!r}; known: {', '.join(KINDS)}")

    @property
    def exact(self) -> bool:
        return replace(self, only=None) == VlmErrors()

    def applies(self, kind: str) -> bool:
        """Whether errors of ``kind`` (one of :data:`KINDS`) are applied."""
        return self.only is None or self.only == kind


#: the error kinds, as ``<level>-<kind>`` names them: phase windows, cue pixels,
#: orientation policies, grasp pointing
KINDS = ("windows", "cues", "policy", "grasp")


#: The named levels, from the exact oracle to a poor VLM.
VLM_LEVELS: dict[str, VlmErrors] = {
    "exact": VlmErrors(),
    "mild": VlmErrors(keyframe_step=5, phase_shift_keyframes=1, cue_sigma_px=2.0, cue_miss=0.02),
    "moderate": VlmErrors(
        keyframe_step=5,
        phase_shift_keyframes=2,
        cue_sigma_px=4.0,
        cue_miss=0.05,
        wrong_policy=0.1,
        wrong_pointing=0.1,
    ),
    "severe": VlmErrors(
        keyframe_step=5,
        phase_shift_keyframes=4,
        cue_sigma_px=8.0,
        cue_miss=0.10,
        wrong_policy=0.25,
        wrong_pointing=0.25,
    ),
}
#: each level's kinds one at a time: ``mild-windows`` ... ``severe-grasp``
VLM_LEVELS.update(
    {
        f"{name}-{kind}": replace(level, only=kind)
        for name, level in list(VLM_LEVELS.items())
        if name != "exact"
        for kind in KINDS
    }
)


def shift_boundaries(
    windows: list[list[int]], errors: VlmErrors, rng: np.random.Generator, n_frames: int
) -> list[list[int]]:
    """Phase windows [[a, b], ...] (in order, each starting where the previous ended or
    one frame after it) with every interior boundary snapped to a keyframe and shifted by
    up to ``phase_shift_keyframes`` keyframes; every phase keeps at least 2 frames."""
    out = [list(w) for w in windows]
    step = max(1, errors.keyframe_step)
    for i in range(1, len(out)):
        gap = out[i][0] - out[i - 1][1]  # 0 (shared frame) or 1 (next frame)
        start = out[i][0]
        snapped = int(round(start / step) * step)
        k = int(rng.integers(-errors.phase_shift_keyframes, errors.phase_shift_keyframes + 1))
        new = snapped + k * step
        lo = out[i - 1][0] + 2 + gap
        hi = out[i][1] - 2
        new = int(np.clip(new, lo, max(lo, hi)))
        out[i][0] = new
        out[i - 1][1] = new - gap
    out[-1][1] = min(out[-1][1], n_frames - 1)
    return out


def _swap_policy(p: OrientationPolicy | None) -> OrientationPolicy:
    if p is None or p.mode is OrientationMode.free:
        return OrientationPolicy(mode=OrientationMode.full_tracking)
    return OrientationPolicy(mode=OrientationMode.free)


class _Pixels:
    """Perturbs pixels; with ``apply`` False it draws the same numbers and changes nothing."""

    def __init__(
        self, errors: VlmErrors, rng: np.random.Generator, size: tuple[int, int], apply: bool
    ):
        self.e, self.rng, self.size, self.apply = errors, rng, size, apply
        self.moved = self.missed = 0

    def __call__(self, px: list[int]) -> list[int]:
        W, H = self.size
        if self.e.cue_miss > 0 and self.rng.random() < self.e.cue_miss:
            miss = [int(self.rng.integers(0, W)), int(self.rng.integers(0, H))]
            if not self.apply:
                return list(px)
            self.missed += 1
            return miss
        if self.e.cue_sigma_px <= 0:
            return list(px)
        d = self.rng.normal(0.0, self.e.cue_sigma_px, 2)
        if not self.apply:
            return list(px)
        self.moved += 1
        return [
            int(np.clip(round(px[0] + d[0]), 0, W - 1)),
            int(np.clip(round(px[1] + d[1]), 0, H - 1)),
        ]


def _perturb_grounding(reply: SourceReply | DeployReply, pix: _Pixels) -> None:
    g = reply.grounding
    g.manipulated.point = pix(g.manipulated.point)
    t = g.target
    if t.point is not None:
        t.point = pix(t.point)
    if t.surface is not None:
        t.surface = [pix(p) for p in t.surface]
    if t.axis is not None:
        t.axis.along = [pix(p) for p in t.axis.along]
        t.axis.origin = pix(t.axis.origin)


def perturb(
    source: SourceReply,
    deploy: DeployReply,
    grasps: GraspReply,
    errors: VlmErrors,
    rng: np.random.Generator,
    *,
    n_frames: int,
    image_size: tuple[int, int],
    source_size: tuple[int, int] | None = None,
) -> tuple[SourceReply, DeployReply, GraspReply, list[str]]:
    """Copies of the three replies with ``errors`` applied, and what changed in words.
    ``image_size`` (width, height) of the deployment image, ``source_size`` of the
    source's (default the same), pixels; ``n_frames`` of the source video."""
    src = source.model_copy(deep=True)
    dep = deploy.model_copy(deep=True)
    grs = grasps.model_copy(deep=True)
    log: list[str] = []
    if errors.exact:
        return src, dep, grs, log
    before = [list(p.frames) for p in src.phases]
    after = shift_boundaries(before, errors, rng, n_frames)
    if errors.applies("windows"):
        for phase, w in zip(src.phases, after, strict=True):
            phase.frames = w
        if after != before:
            log.append(f"phase windows {before} -> {after}")
    for reply, size in ((src, source_size or image_size), (dep, image_size)):
        pix = _Pixels(errors, rng, size, errors.applies("cues"))
        _perturb_grounding(reply, pix)
        if pix.missed:
            log.append(f"{type(reply).__name__}: {pix.missed} cue pixel(s) missed")
    phases: list[tuple[str, Phase | DeployPhase]] = [
        *(("source", ph) for ph in src.phases),
        *(("deploy", ph) for ph in dep.phases),
    ]
    for label, p in phases:
        if p.orientation is None or errors.wrong_policy <= 0:
            continue
        if rng.random() < errors.wrong_policy and errors.applies("policy"):
            old = p.orientation.mode.value
            p.orientation = _swap_policy(p.orientation)
            log.append(f"{label} phase {p.name}: orientation {old} -> {p.orientation.mode}")
    for i, g in enumerate(grs.proposals):
        wrong = errors.wrong_pointing > 0 and rng.random() < errors.wrong_pointing
        if wrong and errors.applies("grasp"):
            old = g.pointing
            g.pointing = Pointing.inward if g.pointing is Pointing.down else Pointing.down
            log.append(f"grasp proposal {i}: pointing {old} -> {g.pointing}")
    return src, dep, grs, log
