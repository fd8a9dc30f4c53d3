"""SE(3)/SO(3) helpers on numpy arrays, built on ``scipy.spatial.transform``.

Used by motion recovery (``strep.motion``), the transfer rules (``strep.transfer``)
and anything else that composes, inverts, interpolates or averages rigid transforms.
Poses are (4, 4) homogeneous matrices ``T_<to>_<from>`` (or stacks (N, 4, 4)),
rotations (3, 3) (or (N, 3, 3)), positions in metres, angles in radians unless a
function says otherwise. No quaternion algebra is done by hand: rotations go through
``scipy.spatial.transform.Rotation`` / ``Slerp``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

_EPS = 1e-12


def _unit(v: np.ndarray, name: str = "vector") -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise ValueError(f"{name} must be non-zero")
    return v / n


def make_pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """T = [[R, p], [0, 1]] from rotations (..., 3, 3) and positions (..., 3) [m]."""
    R = np.asarray(R, dtype=float)
    p = np.asarray(p, dtype=float)
    batch = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros((*batch, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def invert(T: np.ndarray) -> np.ndarray:
    """T^-1 = [[R^T, -R^T p], [0, 1]] for poses (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def compose(*Ts: np.ndarray) -> np.ndarray:
    """T_1 T_2 ... T_n, broadcasting over leading batch dimensions."""
    out = np.asarray(Ts[0], dtype=float)
    for T in Ts[1:]:
        out = out @ np.asarray(T, dtype=float)
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """x' = R x + p for points (..., K, 3) under poses (..., 4, 4)."""
    T = np.asarray(T, dtype=float)
    P = np.asarray(points, dtype=float)
    return P @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]


def rotation_about(axis: np.ndarray, angle: float | np.ndarray) -> np.ndarray:
    """R(a, theta): rotation by ``angle`` [rad] about the unit direction ``axis``.

    ``angle`` may be an array (N,), giving (N, 3, 3).
    """
    a = _unit(axis, "axis")
    theta = np.asarray(angle, dtype=float)
    return Rotation.from_rotvec(theta[..., None] * a).as_matrix()


def perpendicular(a: np.ndarray) -> np.ndarray:
    """A deterministic unit vector perpendicular to ``a``.

    a x e_i with e_i the world axis least aligned with a (ties broken by the lowest
    index), normalised. Used for the antiparallel case of ``R_min``.
    """
    a = _unit(a, "a")
    e = np.zeros(3)
    e[int(np.argmin(np.abs(a)))] = 1.0
    return _unit(np.cross(a, e))


