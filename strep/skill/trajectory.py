"""Reading a skill's ``trajectory.npz``: the source object trajectory tau^s (SPEC section 5).

The one loader of the file, used by ``strep validate`` and ``strep compile``. Arrays:
``poses`` (N >= 2, 4, 4) float, ``T_world_object`` per video frame (world frame, metres),
each a rigid transform (orthonormal rotation with det +1, last row ``[0, 0, 0, 1]``);
``fps`` () positive finite, frames per second. Anything else is a
:class:`~strep.errors.StrepInputError` naming the file and the array.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from strep.errors import StrepInputError
from strep.fileio import read_npz

#: Largest ``|R R^T - I|`` entry / ``|det R - 1|`` accepted for a pose's rotation.
RIGID_TOL = 1e-5


def rigid_violation(poses: np.ndarray) -> tuple[int, str] | None:
    """First frame of ``poses`` (N, 4, 4) that is not a rigid transform, and why; else None."""
    R = poses[:, :3, :3]
    big = np.abs(R).max(axis=(1, 2)) > 1.0 + RIGID_TOL  # a rotation's entries lie in [-1, 1]
    if np.any(big):
        k = int(np.argmax(big))
        return k, f"rotation is not rigid (an entry of {np.abs(R[k]).max():.3g} > 1)"
    ortho = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    row = np.abs(poses[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    for k in range(poses.shape[0]):
        if ortho[k] > RIGID_TOL or abs(det[k] - 1.0) > RIGID_TOL:
            return k, f"rotation is not rigid (|R R^T - I| = {ortho[k]:.3g}, det R = {det[k]:.4g})"
        if row[k] > RIGID_TOL:
            return k, f"last row is {poses[k, 3].tolist()}, expected [0, 0, 0, 1]"
    return None


def load_trajectory(path: str | os.PathLike[str]) -> tuple[np.ndarray, float]:
    """``(poses (N, 4, 4) float64, fps)`` of a skill's ``trajectory.npz``; see the module doc."""
    p = Path(path)
    arrays = read_npz(p, what="skill trajectory")
    for key in ("poses", "fps"):
        if key not in arrays:
            have = ", ".join(sorted(arrays)) or "nothing"
            raise StrepInputError(f"{p}: missing array '{key}' (has: {have})")
    poses, fps_arr = arrays["poses"], arrays["fps"]
    if not (np.issubdtype(poses.dtype, np.floating) or np.issubdtype(poses.dtype, np.integer)):
        raise StrepInputError(f"{p}: 'poses' must be a float array, got dtype {poses.dtype}")
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or poses.shape[0] < 2:
        raise StrepInputError(f"{p}: 'poses' must be (N>=2, 4, 4), got {poses.shape}")
    poses = poses.astype(np.float64)
    if not np.all(np.isfinite(poses)):
        k = int(np.argwhere(~np.isfinite(poses))[0][0])
        raise StrepInputError(f"{p}: 'poses' frame {k} holds NaN or inf")
    if fps_arr.size != 1 or not (
        np.issubdtype(fps_arr.dtype, np.floating) or np.issubdtype(fps_arr.dtype, np.integer)
    ):
        raise StrepInputError(
            f"{p}: 'fps' must be a scalar number, got {fps_arr.dtype} {fps_arr.shape}"
        )
    fps = float(fps_arr.reshape(()))
    if not (np.isfinite(fps) and 0 < fps <= 10000):
        raise StrepInputError(f"{p}: 'fps' must be in (0, 10000], got {fps}")
    bad = rigid_violation(poses)
    if bad is not None:
        raise StrepInputError(f"{p}: 'poses' frame {bad[0]}: {bad[1]}")
    return poses, fps
