"""Assemble the deployment reference tau-hat^d from the source trajectory, phase by phase.

Pipeline position: motion recovery (tau^s) + the skill's phases + the deployment
binding (orientation policies c_k^d, Gamma_g^d, T^d(0)) -> ``ObjectReference`` for the
optimizer. Each phase is instantiated with its rule (``strep.transfer.rules``,
``strep.transfer.transition``) and the results are concatenated (paper III.D); each
phase's orientation policy is resolved to numbers (``PhaseSpec``).

Entry poses T_hat^d(t_start) of ``phase_initial`` phases:

* first phase of the deployment: the deployment initial object pose T^d(0);
* after a ``retain_video`` phase: that phase's end pose, continued by the source's
  one-frame step, T_hat(c) = T_hat(c-1) T^s(c-1)^-1 T^s(c) (so consecutive phases join
  without a repeated sample, and deployment == source gives back the source);
* after a ``transition`` (whose own end is this entry pose): the transition's start
  pose S carried by the source displacement across the transition,
  T_hat(c) = S (S^s)^-1 T^s(c), with S^s the source pose matching S (T^s(0) for the
  first phase, else T^s(a-1) for a transition starting at frame a).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from strep.errors import StrepInputError
from strep.geometry.se3 import invert, is_rigid
from strep.geometry.target import Target
from strep.skill.geometries import get as get_geometry
from strep.skill.models import OrientationPolicy, Phase
from strep.transfer.reference import ObjectReference, PhaseSpec
from strep.transfer.rules import phase_initial, transfer_to_target
from strep.transfer.transition import transition_phase
from strep.vocab import (
    AxisReference,
    MotionSource,
    OrientationMode,
    Reference,
    ResidualPolicy,
)


def _check_phases(
    phases: Sequence[Phase], policies: Sequence[OrientationPolicy | None], n: int
) -> None:
    if len(phases) == 0:
        raise StrepInputError("build_reference: the skill has no phases")
    if len(policies) != len(phases):
        raise StrepInputError(
            f"build_reference: {len(policies)} orientation policies for {len(phases)} phases"
        )
    for k, ph in enumerate(phases):
        a, b = ph.frames
        if not 0 <= a <= b < n:
            raise StrepInputError(
                f"phase '{ph.name}': frames [{a}, {b}] are outside the source trajectory's "
                f"frames [0, {n - 1}]"
            )
        if k > 0 and a != phases[k - 1].frames[1] + 1:
            raise StrepInputError(
                f"phase '{ph.name}' starts at frame {a}, but the previous phase "
                f"'{phases[k - 1].name}' ends at {phases[k - 1].frames[1]}: phases must be "
                "contiguous"
            )
        if ph.motion is MotionSource.retain_video and ph.reference is None:
            raise StrepInputError(f"phase '{ph.name}': retain_video needs a reference")
        if ph.motion is MotionSource.transition and (
            k + 1 >= len(phases) or phases[k + 1].motion is not MotionSource.retain_video
        ):
            raise StrepInputError(
                f"phase '{ph.name}': a transition must be followed by a retain_video phase"
            )


def _target_axis(geometry: str, target_dep: Target, phase: str) -> np.ndarray:
    """v from the deployment target: n^d (point_normal, plane), a^d (axis), z of T_g^d (6D)."""
    v = get_geometry(geometry).direction(target_dep)
    if v is None:
        raise StrepInputError(
            f"phase '{phase}': axis reference 'target' needs a target with a direction, but "
            f"the geometry is {geometry}"
        )
    return np.asarray(v, dtype=float)


def resolve_phase_spec(
    phase: Phase,
    policy: OrientationPolicy | None,
    geometry: str,
    target_dep: Target,
    R_entry: np.ndarray,
) -> PhaseSpec:
    """c_k^d resolved to numbers: e (object frame) and v (world frame), both unit.

    ``R_entry`` (3, 3): the reference orientation R_hat^d(t_start) of the phase, used
    for ``reference: phase_entry`` (v = R_hat^d(t_start) e). ``policy`` None means free.
    """
    frames = (int(phase.frames[0]), int(phase.frames[1]))
    common = {
        "name": phase.name,
        "motion": phase.motion,
        "frames": frames,
        "reference": phase.reference if phase.motion is MotionSource.retain_video else None,
    }
    if policy is None or policy.mode is OrientationMode.free:
        return PhaseSpec(mode=OrientationMode.free, **common)  # type: ignore[arg-type]
    if policy.mode is OrientationMode.full_tracking:
        return PhaseSpec(mode=OrientationMode.full_tracking, **common)  # type: ignore[arg-type]
    ax = policy.axis
    if ax is None:
        raise StrepInputError(f"phase '{phase.name}': axis_constrained needs an 'axis'")
    e = np.asarray(ax.object_axis, dtype=float)
    if not np.linalg.norm(e) > 0:
        raise StrepInputError(f"phase '{phase.name}': axis.object_axis is the zero vector")
    e = e / np.linalg.norm(e)
    if ax.reference is AxisReference.target:
        v = _target_axis(geometry, target_dep, phase.name)
    elif ax.reference is AxisReference.phase_entry:
        v = np.asarray(R_entry, dtype=float) @ e
    else:
        if ax.direction is None:
            raise StrepInputError(
                f"phase '{phase.name}': axis.reference 'world' needs axis.direction"
            )
        v = np.asarray(ax.direction, dtype=float)
    if not np.linalg.norm(v) > 0:
        raise StrepInputError(f"phase '{phase.name}': the axis reference direction is zero")
    return PhaseSpec(
        mode=OrientationMode.axis_constrained,
        axis_object=e,
        axis_world=v / np.linalg.norm(v),
        relation=ax.relation,
        fixed_residual=policy.residual is ResidualPolicy.fixed_from_video,
        **common,  # type: ignore[arg-type]
    )


def _checked_poses(
    T_world_obj_src: np.ndarray, T_world_obj0_dep: np.ndarray, fps: float
) -> tuple[np.ndarray, np.ndarray]:
    """(tau^s (N, 4, 4), T^d(0) (4, 4)) as float arrays; StrepInputError when malformed."""
    T_src = np.asarray(T_world_obj_src, dtype=float)
    if T_src.ndim != 3 or T_src.shape[1:] != (4, 4) or T_src.shape[0] < 1:
        raise StrepInputError(f"source trajectory must be (N, 4, 4), got shape {T_src.shape}")
    T0_dep = np.asarray(T_world_obj0_dep, dtype=float)
    if T0_dep.shape != (4, 4) or not is_rigid(T0_dep, atol=1e-4):
        raise StrepInputError("deployment initial object pose must be a (4, 4) rigid transform")
    if not (np.isfinite(fps) and fps > 0):
        raise StrepInputError(f"fps must be positive, got {fps}")
    return T_src, T0_dep


def build_reference(
    T_world_obj_src: np.ndarray,
    phases: Sequence[Phase],
    policies: Sequence[OrientationPolicy | None],
    geometry: str,
    target_src: Target,
    target_dep: Target,
    T_world_obj0_dep: np.ndarray,
    *,
    fps: float,
    contact_offset_m: float = 0.0,
    press_depth_m: float = 0.0,
) -> ObjectReference:
    """tau-hat^d: the deployment object reference at the source frames of the phases.

    ``T_world_obj_src`` (N, 4, 4): tau^s indexed by source frame (world frame of the
    source scene); ``phases``: the skill's phases (inclusive, contiguous windows);
    ``policies``: the deployment orientation policy c_k^d per phase (None = free);
    ``geometry``, ``target_src``, ``target_dep``: g, Gamma_g^s, Gamma_g^d;
    ``T_world_obj0_dep`` (4, 4): T^d(0). ``contact_offset_m`` h and ``press_depth_m``
    are for the plane rule (SPEC section 5). Samples are the frames
    phases[0].frames[0] .. phases[-1].frames[1]. Raises ``StrepInputError`` on
    inconsistent input.
    """
    T_src, T0_dep = _checked_poses(T_world_obj_src, T_world_obj0_dep, fps)
    _check_phases(phases, policies, T_src.shape[0])

    def target_rule(a: int, b: int) -> np.ndarray:
        return transfer_to_target(
            geometry,
            T_src[a : b + 1],
            target_src,
            target_dep,
            p0_src=T_src[0, :3, 3],
            p0_dep=T0_dep[:3, 3],
            contact_offset_m=contact_offset_m,
            press_depth_m=press_depth_m,
        )

    segments = _phase_segments(T_src, T0_dep, phases, target_rule)
    specs = tuple(
        resolve_phase_spec(ph, pol, geometry, target_dep, seg[0, :3, :3])
        for ph, pol, seg in zip(phases, policies, segments, strict=True)
    )
    T_ref = np.concatenate(segments, axis=0)
    phase_idx = np.concatenate(
        [np.full(ph.frames[1] - ph.frames[0] + 1, k, dtype=np.int64) for k, ph in enumerate(phases)]
    )
    return ObjectReference(
        T_world_obj=T_ref,
        phase=phase_idx,
        phases=specs,
        fps=float(fps),
        first_frame=int(phases[0].frames[0]),
    )


def _phase_segments(
    T_src: np.ndarray,
    T0_dep: np.ndarray,
    phases: Sequence[Phase],
    target_rule: Callable[[int, int], np.ndarray],
) -> list[np.ndarray]:
    """Each phase's reference segment (frames a..b, (b - a + 1, 4, 4), world frame), in
    order: ``target_rule(a, b)`` for a ``target`` phase, ``phase_initial`` from the entry
    pose of the module docstring otherwise; a transition is built together with the
    phase it leads into (its goal is that phase's first pose)."""
    segments: list[np.ndarray | None] = [None] * len(phases)
    prev_end: np.ndarray | None = None
    for k, ph in enumerate(phases):
        a, b = ph.frames
        if segments[k] is not None:  # already built as a transition's goal
            seg = segments[k]
        elif ph.motion is MotionSource.transition:
            start = T0_dep if prev_end is None else prev_end
            start_src = T_src[0] if prev_end is None else T_src[a - 1]
            nxt = phases[k + 1]
            c, d = nxt.frames
            if nxt.reference is Reference.target:
                goal_seg = target_rule(c, d)
            else:  # phase_initial: carry the source displacement across the transition
                entry = start @ invert(start_src) @ T_src[c]
                goal_seg = phase_initial(T_src[c : d + 1], entry)
            segments[k + 1] = goal_seg
            seg = transition_phase(start, goal_seg[0], b - a + 1, starts_at_rest=prev_end is None)
        elif ph.reference is Reference.target:
            seg = target_rule(a, b)
        else:
            # T_hat(t_start): the deployment phase-entry pose (see the module docstring)
            entry = T0_dep if prev_end is None else prev_end @ invert(T_src[a - 1]) @ T_src[a]
            seg = phase_initial(T_src[a : b + 1], entry)
        assert seg is not None
        segments[k] = seg
        prev_end = seg[-1]
    return [seg for seg in segments if seg is not None]
