"""Does the grounded axis agree with the axis the demonstrated motion turns about?

An ``axis`` skill's source target (a hinge) is grounded from the VLM's cue pixels lifted
with the frame-0 depth; the recovered object motion shows the hinge independently: a
part turning about a fixed axis has that axis as the rotation axis of every frame's
motion ``M_t = T_world_obj(t) T_world_obj(0)^-1`` (world frame, metres). When the two
disagree in direction by delta, the transfer (which rotates the source axis onto the
deployment's) tilts the replayed motion by delta: a point r from the hinge turned by
theta then leaves the demonstrated path by about ``2 r sin(theta / 2) sin(delta)``.
That is the expected error this check compares with the tolerance compile holds the
phase to. Only the direction is compared: the cue line is drawn on the part's face, a
known offset in front of the hinge line, and the transfer's offsets cancel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The motion must turn at least this much for its axis to be determined [deg].
MIN_TURN_DEG = 15.0

#: The share of the phase tolerance a deployment hinge cue may spend on its own before
#: the registered source axis replaces it: the axis is one error source among several
#: (registration, tracking), so it gets half of the budget, not all of it.
DEPLOY_AXIS_BUDGET = 0.5


def motion_rotation_axis(T_world_obj: np.ndarray) -> tuple[np.ndarray, float] | None:
    """(unit rotation axis (3,) world, largest turn [deg]) of a trajectory (N, 4, 4), or None
    when it turns less than ``MIN_TURN_DEG``.

    The axis is the turn-weighted mean of the per-frame rotation vectors of ``M_t``, each
    signed to agree with the largest (a hinge turns one way).
    """
    from scipy.spatial.transform import Rotation

    T = np.asarray(T_world_obj, dtype=float)
    M = T[:, :3, :3] @ T[0, :3, :3].T
    rv = Rotation.from_matrix(M).as_rotvec()
    ang = np.linalg.norm(rv, axis=1)
    k = int(np.argmax(ang))
    if np.degrees(ang[k]) < MIN_TURN_DEG:
        return None
    sel = ang >= np.radians(MIN_TURN_DEG) / 2
    ref = rv[k] / ang[k]
    signs = np.sign(rv[sel] @ ref)
    axis = (rv[sel] * signs[:, None]).sum(axis=0)
    return axis / np.linalg.norm(axis), float(np.degrees(ang[k]))


def hinge_disagreement(
    direction: np.ndarray, T_world_obj: np.ndarray, points_world: np.ndarray
) -> tuple[float, float, float] | None:
    """(angle between the grounded axis and the motion's [deg], largest turn [deg], the
    path error it implies [m]) or None when the motion does not turn enough to tell.

    ``direction`` (3,) the grounded axis (world); ``points_world`` (K, 3) the object's
    cloud at frame 0 (its largest extent across the axis is the lever r).
    """
    got = motion_rotation_axis(T_world_obj)
    if got is None:
        return None
    axis, turn = got
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    delta = float(np.degrees(np.arccos(min(1.0, abs(float(axis @ d))))))
    return delta, turn, path_error(points_world, axis, turn, delta)


def path_error(points_world: np.ndarray, axis: np.ndarray, turn: float, delta: float) -> float:
    """How far [m] a turn of ``turn`` deg about ``axis`` (world, unit) leaves its path when
    replayed about an axis ``delta`` deg off it: ``e = 2 r sin(theta / 2) sin(delta)``, the
    lever r from the object's cloud ``points_world`` (K, 3) at frame 0 (:func:`_lever`)."""
    err = 2.0 * _lever(points_world, axis) * np.sin(np.radians(turn) / 2)
    err *= np.sin(np.radians(delta))
    return float(err)


def _lever(points_world: np.ndarray, axis: np.ndarray) -> float:
    """The lever r [m]: the cloud's largest extent across the axis (a door hinged at its
    edge turns its far edge at about its width)."""
    pts = np.asarray(points_world, dtype=float)
    return float(np.ptp(pts @ _perp(axis), axis=0).max()) if len(pts) else 0.0


def _perp(axis: np.ndarray) -> np.ndarray:
    """(3, 2) an orthonormal basis of the plane perpendicular to ``axis``."""
    e = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, e)
    u /= np.linalg.norm(u)
    return np.column_stack([u, np.cross(axis, u)])


@dataclass(frozen=True)
class HingeCheck:
    """The outcome of :func:`check_hinge`: the warning (None when the axes agree within
    the tolerance) and the direction to use (world, unit; the grounded one when they
    agree, the motion's, signed like the grounded one, when they do not)."""

    warning: str | None
    direction: np.ndarray
    corrected: bool


