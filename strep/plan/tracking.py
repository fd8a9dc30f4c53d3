"""Per-phase tracking errors of the final, resampled plan (plan stage, for ``plan.json``).

Compares the achieved object poses (forward kinematics composed with the grasp) with
the object reference on the plan clock, sample by sample, over the samples labelled
with each skill phase. Position error: Euclidean distance of the object frame origins
(m). Orientation error (rad) by the phase's orientation mode:

* ``full_tracking``: the angle of ``R_ref^T R_achieved``;
* ``axis_constrained``: the angle between ``R_achieved e`` and the required direction
  (``v`` aligned, ``-v`` anti_aligned; for perpendicular ``|pi/2 - angle(R e, v)|``),
  the quantity the constraint actually controls;
* ``free``: nothing is constrained; the full rotation angle is still reported, as
  information (``constrained: false``).
"""

from __future__ import annotations

import numpy as np

from strep.transfer.reference import PhaseSpec
from strep.vocab import OrientationMode, Relation


def rotation_angles(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angles (M,) of R_a^T R_b for rotation stacks (M, 3, 3), radians."""
    R = np.einsum("mji,mjk->mik", R_a, R_b)
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) * 0.5, -1.0, 1.0)
    return np.arccos(c)


def axis_errors(R: np.ndarray, spec: PhaseSpec) -> np.ndarray:
    """The axis constraint's error (M,) in radians for rotations R (M, 3, 3)."""
    assert spec.axis_object is not None and spec.axis_world is not None
    e = spec.axis_object / np.linalg.norm(spec.axis_object)
    v = spec.axis_world / np.linalg.norm(spec.axis_world)
    Re = R @ e
    ang = np.arccos(np.clip(Re @ v, -1.0, 1.0))
    if spec.relation is Relation.anti_aligned:
        return np.pi - ang
    if spec.relation is Relation.perpendicular:
        return np.abs(0.5 * np.pi - ang)
    return ang


def orientation_errors(R_ach: np.ndarray, R_ref: np.ndarray, spec: PhaseSpec) -> np.ndarray:
    """Per-sample orientation error of one phase (module docstring), radians."""
    if spec.mode is OrientationMode.axis_constrained and spec.axis_world is not None:
        return axis_errors(R_ach, spec)
    return rotation_angles(R_ref, R_ach)


def phase_tracking(
    T_achieved: np.ndarray,
    T_reference: np.ndarray,
    phase: np.ndarray,
    phases: tuple[PhaseSpec, ...] | list[PhaseSpec],
) -> list[dict[str, object]]:
    """One record per skill phase: position and orientation error statistics.

    ``T_achieved``, ``T_reference`` (M, 4, 4) world-from-object; ``phase`` (M,) labels.
    Keys: ``phase``, ``index``, ``motion``, ``mode``, ``samples``, ``position_error_m``
    {mean, max, rms}, ``orientation_error_rad`` {mean, max}, ``orientation_constrained``.
    """
    out: list[dict[str, object]] = []
    for k, spec in enumerate(phases):
        sel = np.flatnonzero(phase == k)
        rec: dict[str, object] = {
            "phase": spec.name,
            "index": k,
            "motion": str(spec.motion.value),
            "mode": str(spec.mode.value),
            "samples": int(sel.size),
            "orientation_constrained": spec.mode is not OrientationMode.free,
        }
        if sel.size:
            dp = np.linalg.norm(T_achieved[sel, :3, 3] - T_reference[sel, :3, 3], axis=1)
            dr = orientation_errors(T_achieved[sel, :3, :3], T_reference[sel, :3, :3], spec)
            rec["position_error_m"] = {
                "mean": float(dp.mean()),
                "max": float(dp.max()),
                "rms": float(np.sqrt(np.mean(dp**2))),
            }
            rec["orientation_error_rad"] = {"mean": float(dr.mean()), "max": float(dr.max())}
        out.append(rec)
    return out
