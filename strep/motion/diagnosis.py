"""Self-diagnosis of motion recovery: what was fitted, how sure it is, and when to say so.

``MotionDiagnosis`` travels with the recovered trajectory: into ``trajectory.npz``
(arrays ``bound_pos_m``, ``bound_rot_deg`` and the scalars below, prefixed
``diag_``), into the skill's provenance (``provenance.motion``) and from there into
``plan.json``. :func:`motion_warnings` turns it into sentences naming the cause and the
expected error when the per-frame error bound exceeds the tolerances compile holds
retained phases to (``OptimizerSettings.tracking_tol_*``).

The bound (per frame, relative object motion A_t = T(t) T(0)^-1 at the object's
centroid) is 3 sigma_theta + 3 sigma_reg + ambiguity: sigma_theta the first-order
spread of the motion under the depth parameters' covariance, sigma_reg the rigid
registration's own noise (inlier RMS / sqrt(inliers), combined with a typical frame's
for the re-anchoring on the smoothed frame 0; over the object's radius of gyration for
the rotation), ambiguity the largest difference to a depth model the
evidence does not rule out. Bridged frames get their neighbours' bound plus half the
motion across the gap (the interpolation cannot know what happened there).

The registration's rotation noise is not the same about every axis: rigid registration
of points x_i (centred, object frame) with isotropic noise sigma has the rotation
covariance sigma^2 J^-1, J = sum_i (|x_i|^2 I - x_i x_i^T) (the tracks' inertia). A thin
bar's tracks lie within a centimetre or two of its long axis, so rotation about that
axis is observed through a short lever (J small about it) and about the other two
through the bar's length. :func:`rotation_gains` normalises sigma^2 J^-1 so that a
compact (isotropic) cloud has gain 1 about every axis: the radius-of-gyration bound
above. ``bound_rot_deg`` is the bound about the weakest axis (the largest gain: never
below the isotropic bound), ``bound_tilt_deg`` the bound on the tilt of each object-frame
basis axis (x, y, z): the rotations perpendicular to it, what an ``axis_constrained``
phase is held to (the rotation about its axis is left to the residual policy).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Sigmas of the depth parameters' spread in the bound (one draw shared by all frames).
K_SIGMA = 3.0
#: Family-wise miss rate of the per-frame registration-noise term over all frames.
ALPHA_FRAMES = 0.05
#: Calibration factors on the position / rotation bound, measured by
#: ``benchmarks/bound_coverage.py`` (docs/motion.md).
CALIBRATION_POS = 4.5
CALIBRATION_ROT = 3.3


def k_frames(n_frames: int, alpha: float = ALPHA_FRAMES) -> float:
    """Normal quantile covering every one of ``n_frames`` independent errors with prob. 1 - alpha.

    Sidak-style two-sided quantile Phi^-1(1 - alpha / (2 n)), for the registration noise
    that is independent from frame to frame (2.7 at 7 frames, 3.5 at 100).
    """
    from scipy.stats import norm

    return float(norm.ppf(1.0 - alpha / (2.0 * max(int(n_frames), 1))))


@dataclass(frozen=True)
class MotionDiagnosis:
    """Diagnostics of one recovery (lengths in metres, angles in degrees).

    ``model``: the chosen depth model (``metric`` when the flow needed none), e.g.
    ``affine`` or ``inverse-affine+drift3``; ``params`` / ``param_std`` its parameters
    and their standard deviations; ``candidates``: every candidate's name, BIC and
    parameters; ``gain_source``: where the per-frame gain came from; ``rigidity_rms_m``:
    RMS residual of the object's tracks after the per-frame rigid motion (the rigidity
    residual); ``depth_rms_m``: RMS frame-0 depth residual; ``depth_inlier_fraction``
    (frame-0 depth rows within 3 sigma), ``rigid_inlier_fraction`` (visible object tracks
    that are rigid inliers, mean over frames); ``bridged_frames``; ``bound_pos_m`` /
    ``bound_rot_deg`` (N,) the per-frame error bound of the relative motion (rotation:
    about the weakest axis); ``bound_tilt_deg``: per object-frame basis axis ``x``,
    ``y``, ``z``, the per-frame bound (N,) on that axis's tilt; ``rot_gains`` (3, 3) the
    registration's rotation-noise gain matrix G in the object frame (:func:`rotation_gains`);
    ``depth_refined`` (N,) bool the frames whose motion was refined on their own depth
    (``strep.motion.surface_refine``; None when the scene has no per-frame depth).
    """

    model: str
    params: dict[str, float]
    param_std: dict[str, float]
    candidates: list[dict[str, Any]]
    gain_source: str
    rigidity_rms_m: float
    depth_rms_m: float
    depth_inlier_fraction: float
    rigid_inlier_fraction: float
    bridged_frames: int
    bound_pos_m: np.ndarray
    bound_rot_deg: np.ndarray
    causes: list[str] = field(default_factory=list)
    bound_tilt_deg: dict[str, np.ndarray] = field(default_factory=dict)
    rot_gains: np.ndarray | None = None
    depth_refined: np.ndarray | None = None

    @property
    def max_bound_pos_m(self) -> float:
        return float(np.max(self.bound_pos_m)) if self.bound_pos_m.size else 0.0

    @property
    def max_bound_rot_deg(self) -> float:
        return float(np.max(self.bound_rot_deg)) if self.bound_rot_deg.size else 0.0

    def record(self) -> dict[str, Any]:
        """JSON-safe summary (the skill's ``provenance.motion``)."""

        def r(x: float, n: int = 6) -> float | None:
            return round(float(x), n) if np.isfinite(x) else None

        return {
            "depth_model": self.model,
            "params": {k: r(v, 8) for k, v in self.params.items()},
            "param_std": {k: r(v, 8) for k, v in self.param_std.items()},
            "candidates": self.candidates,
            "gain_source": self.gain_source,
            "rigidity_rms_m": r(self.rigidity_rms_m),
            "depth_rms_m": r(self.depth_rms_m),
            "depth_inlier_fraction": r(self.depth_inlier_fraction, 4),
            "rigid_inlier_fraction": r(self.rigid_inlier_fraction, 4),
            "bridged_frames": int(self.bridged_frames),
            "bound_pos_max_m": r(self.max_bound_pos_m),
            "bound_rot_max_deg": r(self.max_bound_rot_deg, 4),
            "bound_tilt_max_deg": {
                k: r(float(np.max(v)) if v.size else 0.0, 4) for k, v in self.bound_tilt_deg.items()
            },
            "causes": list(self.causes),
            **(
                {}
                if self.depth_refined is None
                else {"depth_refined_frames": int(np.sum(self.depth_refined))}
            ),
        }

    def npz_arrays(self) -> dict[str, Any]:
        """The arrays and scalars this adds to ``trajectory.npz``."""
        return {
            "bound_pos_m": np.asarray(self.bound_pos_m, dtype=np.float64),
            "bound_rot_deg": np.asarray(self.bound_rot_deg, dtype=np.float64),
            "diag_depth_model": np.asarray(self.model),
            "diag_param_names": np.asarray(list(self.params), dtype=str),
            "diag_params": np.asarray(list(self.params.values()), dtype=np.float64),
            "diag_param_std": np.asarray(list(self.param_std.values()), dtype=np.float64),
            "diag_rigidity_rms_m": np.float64(self.rigidity_rms_m),
            "diag_depth_inlier_fraction": np.float64(self.depth_inlier_fraction),
            "diag_rigid_inlier_fraction": np.float64(self.rigid_inlier_fraction),
            "diag_bridged_frames": np.int64(self.bridged_frames),
            **{
                f"bound_tilt_{k}_deg": np.asarray(v, np.float64)
                for k, v in self.bound_tilt_deg.items()
            },
            **({} if self.rot_gains is None else {"diag_rot_gains": np.asarray(self.rot_gains)}),
            **(
                {}
                if self.depth_refined is None
                else {"diag_depth_refined": np.asarray(self.depth_refined, bool)}
            ),
        }


#: Object-frame basis axes whose tilt bound is recorded.
BASIS_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def rotation_gains(X0: np.ndarray) -> np.ndarray:
    """Rotation-noise gain matrix G (3, 3) of rigid registration on points X0 (M, 3) [m].

    G = (2/3) M r_g^2 J^-1 with J = sum_i (|x_i|^2 I - x_i x_i^T) about the centroid and
    r_g the radius of gyration: the registration's rotation covariance sigma^2 J^-1 over
    the isotropic approximation's sigma^2 / (M r_g^2) per axis. sqrt(u^T G u) is the gain
    about the unit axis u; G = I for an isotropic cloud. Points on a line (J singular about
    it) get a gain of 1e3 about that axis (the bound then saturates: unidentifiable).
    """
    X = np.asarray(X0, dtype=float)
    x = X - X.mean(axis=0)
    M = len(x)
    r2 = float(np.mean(np.sum(x**2, axis=1))) if M else 0.0
    if M < 3 or r2 <= 0.0:
        return np.eye(3)
    J = np.sum(x**2) * np.eye(3) - x.T @ x
    w, V = np.linalg.eigh(J)
    g = (2.0 / 3.0) * M * r2 / np.maximum(w, (2.0 / 3.0) * M * r2 * 1e-6)
    return np.asarray((V * g) @ V.T)


def gain_full(G: np.ndarray) -> float:
    """The gain about the weakest axis, sqrt(lambda_max(G))."""
    return float(np.sqrt(np.linalg.eigvalsh(G)[-1]))


def gain_tilt(G: np.ndarray, axis: np.ndarray) -> float:
    """The gain on the tilt of the unit object axis e: the rotations perpendicular to it.

    sqrt(lambda_max(P G P)), P = I - e e^T (a rotation delta tilts e by |delta x e|).
    """
    e = np.asarray(axis, dtype=float)
    e = e / np.linalg.norm(e)
    P = np.eye(3) - np.outer(e, e)
    return float(np.sqrt(max(np.linalg.eigvalsh(P @ G @ P)[-1], 0.0)))


def weak_axis(G: np.ndarray) -> tuple[np.ndarray, float, float]:
    """(the weakest axis (3,), its gain, the gain of the strongest axis) of G."""
    w, V = np.linalg.eigh(G)
    return V[:, -1], float(np.sqrt(w[-1])), float(np.sqrt(max(w[0], 0.0)))


def error_bound(
    spread_pos_m: np.ndarray,
    spread_rot_rad: np.ndarray,
    ambiguity_pos_m: np.ndarray,
    ambiguity_rot_rad: np.ndarray,
    residual_rms_m: np.ndarray,
    inliers: np.ndarray,
    lever_m: float,
    bridged: np.ndarray,
    T_rel: np.ndarray,
    rot_gain: float | np.ndarray = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame bound (N,) on the relative motion's centroid [m] and rotation [deg].

    See the module docstring. ``residual_rms_m`` / ``inliers`` (N,) of the registration,
    ``lever_m`` the object tracks' radius of gyration, ``bridged`` (N,) bool, ``T_rel``
    (N, 4, 4) the recovered relative motion (for the bridged frames' gap term);
    ``rot_gain`` multiplies the registration's rotation noise (:func:`rotation_gains`:
    1 for the isotropic bound, ``gain_full`` for the weakest axis, ``gain_tilt`` for an
    axis's tilt; or one per frame (N,), as after the depth refinement).
    """
    n = np.maximum(np.asarray(inliers, dtype=float), 1.0)
    rms = np.nan_to_num(np.asarray(residual_rms_m, dtype=float), nan=0.0)
    reg_p = rms / np.sqrt(n)
    # the trajectory is re-anchored on its smoothed frame 0, whose own registration-level
    # error then offsets every frame: add a typical frame's registration noise
    anchor = float(np.median(reg_p[1:][rms[1:] > 0])) if np.any(rms[1:] > 0) else 0.0
    reg_p = np.hypot(reg_p, anchor)
    reg_r = rot_gain * reg_p / max(lever_m, 1e-3)
    k = k_frames(reg_p.size)
    bp = CALIBRATION_POS * (np.hypot(K_SIGMA * spread_pos_m, k * reg_p) + ambiguity_pos_m)
    br = CALIBRATION_ROT * (np.hypot(K_SIGMA * spread_rot_rad, k * reg_r) + ambiguity_rot_rad)
    br = np.minimum(br, np.pi)  # a rotation error is at most 180 deg
    bp[0] = br[0] = 0.0
    b = np.flatnonzero(bridged)
    if b.size:
        good = np.flatnonzero(~bridged)
        t = np.arange(bp.size)
        for start, stop in _runs(b):
            lo = good[good < start].max() if np.any(good < start) else good.min()
            hi = good[good > stop].min() if np.any(good > stop) else good.max()
            gap_p = np.linalg.norm(T_rel[hi, :3, 3] - T_rel[lo, :3, 3])
            cos = (np.trace(T_rel[hi, :3, :3] @ T_rel[lo, :3, :3].T) - 1.0) / 2.0
            gap_r = float(np.arccos(np.clip(cos, -1.0, 1.0)))
            sl = (t >= start) & (t <= stop)
            bp[sl] = max(bp[lo], bp[hi]) + 0.5 * gap_p
            br[sl] = max(br[lo], br[hi]) + 0.5 * gap_r
    return bp, np.degrees(br)


def _runs(idx: np.ndarray) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for i in idx.tolist():
        if out and i == out[-1][1] + 1:
            out[-1] = (out[-1][0], i)
        else:
            out.append((i, i))
    return out


def motion_warnings(
    record: dict[str, Any],
    *,
    tol_pos_m: float,
    tol_rot_deg: float,
    rot_axis: Any = None,
) -> list[str]:
    """Warnings (sentences) for a diagnosis ``record`` whose bound exceeds the tolerances.

    ``tol_pos_m`` / ``tol_rot_deg``: what compile holds retained phases to. ``rot_axis``:
    the object axis (unit 3-vector, object frame) when every retained phase that holds
    rotation is ``axis_constrained`` about it (:func:`phase_rotation_axis`): then only that
    axis's tilt bound is held to the tolerance (an object-frame basis axis; another axis
    falls back to the bound about the weakest axis). Names the cause
    (``record['causes']``, else the depth model's uncertainty) and the expected error.
    """
    out: list[str] = []
    bp = record.get("bound_pos_max_m")
    br = record.get("bound_rot_max_deg")
    causes = record.get("causes") or []
    cause = (
        "; ".join(causes)
        if causes
        else (f"the {record.get('depth_model')} depth alignment is uncertain")
    )
    if bp is not None and bp > tol_pos_m:
        out.append(
            f"recovered object motion may be off by up to {bp * 1000:.0f} mm "
            f"(> {tol_pos_m * 1000:.0f} mm tolerance): {cause}"
        )
    what = "recovered object rotation"
    if rot_axis is not None:
        name = _basis_name(rot_axis)
        tilt = (record.get("bound_tilt_max_deg") or {}).get(name) if name else None
        if tilt is not None:
            br = tilt
            what = f"recovered tilt of the object's {name} axis"
            # the weak axis's own rotation does not tilt it: name what does
            rest = [c for c in causes if "is weakly observed" not in c]
            rig = record.get("rigidity_rms_m")
            cause = (
                "; ".join(rest)
                if rest
                else "the registration noise of the object's tracks"
                + (f" (rigidity residual {rig * 1000:.1f} mm RMS)" if rig is not None else "")
            )
    if br is not None and br > tol_rot_deg:
        out.append(
            f"{what} may be off by up to {br:.1f} deg (> {tol_rot_deg:.1f} deg tolerance): {cause}"
        )
    return out


def _basis_name(axis: Any) -> str | None:
    """'x', 'y' or 'z' when ``axis`` is (+-) that object-frame basis axis, else None."""
    a = np.asarray(axis, dtype=float).reshape(-1)
    if a.size != 3 or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
        return None
    a = a / np.linalg.norm(a)
    for name, e in BASIS_AXES.items():
        if abs(float(a @ np.asarray(e))) > 1.0 - 1e-6:
            return name
    return None


def phase_rotation_axis(phases: list[Any]) -> tuple[float, float, float] | None:
    """The object axis whose tilt the retained phases hold, or None.

    An axis when every retained phase with an orientation requirement is
    ``axis_constrained`` about the same object axis (``axis_constrained`` checks only that
    axis's direction; the rotation about it is the residual policy's, never a tolerance),
    None when a phase tracks the full rotation, the axes differ, or none holds rotation.
    """
    axes: list[tuple[float, float, float]] = []
    for p in phases:
        if getattr(p.motion, "value", p.motion) != "retain_video":
            continue
        o = getattr(p, "orientation", None)
        mode = getattr(getattr(o, "mode", None), "value", getattr(o, "mode", None))
        if mode == "full_tracking":
            return None
        if mode == "axis_constrained" and o is not None and o.axis is not None:
            axes.append(tuple(float(v) for v in o.axis.object_axis))  # type: ignore[arg-type]
    if not axes or any(np.linalg.norm(np.subtract(a, axes[0])) > 1e-6 for a in axes):
        return None
    return axes[0]


def phase_tolerances(phases: list[Any], settings: Any) -> tuple[float, float]:
    """(position [m], rotation [deg]) tolerances compile holds the retained phases to.

    ``phases``: the skill's phases; ``settings``: ``OptimizerSettings``. The rotation
    tolerance is the strictest of the retained phases' orientation modes (axis or full
    tracking); inf when no retained phase has one (and inf for both with no retained phase).
    """
    retained = [p for p in phases if getattr(p.motion, "value", p.motion) == "retain_video"]
    if not retained:
        return float("inf"), float("inf")
    rot = float("inf")
    for p in retained:
        mode = getattr(getattr(p, "orientation", None), "mode", None)
        mode = getattr(mode, "value", mode)
        if mode == "axis_constrained":
            rot = min(rot, float(settings.tracking_tol_axis_deg))
        elif mode == "full_tracking":
            rot = min(rot, float(settings.tracking_tol_full_deg))
    return float(settings.tracking_tol_pos_m), rot