def check_hinge(
    direction: np.ndarray,
    T_world_obj: np.ndarray,
    points_world: np.ndarray,
    *,
    tol_pos_m: float,
    label: str = "axis",
) -> HingeCheck:
    """The grounded axis checked against the demonstrated turn; when they disagree by more
    than the phase tolerance allows, the motion's rotation axis replaces the cue's
    direction (a hinge turns about one axis, and a large turn fixes its direction to a
    fraction of a degree, while a few cue pixels lifted with depth near an edge do not).
    Only the direction: the line's point stays the cue's (the module docstring)."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    warning = hinge_warning(d, T_world_obj, points_world, tol_pos_m=tol_pos_m, label=label)
    got = motion_rotation_axis(T_world_obj) if warning is not None else None
    if warning is None or got is None:
        return HingeCheck(warning, d, False)
    axis = got[0] * (1.0 if float(got[0] @ d) >= 0 else -1.0)
    return HingeCheck(
        f"{warning}; the skill uses the motion's axis direction instead (the cue's origin kept)",
        axis,
        True,
    )


def hinge_warning(
    direction: np.ndarray,
    T_world_obj: np.ndarray,
    points_world: np.ndarray,
    *,
    tol_pos_m: float,
    label: str = "axis",
) -> str | None:
    """A sentence when the grounded axis and the demonstrated turn disagree by more than
    the phase tolerance allows (see the module docstring), else None."""
    got = hinge_disagreement(direction, T_world_obj, points_world)
    if got is None:
        return None
    delta, turn, err = got
    if not np.isfinite(tol_pos_m) or err <= tol_pos_m:
        return None
    return (
        f"the {label} grounded from the cue pixels is {delta:.1f} deg off the axis the "
        f"object turns about in the video ({turn:.0f} deg turn): replayed about it, the "
        f"motion would leave its path by ~{err * 1000:.0f} mm (tolerance "
        f"{tol_pos_m * 1000:.0f} mm); the cue's depth is suspect (a face seen at a grazing "
        "angle, or the cue off the part)"
    )


def check_deployment_axis(
    cue_direction: np.ndarray,
    registered_direction: np.ndarray,
    T_world_obj_src: np.ndarray,
    points_world_src: np.ndarray,
    *,
    tol_pos_m: float,
    label: str = "axis",
) -> HingeCheck:
    """The deployment's axis from its cue pixels against the skill's source axis carried
    over by a source -> deployment registration of the hinged structure (both world,
    unit): the manipulated part's (adapt's object frame; a rotation about the hinge maps
    the hinge onto itself, so the part's registration carries its direction whatever
    the part's opening) or the hinged body's. When replaying the
    source turn (``T_world_obj_src`` (N, 4, 4), its cloud ``points_world_src`` (K, 3) at
    frame 0) about one instead of the other would move the path by more than
    ``DEPLOY_AXIS_BUDGET * tol_pos_m`` (the module docstring's
    ``2 r sin(theta / 2) sin(delta)``), the registered direction is used: hundreds of
    registered points fix it better than a few cue pixels lifted with depth near the
    body's edge."""
    d = np.asarray(cue_direction, dtype=float)
    d = d / np.linalg.norm(d)
    reg = np.asarray(registered_direction, dtype=float)
    reg = reg / np.linalg.norm(reg)
    got = motion_rotation_axis(T_world_obj_src)
    if got is None or not np.isfinite(tol_pos_m):
        return HingeCheck(None, d, False)
    axis, turn = got
    delta = float(np.degrees(np.arccos(min(1.0, abs(float(reg @ d))))))
    err = path_error(points_world_src, axis, turn, delta)  # e = 2 r sin(theta / 2) sin(delta)
    if err <= DEPLOY_AXIS_BUDGET * tol_pos_m:
        return HingeCheck(None, d, False)
    signed = reg * (1.0 if float(reg @ d) >= 0 else -1.0)
    return HingeCheck(
        f"the deployment {label} grounded from the cue pixels is {delta:.1f} deg off the "
        f"skill's source axis carried over by registration: replaying the {turn:.0f} deg "
        f"turn about it would move the path by ~{err * 1000:.0f} mm (more than half the "
        f"{tol_pos_m * 1000:.0f} mm tolerance); the registered direction is used (the cue's origin "
        "kept)",
        signed,
        True,
    )
