"""Geometry-specific transfer rules (paper Sec. III.D, "Geometry-conditioned motion transfer").

Pure functions re-instantiating a source object trajectory T^s(t) (M, 4, 4), world
frame, in the deployment scene. ``strep.transfer.build`` applies them phase by phase;
:func:`transfer_to_target` calls the geometry's own rule (its module in
``strep.skill.geometries``), which the bundled ones build from the functions here.

* ``phase_initial``: Delta T_k^s(t) = T^s(t_start)^-1 T^s(t),
  T_hat_k^d(t) = T_hat_k^d(t_start) Delta T_k^s(t).
* ``target``: R_hat^d(t) = R_g^{s->d} R^s(t),
  p_hat^d(t) = p_g^d + R_g^{s->d} P_g^s (p^s(t) - p_g^s), with per geometry

  =============  =================================================  ==============
  g              R_g^{s->d}                                         P_g^s
  =============  =================================================  ==============
  point          I                                                  I
  point_normal   R_min(n^s, n^d)                                    I
  plane          R_min(n^s, n^d)                                    I - n^s n^s^T
  axis           R(a^d, theta) R_min(a^s, a^d)                      I
  full_6D_pose   R_g^d R_g^s^T  (T_hat = T_g^d T_g^s^-1 T^s(t))      I
  =============  =================================================  ==============

The plane rule follows SPEC section 5: the object frame is kept at its contact offset
h above the deployment plane (minus an optional press depth), so the contact face,
not the centroid, lies on the plane.
"""

from __future__ import annotations

import numpy as np

from strep.errors import StrepInputError
from strep.geometry.se3 import R_min, invert, make_pose, rotation_about, signed_angle
from strep.geometry.target import Target
from strep.skill.geometries import TransferInputs
from strep.skill.geometries import get as get_geometry


def _poses(T: np.ndarray, name: str = "T_src") -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise StrepInputError(f"{name} must be (M, 4, 4) poses, got shape {T.shape}")
    return T


def phase_initial(T_src: np.ndarray, T_entry_dep: np.ndarray) -> np.ndarray:
    """Phase-initial reference: T_hat^d(t) = T_hat^d(t_start) T^s(t_start)^-1 T^s(t).

    ``T_src`` (M, 4, 4): the phase's source poses, first = t_start; ``T_entry_dep``
    (4, 4): the deployment phase-entry pose T_hat^d(t_start). Returns (M, 4, 4).
    """
    T_src = _poses(T_src)
    dT = invert(T_src[0]) @ T_src  # Delta T_k^s(t)
    return np.asarray(T_entry_dep, dtype=float) @ dT


def target_transfer(
    T_src: np.ndarray,
    R_sd: np.ndarray,
    P: np.ndarray,
    p_g_src: np.ndarray,
    p_g_dep: np.ndarray,
    *,
    offset_dep: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. (target transfer): R_hat = R_sd R^s(t), p_hat = p_g^d + R_sd P (p^s(t) - p_g^s).

    ``offset_dep`` (3,), world frame, is added to p_hat (the plane rule's contact
    offset); None adds nothing. Returns (M, 4, 4).
    """
    T_src = _poses(T_src)
    R_sd = np.asarray(R_sd, dtype=float)
    d = (T_src[:, :3, 3] - np.asarray(p_g_src, dtype=float)) @ (R_sd @ np.asarray(P)).T
    p = np.asarray(p_g_dep, dtype=float) + d
    if offset_dep is not None:
        p = p + np.asarray(offset_dep, dtype=float)
    return make_pose(R_sd @ T_src[:, :3, :3], p)


def need(target: Target, field: str, which: str) -> np.ndarray:
    """The target's array ``field``; a StrepInputError naming the ``which`` target if unset."""
    value = getattr(target, field)
    if value is None:
        raise StrepInputError(f"{which} target of kind {target.kind} has no '{field}'")
    return np.asarray(value, dtype=float)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def axis_alignment(
    a_src: np.ndarray,
    a_dep: np.ndarray,
    p_g_src: np.ndarray,
    p_g_dep: np.ndarray,
    p0_src: np.ndarray,
    p0_dep: np.ndarray,
) -> tuple[np.ndarray, float]:
    """R_axis^{s->d} = R(a^d, theta) R_0 and theta, from the paper's axis equations.

    R_0 = R_min(a^s, a^d); r^s = (I - a^d a^d^T) R_0 (p_0^s - p_g^s);
    r^d = (I - a^d a^d^T)(p_0^d - p_g^d);
    theta = atan2(a^d . (r^s x r^d), r^s . r^d). theta = 0 when either radial vector
    vanishes (object on the axis).
    """
    a_s, a_d = unit(np.asarray(a_src, float)), unit(np.asarray(a_dep, float))
    R0 = R_min(a_s, a_d)
    Pd = np.eye(3) - np.outer(a_d, a_d)
    r_s = Pd @ R0 @ (np.asarray(p0_src, float) - np.asarray(p_g_src, float))
    r_d = Pd @ (np.asarray(p0_dep, float) - np.asarray(p_g_dep, float))
    if np.linalg.norm(r_s) < 1e-9 or np.linalg.norm(r_d) < 1e-9:
        theta = 0.0
    else:
        theta = signed_angle(r_s, r_d, a_d)
    return rotation_about(a_d, theta) @ R0, theta


def contact_offset(
    points_obj: np.ndarray, R_world_obj: np.ndarray, normal: np.ndarray
) -> np.ndarray:
    """h = -min_k n . (R x_k): distance along ``normal`` from the object origin to its lowest point.

    ``points_obj`` (K, 3): the object's point cloud in the object frame; ``R_world_obj``
    (3, 3) or (M, 3, 3); ``normal`` (3,) unit, world frame. Returns h [m] (scalar
    array or (M,)). This is the plane rule's contact offset of SPEC section 5.
    """
    n = unit(np.asarray(normal, dtype=float))
    R = np.asarray(R_world_obj, dtype=float)
    heights = np.asarray(points_obj, dtype=float) @ np.swapaxes(R, -1, -2) @ n  # (..., K)
    return -heights.min(axis=-1)


def transfer_to_target(
    geometry: str,
    T_src: np.ndarray,
    target_src: Target,
    target_dep: Target,
    *,
    p0_src: np.ndarray | None = None,
    p0_dep: np.ndarray | None = None,
    contact_offset_m: float = 0.0,
    press_depth_m: float = 0.0,
) -> np.ndarray:
    """Target reference for geometry ``geometry``: T_hat^d(t) (M, 4, 4) from T^s(t) (M, 4, 4).

    ``target_src`` / ``target_dep``: Gamma_g^s, Gamma_g^d (world frame). ``p0_src`` /
    ``p0_dep`` (3,): the initial object positions p_0^s, p_0^d (needed for ``axis``).
    ``contact_offset_m`` h and ``press_depth_m`` are used by ``plane`` only: the object
    origin is placed at n^d . (p_hat - p_g^d) = h - press_depth.
    """
    T_src = _poses(T_src)
    for tgt, which in ((target_src, "source"), (target_dep, "deployment")):
        if tgt.kind != geometry:
            raise StrepInputError(
                f"{which} target is of kind {tgt.kind}, but the skill's geometry is {geometry}"
            )
    inputs = TransferInputs(
        p0_src=None if p0_src is None else np.asarray(p0_src, dtype=float),
        p0_dep=None if p0_dep is None else np.asarray(p0_dep, dtype=float),
        contact_offset_m=float(contact_offset_m),
        press_depth_m=float(press_depth_m),
    )
    return get_geometry(geometry).transfer(T_src, target_src, target_dep, inputs)