def R_min(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """R_min(a, b): the minimum-angle rotation taking unit ``a`` to unit ``b`` (paper III.D).

    Rotation about a x b by the angle atan2(|a x b|, a . b). For b = -a the axis is
    not unique; we use ``perpendicular(a)`` (deterministic) and rotate by pi. Inputs
    are normalised; zero vectors raise ``ValueError``.
    """
    a = _unit(a, "a")
    b = _unit(b, "b")
    c = np.cross(a, b)
    s = float(np.linalg.norm(c))
    cos = float(np.dot(a, b))
    angle = float(np.arctan2(s, cos))
    if s < 1e-9:
        if cos > 0:
            return np.eye(3)
        return rotation_about(perpendicular(a), np.pi)
    return Rotation.from_rotvec(c / s * angle).as_matrix()


def signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """theta = atan2(axis . (a x b), a . b): signed angle from a to b about unit ``axis``.

    This is the rotation angle about ``axis`` taking a to b when both are
    perpendicular to it (the paper's radial vectors r^s, r^d); callers project onto
    the plane normal to ``axis`` first. Returns 0 when either vector is zero.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = _unit(axis, "axis")
    return float(np.arctan2(np.dot(n, np.cross(a, b)), np.dot(a, b)))


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray, *, degrees: bool = False) -> np.ndarray:
    """Geodesic angle |log(R_a^T R_b)| between rotations (..., 3, 3); in [0, pi] (or deg)."""
    R_rel = np.swapaxes(np.asarray(R_a, dtype=float), -1, -2) @ np.asarray(R_b, dtype=float)
    flat = R_rel.reshape(-1, 3, 3)
    ang = Rotation.from_matrix(flat).magnitude().reshape(R_rel.shape[:-2])
    return np.degrees(ang) if degrees else ang


def project_to_SO3(M: np.ndarray) -> np.ndarray:
    """Nearest proper rotation (Frobenius) to matrices (..., 3, 3), by SVD."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    d = np.sign(np.linalg.det(U @ Vt))
    U = U.copy()
    U[..., :, 2] *= d[..., None]
    return U @ Vt


def interpolate_poses(T0: np.ndarray, T1: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """T(s) = (Slerp(R0, R1; s), (1 - s) p0 + s p1) for s in [0, 1].

    ``s`` scalar gives (4, 4); ``s`` of shape (M,) gives (M, 4, 4). Rotation takes the
    shortest geodesic; position is interpolated linearly (the "slerp + lerp" rule).
    """
    T0 = np.asarray(T0, dtype=float)
    T1 = np.asarray(T1, dtype=float)
    s_arr = np.asarray(s, dtype=float)
    flat = np.atleast_1d(s_arr)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    R = slerp(np.clip(flat, 0.0, 1.0)).as_matrix()
    p = (1.0 - flat)[:, None] * T0[:3, 3] + flat[:, None] * T1[:3, 3]
    out = make_pose(R, p)
    return out[0] if s_arr.ndim == 0 else out


def interpolate_trajectory(times: np.ndarray, T: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Sample a pose trajectory T (N, 4, 4) known at increasing ``times`` (N,) at ``query``.

    Piecewise slerp + lerp between the bracketing samples; queries outside the span
    are clamped to the end poses.
    """
    times = np.asarray(times, dtype=float)
    T = np.asarray(T, dtype=float)
    q = np.clip(np.asarray(query, dtype=float), times[0], times[-1])
    if times.shape[0] == 1:
        return np.repeat(T[:1], q.shape[0], axis=0)
    R = Slerp(times, Rotation.from_matrix(T[:, :3, :3]))(q).as_matrix()
    p = np.stack([np.interp(q, times, T[:, :3, 3][:, i]) for i in range(3)], axis=-1)
    return make_pose(R, p)


def average_rotations(R: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Chordal L2 mean of rotations (N, 3, 3) (scipy ``Rotation.mean``), optional weights."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).mean(weights=weights).as_matrix()


def average_poses(T: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Mean pose of (N, 4, 4): chordal rotation mean, (weighted) arithmetic position mean."""
    T = np.asarray(T, dtype=float)
    w = None if weights is None else np.asarray(weights, dtype=float)
    p = np.average(T[:, :3, 3], axis=0, weights=w)
    return make_pose(average_rotations(T[:, :3, :3], w), p)


def log_poses(T: np.ndarray) -> np.ndarray:
    """Tangent coordinates (N, 6) = [rotation vector (rad), position (m)] of poses (N, 4, 4).

    This is the product chart SO(3) x R^3 (rotation and position treated separately),
    which matches slerp + lerp interpolation.
    """
    T = np.asarray(T, dtype=float)
    return np.concatenate([Rotation.from_matrix(T[:, :3, :3]).as_rotvec(), T[:, :3, 3]], axis=1)


def exp_poses(xi: np.ndarray) -> np.ndarray:
    """Inverse of ``log_poses``: (N, 6) [rotvec, position] -> (N, 4, 4)."""
    xi = np.asarray(xi, dtype=float)
    return make_pose(Rotation.from_rotvec(xi[:, :3]).as_matrix(), xi[:, 3:])


def pose_errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pose position error [m] and rotation error [rad] between stacks (N, 4, 4)."""
    T_a = np.asarray(T_a, dtype=float)
    T_b = np.asarray(T_b, dtype=float)
    dp = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    return dp, rotation_angle(T_a[..., :3, :3], T_b[..., :3, :3])


def is_rigid(T: np.ndarray, *, atol: float = 1e-6) -> bool:
    """True if every (..., 4, 4) is a proper rigid transform within ``atol``."""
    T = np.asarray(T, dtype=float)
    if T.shape[-2:] != (4, 4):
        return False
    R = T[..., :3, :3]
    RtR = np.swapaxes(R, -1, -2) @ R
    return bool(
        np.allclose(RtR, np.eye(3), atol=atol)
        and np.all(np.linalg.det(R) > 0)
        and np.allclose(T[..., 3, :], [0.0, 0.0, 0.0, 1.0], atol=atol)
    )
