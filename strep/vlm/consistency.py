"""Checks of a validated source reply against the motion recovered from the video.

The VLM sees a handful of keyframes, so the phase boundaries it names are only as good as
the keyframes' spacing. The recovered object trajectory tau^s can say more: a boundary
between a ``transition`` phase and a ``retain_video`` phase is a place where the object
comes to rest (the transition is re-synthesised as a minimum-jerk move that ends at rest,
so a retained phase starting mid-motion would join a moving segment to a stopped one;
and a demonstration's phases change where the hand pauses). :func:`check_phase_windows`
moves such a boundary that falls mid-motion to a rest of the object within one keyframe
interval (the nearest on the side that lengthens the retained phase, if any), and says so
in words; a boundary already at a rest is left as it is, so
an exact reply passes unchanged.

What the motion cannot decide is left alone and said: no rest within the interval (the
boundary is kept, with a warning). Orientation policies are not checked here: whether an
object must stay upright is a property of the task, not of the demonstrated rotation (an
apple carried upright looks like a bottle carried upright).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from strep.skill.models import Phase
from strep.vocab import MotionSource

#: A frame is still below this speed [m/s] (tremor and recovery noise of a still object).
REST_FLOOR_MPS = 0.02
#: A valley's bottom is at most this fraction of the speed on both of its sides...
VALLEY_FRACTION = 0.5
#: ... taken as the highest speed within this many frames [frames].
VALLEY_FRAMES = 4
#: Smoothing of the recovered positions before differentiating [frames, Gaussian sigma].
SMOOTH_FRAMES = 1.0
#: A boundary within this many frames of a rest counts as at rest.
AT_REST_SLACK = 2


@dataclass(frozen=True)
class WindowCheck:
    """The phases after the check, what was changed (in words) and the speed profile used."""

    phases: list[Phase]
    warnings: list[str] = field(default_factory=list)
    changed: bool = False


def object_speed(T_world_obj: np.ndarray, fps: float) -> np.ndarray:
    """Speed of the object origin [m/s] per frame (N,), from poses (N, 4, 4) in the world
    frame sampled at ``fps``; positions smoothed by a Gaussian of :data:`SMOOTH_FRAMES`."""
    from scipy.ndimage import gaussian_filter1d

    p = np.asarray(T_world_obj, dtype=float)[:, :3, 3]
    if len(p) < 3:
        return np.zeros(len(p))
    ps = gaussian_filter1d(p, SMOOTH_FRAMES, axis=0, mode="nearest")
    return np.linalg.norm(np.gradient(ps, axis=0), axis=1) * float(fps)


def rest_frames(speed: np.ndarray) -> np.ndarray:
    """Frames where the object rests or pauses: still frames (speed at most
    :data:`REST_FLOOR_MPS`) and the bottoms of the speed's valleys (a local minimum at most
    :data:`VALLEY_FRACTION` of the highest speed within :data:`VALLEY_FRAMES` frames on
    either side: the object slowed down and speeds up again)."""
    v = np.asarray(speed, dtype=float)
    n = len(v)
    out = []
    for r in range(n):
        if v[r] <= REST_FLOOR_MPS:
            out.append(r)
            continue
        if (r > 0 and v[r] > v[r - 1]) or (r + 1 < n and v[r] > v[r + 1]):
            continue
        left = v[max(0, r - VALLEY_FRAMES) : r]
        right = v[r + 1 : r + 1 + VALLEY_FRAMES]
        if len(left) and len(right) and v[r] <= VALLEY_FRACTION * min(left.max(), right.max()):
            out.append(r)
    return np.asarray(out, dtype=np.int64)


def _pick(near: list[int], speed: np.ndarray, end: int, *, earlier: bool) -> int:
    """The rest to move a boundary at frame ``end`` to: the nearest on the side that keeps
    more of the retained phase (``earlier``: at or before ``end``) if there is one, else the
    nearest on the other side; ties to the slower."""
    side = [f for f in near if (f <= end if earlier else f >= end)]
    return min(side or near, key=lambda f: (abs(f - end), speed[f]))


def keyframe_interval(frame_count: int, keyframes: int) -> int:
    """Frames between two of the ``keyframes`` frames spread over the video (as
    :func:`strep.vlm.keyframes.sample_indices` spreads them), at least 1."""
    return max(1, round((frame_count - 1) / max(1, keyframes - 1)))


def check_phase_windows(
    phases: Sequence[Phase],
    T_world_obj: np.ndarray,
    fps: float,
    *,
    search_frames: int,
) -> WindowCheck:
    """Move each boundary between a transition and a retain_video phase that falls
    mid-motion to the nearest rest of the object within ``search_frames`` frames.

    ``phases``: the reply's phases (ordered, contiguous, inclusive windows);
    ``T_world_obj`` (N, 4, 4): tau^s, world frame, one pose per video frame; ``fps``: its
    rate. A boundary is the first frame b of the later phase; it is at rest when a rest
    frame r (:func:`rest_frames`) lies in [b - 1 - AT_REST_SLACK, b - 1 + AT_REST_SLACK],
    and is then left as it is. Otherwise it moves to r + 1 for a rest r within
    ``search_frames`` of b - 1 that leaves every phase at least 2 frames: the nearest on the
    side that lengthens the retain_video phase (before b - 1 when it is the later phase,
    after when it is the earlier), else the nearest on the other side. When in doubt, more
    of the demonstration is retained: a transition is re-synthesised and knows nothing of
    the scene near the target (a late boundary snapped to the end of a placement's descent
    made the transition do the descent, into the plate). Returns new phases (copies) and
    one warning per boundary moved or kept mid-motion.
    """
    out = [p.model_copy(deep=True) for p in phases]
    speed = object_speed(T_world_obj, fps)
    rests = rest_frames(speed)
    peak = float(speed.max()) if len(speed) else 0.0
    warnings: list[str] = []
    changed = False
    for k in range(1, len(out)):
        before, after = out[k - 1], out[k]
        if before.motion is after.motion:
            continue
        gap = after.frames[0] - before.frames[1]  # 0: a shared frame, 1: the next frame
        b = after.frames[0]
        end = b - gap  # the earlier phase's last frame
        if end >= len(speed):
            continue
        if np.any(np.abs(rests - end) <= AT_REST_SLACK):
            continue
        lo = before.frames[0] + 1  # each phase keeps at least 2 frames
        hi = after.frames[1] - 2
        near = [int(r) for r in rests if abs(int(r) - end) <= search_frames and lo <= int(r) <= hi]
        where = f"phase boundary {before.name!r} -> {after.name!r} at frame {b}"
        moving = (
            f"the object moves at {speed[end]:.2f} m/s there "
            f"({100 * speed[end] / max(peak, 1e-12):.0f}% of its peak {peak:.2f} m/s)"
        )
        if not near:
            warnings.append(
                f"{where}: {moving} and does not rest within {search_frames} frames; "
                "kept as the VLM gave it"
            )
            continue
        # into a retained phase: prefer an earlier rest; out of one: a later one
        r = _pick(near, speed, end, earlier=after.motion is MotionSource.retain_video)
        new_b = r + gap
        before.frames = [before.frames[0], r]
        after.frames = [new_b, after.frames[1]]
        changed = True
        warnings.append(
            f"{where}: {moving}; moved to frame {new_b}, where the object rests "
            f"({speed[r]:.2f} m/s), {abs(r - end)} frame(s) from the VLM's boundary "
            "(the reply's boundaries are known only to its keyframes' spacing, "
            f"{search_frames} frames)"
        )
    return WindowCheck(out, warnings, changed)
