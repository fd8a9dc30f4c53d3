"""Rigid object motion tau^s from the video's 3D flow (paper Sec. III.D, "Video motion recovery").

Pipeline position: ``flow.npz`` + the grounded source object (mask, frame-0 depth,
object frame T^s(0)) -> the source rigid-body trajectory tau^s = {T^s(t)} that the
transfer rules re-instantiate. Steps:

1. **Track selection.** Tracks visible at frame 0 whose frame-0 pixel lies inside the
   object mask are the object's (SPEC section 4).
2. **Depth alignment** (skipped when the flow is ``metric``): the tracker's depth model
   (scale, affine, or affine in inverse depth; slow drift modelled when no static
   background measures the per-frame gain) chosen by evidence on the frame-0 measured
   depth, the rigidity of the object's tracks over the whole video and the static
   background (``strep.motion.alignment``, maths in ``strep.motion.depth``), with its
   covariance. Every tracker point is moved along its own viewing ray to the aligned
   depth.
3. **Rigid registration** of each frame to frame 0 in the world frame:
   X_t ~ A_t X_0 with A_t = T^s(t) T^s(0)^-1. RANSAC
   (closed-form 3-point TRIAD hypotheses, vectorised across hypotheses and frames,
   MSAC scoring on a random subset of tracks), then weighted Kabsch refinement on the
   inliers (iterated). This rejects the non-rigid hand tracks and outliers that start
   inside the mask. Frames short of visible inliers are registered on the tracker's predictions
   for occluded tracks when enough of them (``occluded_min_fraction``) agree.
4. **Bridging.** T^s(t) = A_t T^s(0). Frames with fewer than ``min_inliers`` inliers get
   a pose interpolated on SE(3) (slerp + lerp) between the nearest good frames and are
   flagged.
5. **Temporal smoothing** of the centroid path and the sign-continuous unit quaternion
   (renormalised): by default a discrete cubic smoothing spline per channel whose
   strength is chosen by generalised cross-validation, capped at a 6 Hz half-power
   cutoff (``smooth_poses``: gain 0.94 at 3 Hz at the cap, so tapping survives);
   or a zero-phase Butterworth low-pass (``smoothing="butterworth"``, ``lowpass_poses``).
6. The trajectory is re-anchored (in the object frame) so T^s(0) equals the given
   object frame exactly.
7. **Self-diagnosis** (``strep.motion.diagnosis``): the depth model, its parameters and
   uncertainty, residuals, inlier fractions, bridged frames and a per-frame error bound
   of the relative motion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from strep.errors import StrepInputError
from strep.geometry.se3 import interpolate_trajectory, is_rigid, make_pose
from strep.motion.alignment import AMBIGUOUS_BIC, DepthAlignment
from strep.motion.diagnosis import (
    BASIS_AXES,
    CALIBRATION_ROT,
    K_SIGMA,
    MotionDiagnosis,
    error_bound,
    rotation_gains,
    weak_axis,
)
from strep.motion.flow import Flow
from strep.motion.register import refine_frames, register_frames
from strep.motion.surface_refine import DepthRefinement, DepthRefineSettings
from strep.scene.camera import Camera


@dataclass(frozen=True)
class RecoverySettings:
    """Options of ``recover_object_motion`` (lengths in metres, frequencies in Hz)."""

    min_object_tracks: int = 10
    n_hypotheses: int = 128
    n_score_points: int = 192
    inlier_threshold_m: float = 0.01
    refine_iterations: int = 3
    min_inliers: int = 8
    use_occluded_tracks: bool = True
    occluded_min_fraction: float = 0.2
    smoothing: Literal["gcv_spline", "butterworth"] = "gcv_spline"
    smoothing_cutoff_hz: float | None = 6.0
    smoothing_order: int = 4
    per_frame_depth_gain: bool = True
    static_px: float = 2.0
    min_background_tracks: int = 20
    mask_margin_px: int = 5
    frame_chunk: int = 32
    outlier_frames: bool = True
    outlier_k: float = 6.0
    outlier_min_m: float = 0.004
    depth_refine: DepthRefineSettings = field(default_factory=DepthRefineSettings)
    seed: int = 0


@dataclass(frozen=True)
class MotionRecovery:
    """Result of motion recovery.

    ``T_world_obj`` (N, 4, 4) object poses T^s(t) at the video's frames, world frame;
    ``inlier_count`` (N,) rigid inliers per frame; ``residual_rms_m`` (N,) RMS inlier
    residual of the registration [m] (NaN where the frame was bridged); ``bridged``
    (N,) frames whose pose was interpolated; ``depth_scale``, ``depth_shift_m``: the
    alignment z_meas = s z_trk + b (1, 0 for metric flows); ``n_object_tracks``:
    tracks selected by the mask; ``fps``: frames per second; ``depth_gain`` (N,): the
    per-frame tracker depth gain g_t removed before the alignment (ones when off, None
    for metric flows); ``from_occluded`` (N,): frames registered on the tracker's
    predictions for occluded tracks (too few visible inliers, but those predictions
    agree on one rigid motion).
    """

    T_world_obj: np.ndarray
    inlier_count: np.ndarray
    residual_rms_m: np.ndarray
    bridged: np.ndarray
    depth_scale: float
    depth_shift_m: float
    n_object_tracks: int
    fps: float
    depth_gain: np.ndarray | None = None
    from_occluded: np.ndarray | None = None
    diagnosis: MotionDiagnosis | None = None
    depth_refinement: DepthRefinement | None = None


def _pixel_index(
    uv: np.ndarray, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest pixel (row, col) of float pixels (P, 2) and a mask of those inside the image."""
    col = np.rint(uv[:, 0]).astype(np.int64)
    row = np.rint(uv[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    return np.clip(row, 0, height - 1), np.clip(col, 0, width - 1), inside


def fit_depth_alignment(
    z_tracker: np.ndarray, z_measured: np.ndarray, *, f_scale_m: float = 0.005
) -> tuple[float, float]:
    """Robust fit of z_meas = s z_trk + b (soft-L1 loss, scale ``f_scale_m``); returns (s, b).

    ``z_tracker`` (K,) the tracker's depths and ``z_measured`` (K,) the measured frame-0
    depths [m] of the same tracks, both along the source camera's optical axis. ``s`` is
    unitless, the shift ``b`` in metres.
    """
    from scipy.optimize import least_squares

    zt = np.asarray(z_tracker, dtype=float)
    zm = np.asarray(z_measured, dtype=float)
    s0 = float(np.median(zm) / np.median(zt))

    def residual(x: np.ndarray) -> np.ndarray:
        return x[0] * zt + x[1] - zm

    # Start from the pure-scale fit, then free the shift.
    sol = least_squares(residual, x0=[s0, 0.0], loss="soft_l1", f_scale=f_scale_m)
    return float(sol.x[0]), float(sol.x[1])


def _dilate(mask: np.ndarray, px: int) -> np.ndarray:
    if px <= 0:
        return mask
    from scipy.ndimage import binary_dilation

    return np.asarray(binary_dilation(mask, iterations=px))


def _quat_channels(T: np.ndarray) -> np.ndarray:
    """(N, 7): positions and sign-continuous unit quaternions (scipy, scalar last)."""
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    flip = np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0))
    q[1:] *= flip[:, None]
    return np.concatenate([T[:, :3, 3], q], axis=1)


def _from_channels(Y: np.ndarray) -> np.ndarray:
    q = Y[:, 3:] / np.linalg.norm(Y[:, 3:], axis=1, keepdims=True)
    return make_pose(Rotation.from_quat(q).as_matrix(), Y[:, :3])


def smooth_poses(
    T: np.ndarray,
    fps: float,
    *,
    min_cutoff_hz: float = 6.0,
    n_lambda: int = 48,
) -> np.ndarray:
    """Penalised least-squares smoothing of a pose trajectory (N, 4, 4), strength by GCV.

    Each channel y (centroid position, sign-continuous unit quaternion; renormalised
    after) is replaced by z minimising ||y - z||^2 + lambda ||D2 z||^2 (D2: second
    differences, reflective ends: the discrete cubic smoothing spline). The DCT-II
    diagonalises the problem (Garcia 2010): z = IDCT(h * DCT(y)),
    h_k = 1 / (1 + lambda mu_k), mu_k = (2 - 2 cos(pi k / N))^2, so lambda is chosen per
    channel by generalised cross-validation, GCV = N RSS / (N - sum h)^2, over a log grid:
    precise registrations are barely touched, noisy ones smoothed. The grid stops at
    the lambda whose half-power frequency is ``min_cutoff_hz``: the smoother is never
    stronger than that (gain 1 / (1 + (f / f_c)^4) roughly: 0.94 at 3 Hz, 0.99 at 2 Hz for
    f_c = 6 Hz), so tapping survives. Zero phase, O(N log N).
    """
    from scipy.fft import dct, idct

    T = np.asarray(T, dtype=float)
    N = T.shape[0]
    if N < 5:
        return T.copy()
    Y = _quat_channels(T)
    Yd = dct(Y, type=2, norm="ortho", axis=0)
    mu = (2.0 - 2.0 * np.cos(np.pi * np.arange(N) / N)) ** 2
    omega = 2 * np.pi * min(min_cutoff_hz, 0.45 * fps) / fps
    lam_max = 1.0 / (2.0 - 2.0 * np.cos(omega)) ** 2  # h = 1/2 at the cutoff
    lams = np.geomspace(lam_max * 1e-6, lam_max, n_lambda)
    h = 1.0 / (1.0 + lams[:, None] * mu[None, :])  # (L, N)
    rss = ((1.0 - h) ** 2) @ (Yd**2)  # (L, C)
    gcv = N * rss / (N - h.sum(axis=1))[:, None] ** 2
    best = np.argmin(gcv, axis=0)  # (C,)
    Z = idct(h[best].T * Yd, type=2, norm="ortho", axis=0)
    return _from_channels(Z)


def lowpass_poses(T: np.ndarray, fps: float, *, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass of a pose trajectory (N, 4, 4) at ``cutoff_hz``.

    Filters positions and sign-continuous unit quaternions (then renormalised) forward
    and backward (``scipy.signal.filtfilt``), so there is no lag. Returns the input
    when the cutoff is at or above the Nyquist frequency or N is too short.
    """
    from scipy.signal import butter, filtfilt

    T = np.asarray(T, dtype=float)
    N = T.shape[0]
    nyq = 0.5 * fps
    if cutoff_hz >= nyq or N < 4:
        return T.copy()
    b, a = butter(order, cutoff_hz / nyq)
    padlen = min(3 * max(len(a), len(b)), N - 1)
    return _from_channels(filtfilt(b, a, _quat_channels(T), axis=0, padlen=padlen))


def _checked_inputs(
    object_mask: np.ndarray, depth_m: np.ndarray, camera: Camera, T_world_obj0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mask (H, W) bool, depth (H, W) float [m], T0 (4, 4)), or a StrepInputError saying
    which does not fit the camera image or is not a rigid transform."""
    Hh, Ww = camera.height, camera.width
    mask = np.asarray(object_mask)
    depth = np.asarray(depth_m, dtype=float)
    if mask.shape != (Hh, Ww):
        raise StrepInputError(
            f"object mask has shape {mask.shape}, but the camera image is (H, W) = {(Hh, Ww)}"
        )
    if depth.shape != (Hh, Ww):
        raise StrepInputError(
            f"depth image has shape {depth.shape}, but the camera image is (H, W) = {(Hh, Ww)}"
        )
    T0 = np.asarray(T_world_obj0, dtype=float)
    if T0.shape != (4, 4) or not is_rigid(T0, atol=1e-4):
        raise StrepInputError("T_world_obj0 must be a (4, 4) rigid transform")
    return mask.astype(bool), depth, T0


def _object_tracks(
    flow: Flow, mask: np.ndarray, camera: Camera, s: RecoverySettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step 1: (row, col, inside, sel) of every track's frame-0 pixel: its nearest pixel,
    whether that is in the image, and whether the track is the object's (visible at
    frame 0, its pixel in the mask); a StrepInputError when too few are."""
    uv0 = np.nan_to_num(flow.uv[0].astype(float), nan=-1.0)
    row, col, inside = _pixel_index(uv0, camera.width, camera.height)
    sel = flow.visible[0] & inside & mask[row, col]
    n_obj = int(sel.sum())
    if n_obj < s.min_object_tracks:
        raise StrepInputError(
            f"object mask selects {n_obj} tracks visible at frame 0 "
            f"(of {flow.n_tracks}); at least {s.min_object_tracks} are needed. "
            "Check that the mask is the manipulated object's segment in the video's first frame."
        )
    return row, col, inside, sel


def _align_tracker_depth(
    flow: Flow,
    P: np.ndarray,
    vis: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray,
    pixels: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    centroid_cam: np.ndarray,
    s: RecoverySettings,
    rng: np.random.Generator,
) -> tuple[DepthAlignment, float, float]:
    """Step 2 on a non-metric flow: (the depth alignment chosen by evidence, its scale and
    shift at the median tracker depth); moves every point of ``P`` (N, M, 3), the object
    tracks in the camera frame, along its viewing ray to the aligned depth (in place).

    ``pixels`` = ``_object_tracks``'s (row, col, inside, sel); ``depth`` the measured
    frame-0 depth [m]. StrepInputError when there is nothing to fit on or the fit diverged.
    """
    from strep.motion.alignment import align_depth

    row, col, inside, sel = pixels
    z_meas = np.where(np.isfinite(depth[row, col]) & inside, depth[row, col], 0.0)
    z_trk = flow.points[0, :, 2].astype(float)
    fit = flow.visible[0] & inside & (z_meas > 0) & (z_trk > 1e-6)
    if int(fit.sum()) < s.min_object_tracks:
        raise StrepInputError(
            f"only {int(fit.sum())} tracks have a measured frame-0 depth; cannot align "
            "the tracker's depth to depth.png (is the depth image empty?)"
        )
    bg = flow.visible[0] & inside & ~_dilate(mask, s.mask_margin_px)[row, col]
    try:
        alignment = align_depth(
            P,
            vis,
            z_meas[sel],
            (flow.uv[:, bg], flow.points[:, bg, 2], flow.visible[:, bg], z_meas[bg]),
            centroid_cam,
            s,
            rng,
            measure_gain=s.per_frame_depth_gain,
            static_px=s.static_px,
            min_background_tracks=s.min_background_tracks,
        )
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise StrepInputError(
            f"cannot recover the object's motion: the depth alignment has nothing to "
            f"fit on ({exc}); check flow 'points' and 'visible'"
        ) from None
    if not np.all(np.isfinite(alignment.fit.theta)):
        raise StrepInputError("cannot recover the object's motion: the depth fit diverged")
    scale, shift = alignment.fit.scale_shift(float(np.median(z_trk[fit])))
    # every tracker point moves along its own viewing ray to the aligned depth
    z = P[..., 2]
    ok = np.isfinite(z) & (z > 1e-6)
    z_al = alignment.metric_depth(np.where(ok, z, 1.0))
    P *= np.where(ok, z_al / np.where(ok, z, 1.0), 0.0)[..., None]
    return alignment, scale, shift


def _register_all(
    X: np.ndarray,
    vis: np.ndarray,
    has_pos: np.ndarray,
    n_obj: int,
    s: RecoverySettings,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step 3: every frame t >= 1 registered to frame 0 on the visible tracks ``vis`` of X
    (N, M, 3), world frame, in chunks; frames short of ``min_inliers`` retried on the
    tracker's predictions for occluded tracks (``has_pos``), accepted when enough of them
    agree on one rigid motion. Returns (R (N, 3, 3), p (N, 3), inlier counts (N,), RMS
    residual (N,) [m], frames registered on the occluded predictions (N,))."""
    N = X.shape[0]
    R = np.tile(np.eye(3), (N, 1, 1))
    p = np.zeros((N, 3))
    counts = np.zeros(N, dtype=np.int64)
    rms = np.full(N, np.nan)
    counts[0] = n_obj
    rms[0] = 0.0
    X0 = X[0]
    for a in range(1, N, s.frame_chunk):
        b = min(a + s.frame_chunk, N)
        R[a:b], p[a:b], inl, rms[a:b] = register_frames(X0, X[a:b], vis[a:b], s, rng)
        counts[a:b] = inl.sum(axis=1)

    occl = np.zeros(N, dtype=bool)
    low = np.flatnonzero(counts < s.min_inliers)
    low = low[low > 0]
    if s.use_occluded_tracks and low.size:
        need = max(s.min_inliers, int(np.ceil(s.occluded_min_fraction * n_obj)))
        for a in range(0, low.size, s.frame_chunk):
            idx = low[a : a + s.frame_chunk]
            R_o, p_o, inl_o, rms_o = register_frames(X0, X[idx], has_pos[idx], s, rng)
            okf = inl_o.sum(axis=1) >= need
            sel_f = idx[okf]
            R[sel_f], p[sel_f], rms[sel_f] = R_o[okf], p_o[okf], rms_o[okf]
            counts[sel_f] = inl_o.sum(axis=1)[okf]
            occl[sel_f] = True
    return R, p, counts, rms, occl


def _bridge(T: np.ndarray, bridged: np.ndarray, rms: np.ndarray) -> None:
    """Step 4: poses of the ``bridged`` frames interpolated on SE(3) between the others
    (in place; their residual becomes NaN)."""
    frames = np.arange(T.shape[0], dtype=float)
    good = np.flatnonzero(~bridged)
    if bridged.any():
        T[bridged] = interpolate_trajectory(frames[good], T[good], frames[bridged])
        rms[bridged] = np.nan


def _fix_jumped_frames(
    T: np.ndarray,
    T0: np.ndarray,
    X: np.ndarray,
    vis: np.ndarray,
    counts: np.ndarray,
    rms: np.ndarray,
    bridged: np.ndarray,
    fps: float,
    s: RecoverySettings,
) -> np.ndarray:
    """Step 4b: the frames (N,) whose registration jumps away from its neighbours (a wrong
    rigid consensus among few inliers: stuck or dragged tracks agreeing with each other),
    re-registered from the smoothed motion's pose, or bridged when that finds too few
    (``T``, ``counts``, ``rms``, ``bridged`` updated in place)."""
    X0 = X[0]
    jumped, T_hat = _jumped_frames(T @ np.linalg.inv(T0), X0, ~bridged, fps, s)
    idx = np.flatnonzero(jumped)
    if idx.size:
        A_hat = T_hat[idx]
        R_r, p_r, inl_r, rms_r = refine_frames(
            X0, X[idx], vis[idx], A_hat[:, :3, :3], A_hat[:, :3, 3], s
        )
        # accepted when enough tracks agree near the prediction, and that motion is
        # not the jumped one again (the refinement can slide back to it) unless the
        # frame was right all along (a neighbour of a wild frame the smoothing followed)
        ok = inl_r.sum(axis=1) >= s.min_inliers
        dev_new = _deviation(make_pose(R_r, p_r), A_hat, X0)
        dev_old = _deviation(T[idx] @ np.linalg.inv(T0), A_hat, X0)
        same = _deviation(make_pose(R_r, p_r), T[idx] @ np.linalg.inv(T0), X0)
        ok &= (dev_new < 0.5 * dev_old) | (same < 0.25 * s.inlier_threshold_m)
        T[idx[ok]] = make_pose(R_r[ok], p_r[ok]) @ T0
        rms[idx[ok]] = rms_r[ok]
        counts[idx] = inl_r.sum(axis=1)
        bridged[idx[~ok]] = True
        _bridge(T, bridged, rms)
    return jumped


def _refine_on_depth(
    T: np.ndarray,
    T0: np.ndarray,
    mask: np.ndarray,
    depth: np.ndarray,
    camera: Camera,
    depth_frames: Callable[[int], np.ndarray],
    X0: np.ndarray,
    rms: np.ndarray,
    counts: np.ndarray,
    bridged: np.ndarray,
    s: RecoverySettings,
) -> DepthRefinement:
    """Step 4c: each registered frame's motion refined on its own depth, point-to-plane,
    weighted with the tracks' information (``strep.motion.surface_refine``); ``X0`` the
    frame-0 points visible there (world frame)."""
    from strep.motion.surface_refine import refine_motion_on_depth, surface_model

    skip = bridged.copy()
    skip[0] = True
    return refine_motion_on_depth(
        T @ np.linalg.inv(T0),
        surface_model(mask, depth, camera, s.depth_refine),
        depth_frames,
        camera,
        X0,
        rms,
        counts,
        skip,
        s.depth_refine,
        calibration_rot=CALIBRATION_ROT,
    )


def _smoothed(T: np.ndarray, T0: np.ndarray, fps: float, s: RecoverySettings) -> np.ndarray:
    """Step 5 and 6: the trajectory smoothed (its centroid path and rotation), re-anchored
    so that T^s(0) = ``T0`` exactly."""
    if s.smoothing_cutoff_hz is not None:
        if s.smoothing == "butterworth":
            T = lowpass_poses(T, fps, cutoff_hz=s.smoothing_cutoff_hz, order=s.smoothing_order)
        else:
            T = smooth_poses(T, fps, min_cutoff_hz=s.smoothing_cutoff_hz)
        # re-anchor in the object frame (no lever arm): T^s(0) = T_world_obj0 exactly
        T = T @ (np.linalg.inv(T[0]) @ T0)
    T[0] = T0
    return T


def recover_object_motion(
    flow: Flow,
    object_mask: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    T_world_obj0: np.ndarray,
    *,
    settings: RecoverySettings | None = None,
    depth_frames: Callable[[int], np.ndarray] | None = None,
) -> MotionRecovery:
    """tau^s: the manipulated object's rigid trajectory T^s(t) (N, 4, 4), world frame.

    ``flow``: tracks with points in the SOURCE CAMERA frame; ``object_mask`` (H, W) bool:
    the object's segment at frame 0; ``depth_m`` (H, W) float metres measured at frame 0
    (0 = missing); ``camera``: intrinsics and T_world_camera; ``T_world_obj0`` (4, 4):
    the object frame at frame 0 (centroid origin, world-parallel axes). The result has
    T_world_obj[0] == T_world_obj0. See the module docstring for the steps.
    """
    s = settings if settings is not None else RecoverySettings()
    mask, depth, T0 = _checked_inputs(object_mask, depth_m, camera, T_world_obj0)
    pixels = _object_tracks(flow, mask, camera, s)  # 1.
    sel = pixels[3]
    n_obj = int(sel.sum())

    # 2. Depth alignment: the depth model chosen by evidence (strep.motion.alignment).
    P = flow.points[:, sel].astype(float)  # (N, M, 3) camera frame, object tracks only
    vis = flow.visible[:, sel].copy()
    alignment, scale, shift = None, 1.0, 0.0
    Twc = camera.T_wc
    Tcw = np.linalg.inv(Twc)
    centroid_cam = Tcw[:3, :3] @ T0[:3, 3] + Tcw[:3, 3]
    rng = np.random.default_rng(s.seed)
    if not flow.metric:
        alignment, scale, shift = _align_tracker_depth(
            flow, P, vis, depth, mask, pixels, centroid_cam, s, rng
        )
    has_pos = np.isfinite(P).all(axis=-1) & (P[..., 2] > 1e-6)  # invisible ones: predictions
    vis &= has_pos
    X = P @ Twc[:3, :3].T + Twc[:3, 3]  # world frame

    R, p, counts, rms, occl = _register_all(X, vis, has_pos, n_obj, s, rng)  # 3.
    # 4. T^s(t) = A_t T^s(0); bridge the frames still without enough inliers.
    N = flow.n_frames
    bridged = (counts < s.min_inliers) & ~occl
    bridged[0] = False
    T = make_pose(R, p) @ T0
    _bridge(T, bridged, rms)
    jumped = np.zeros(N, dtype=bool)
    if s.outlier_frames and s.smoothing_cutoff_hz is not None and N >= 7:
        jumped = _fix_jumped_frames(T, T0, X, vis, counts, rms, bridged, flow.fps, s)
    refinement = None
    if depth_frames is not None and s.depth_refine.enabled:
        refinement = _refine_on_depth(
            T, T0, mask, depth, camera, depth_frames, X[0][vis[0]], rms, counts, bridged, s
        )
        T = refinement.A @ T0
    T = _smoothed(T, T0, flow.fps, s)
    diagnosis = _diagnose(
        alignment, T @ np.linalg.inv(T0), X[0], vis, counts, rms, bridged, jumped, refinement
    )
    if bool(np.all(bridged[1:])) and N > 1:
        raise StrepInputError(
            "cannot recover the object's motion: no video frame after the first has "
            f"{s.min_inliers} tracks moving rigidly with frame 0 (is the mask on the "
            "manipulated object, and does flow.npz track it?)"
        )
    return MotionRecovery(
        T_world_obj=T,
        inlier_count=counts,
        residual_rms_m=rms,
        bridged=bridged,
        depth_scale=float(scale),
        depth_shift_m=float(shift),
        n_object_tracks=n_obj,
        fps=float(flow.fps),
        depth_gain=alignment.gain if alignment is not None else None,
        from_occluded=occl,
        diagnosis=diagnosis,
        depth_refinement=refinement,
    )


def refined_gains(G: np.ndarray, refinement: DepthRefinement) -> np.ndarray:
    """Per-frame rotation-noise gain matrices (N, 3, 3) after the depth refinement.

    The tracks' rotation covariance of frame t is alpha_t G (``rotation_gains``'s model,
    the same points); the fused one Sigma_t, so G_t = Sigma_t / alpha_t: G where the
    depth did not refine the frame, smaller about the axes it constrains.
    """
    tr_k = np.trace(refinement.cov_rot_tracks, axis1=1, axis2=2)
    alpha = np.where(tr_k > 0, tr_k, 1.0) / max(float(np.trace(G)), 1e-12)
    Gt = refinement.cov_rot / alpha[:, None, None]
    Gt[~refinement.refined] = G
    return np.asarray(Gt)


def _gains_tilt(Gt: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``gain_tilt`` per frame of gain matrices Gt (N, 3, 3)."""
    e = axis / np.linalg.norm(axis)
    P = np.eye(3) - np.outer(e, e)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(P @ Gt @ P)[:, -1], 0.0))


def _deviation(A: np.ndarray, B: np.ndarray, X0: np.ndarray) -> np.ndarray:
    """RMS distance (F,) [m] between the frame-0 points X0 (M, 3) moved by A and by B (F, 4, 4)."""
    D = (A[:, :3, :3] - B[:, :3, :3]) @ X0.T + (A[:, :3, 3] - B[:, :3, 3])[:, :, None]
    return np.sqrt(np.mean(np.sum(D**2, axis=1), axis=1))


def _jump_threshold(
    A: np.ndarray, A_hat: np.ndarray, X0: np.ndarray, good: np.ndarray, s: RecoverySettings
) -> float:
    """The deviation from the smoothed motion above which a frame has jumped [m].

    ``outlier_k`` robust standard deviations (median absolute deviation x 1.4826) above
    the median deviation of the registered frames, at least ``outlier_min_m``.
    """
    d = _deviation(A, A_hat, X0)[good]
    med = float(np.median(d))
    mad = 1.4826 * float(np.median(np.abs(d - med)))
    return max(med + s.outlier_k * mad, s.outlier_min_m)


def _jumped_frames(
    A: np.ndarray, X0: np.ndarray, good: np.ndarray, fps: float, s: RecoverySettings
) -> tuple[np.ndarray, np.ndarray]:
    """(frames (N,) whose relative motion A_t jumped, the motion smoothed without them).

    A (N, 4, 4) the registered relative motion, world frame; X0 (M, 3) the frame-0 points.
    The smoothed motion is made on every frame, then again with the frames found jumped
    interpolated from the others, and the frames are judged once more against it (so a
    wild frame does not pull its neighbours into the test); returns that last smoothing.
    """
    cutoff = float(s.smoothing_cutoff_hz or 6.0)
    frames = np.arange(A.shape[0], dtype=float)
    A_hat = smooth_poses(A, fps, min_cutoff_hz=cutoff)
    jumped = np.zeros(A.shape[0], dtype=bool)
    for _ in range(2):  # the second pass judges every frame against the cleaned smoothing
        jumped = good & (_deviation(A, A_hat, X0) > _jump_threshold(A, A_hat, X0, good, s))
        jumped[0] = False
        if not jumped.any():
            return jumped, A_hat
        keep = np.flatnonzero(~jumped)
        A2 = A.copy()
        A2[jumped] = interpolate_trajectory(frames[keep], A[keep], frames[jumped])
        A_hat = smooth_poses(A2, fps, min_cutoff_hz=cutoff)
    return jumped, A_hat


def _error_bounds(
    a: DepthAlignment | None,
    T_rel: np.ndarray,
    rms: np.ndarray,
    counts: np.ndarray,
    lever: float,
    bridged: np.ndarray,
    Gt: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """(position bound (N,) [m], rotation bound (N,) [deg] about the weakest axis, tilt
    bound (N,) [deg] per object-frame basis axis) of the relative motion ``T_rel``, with the
    per-frame rotation gains ``Gt`` (N, 3, 3) (:func:`strep.motion.diagnosis.error_bound`)."""
    zeros = np.zeros(T_rel.shape[0])

    def bound(gain: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return error_bound(
            a.spread_pos_m if a else zeros,
            a.spread_rot_rad if a else zeros,
            a.ambiguity_pos_m if a else zeros,
            a.ambiguity_rot_rad if a else zeros,
            rms,
            counts,
            lever,
            bridged,
            T_rel,
            rot_gain=gain,
        )

    bp, br = bound(np.sqrt(np.linalg.eigvalsh(Gt)[:, -1]))
    tilt = {k: bound(_gains_tilt(Gt, np.asarray(e)))[1] for k, e in BASIS_AXES.items()}
    return bp, br, tilt


def _depth_causes(a: DepthAlignment) -> list[str]:
    """Why the depth model leaves the motion uncertain: rival models that move the object
    differently, or a chosen model whose parameters the tracks constrain weakly."""
    causes: list[str] = []
    f = a.fit
    amb = float(a.ambiguity_pos_m.max())
    spread = float(K_SIGMA * a.spread_pos_m.max())
    if amb > 0.5 * max(spread, 1e-9) and amb > 0.002:
        rivals = [c.spec.name for c in a.fits if c is not f and c.bic - f.bic < AMBIGUOUS_BIC]
        causes.append(
            f"depth models {f.spec.name} and {', '.join(rivals)} explain the flow about "
            f"equally well but move the object differently (up to {amb * 1000:.0f} mm)"
        )
    if spread > 0.002:
        what = (
            "only the object's own tracks constrain it (no static background)"
            if a.gain_source != "background"
            else "the tracks constrain it weakly"
        )
        std = ", ".join(
            f"{k} {v:.4g} +- {e:.2g}" for (k, v), e in zip(f.params().items(), f.std, strict=True)
        )
        causes.append(f"the depth model {f.spec.name} ({std}) is uncertain: {what}")
    return causes


def _weak_axis_causes(
    Gt: np.ndarray, X0_vis: np.ndarray, br: np.ndarray, refined: np.ndarray | None
) -> list[str]:
    """The rotation axis the tracks ``X0_vis`` (K, 3) barely observe, when its gain is more
    than twice the others' and its bound ``br`` (N,) [deg] exceeds 2 deg: judged at the
    frame where it is weakest (the depth refinement's frames have their own, smaller,
    gains ``Gt`` (N, 3, 3))."""
    N = Gt.shape[0]
    worst = int(np.argmax(np.linalg.eigvalsh(Gt)[:, -1])) if N > 1 else 0
    u, g_weak, g_strong = weak_axis(np.asarray(Gt[max(worst, 1) if N > 1 else 0]))
    if not (g_weak > 2.0 * g_strong and float(np.max(br)) > 2.0):
        return []
    xc = X0_vis - X0_vis.mean(axis=0)
    near = 1000.0 * float(np.sqrt(np.mean(np.sum((xc - np.outer(xc @ u, u)) ** 2, axis=1))))
    return [
        f"rotation about the object's axis [{u[0]:.2f}, {u[1]:.2f}, {u[2]:.2f}] (object "
        f"frame) is weakly observed: its tracks lie within {near:.0f} mm (RMS) of it, "
        f"{g_weak / g_strong:.1f}x the noise about the other axes (bound "
        f"{float(np.max(br)):.1f} deg about it"
        + (", with the per-frame depth" if refined is not None and refined.any() else "")
        + ")"
    ]


def _frame_causes(jumped: np.ndarray, bridged: np.ndarray) -> list[str]:
    """The frames that jumped (re-registered or bridged) and those bridged, in words."""
    causes: list[str] = []
    nj = int(jumped.sum())
    if nj:
        nr = int((jumped & ~bridged).sum())
        causes.append(
            f"{nj} frame(s) jumped away from their neighbours' motion (a rigid consensus of "
            f"few tracks): {nr} re-registered near the smoothed motion, {nj - nr} bridged"
        )
    nb = int(bridged.sum())
    if nb:
        causes.append(f"{nb} frame(s) bridged by interpolation (too few rigid inliers)")
    return causes


def _depth_model_fields(a: DepthAlignment | None) -> dict[str, Any]:
    """The depth model's fields of :class:`MotionDiagnosis` (``metric`` without one)."""
    if a is None:
        return {
            "model": "metric",
            "params": {},
            "param_std": {},
            "candidates": [],
            "gain_source": "none",
            "depth_rms_m": float("nan"),
            "depth_inlier_fraction": float("nan"),
        }
    f = a.fit
    return {
        "model": f.spec.name,
        "params": f.params(),
        "param_std": f.param_std(),
        "candidates": [
            {
                "model": c.spec.name,
                "bic": round(float(c.bic), 3),
                "params": {k: round(v, 8) for k, v in c.params().items()},
            }
            for c in a.fits
        ],
        "gain_source": a.gain_source,
        "depth_rms_m": f.depth_rms_m,
        "depth_inlier_fraction": f.depth_inlier_fraction,
    }


def _diagnose(
    alignment: DepthAlignment | None,
    T_rel: np.ndarray,
    X0: np.ndarray,
    vis: np.ndarray,
    counts: np.ndarray,
    rms: np.ndarray,
    bridged: np.ndarray,
    jumped: np.ndarray,
    refinement: DepthRefinement | None = None,
) -> MotionDiagnosis:
    """The recovery's self-diagnosis: the depth model, its uncertainty and the error bound.

    With a depth ``refinement`` the rotation bound's gains are per frame: the fused
    covariance of tracks and depth in the units of the tracks' gain matrix G.
    """
    N = T_rel.shape[0]
    ok0 = vis[0]
    lever = float(np.sqrt(np.mean(np.sum((X0[ok0] - X0[ok0].mean(0)) ** 2, axis=1))))
    a = alignment
    G = rotation_gains(X0[ok0])
    Gt = np.broadcast_to(G, (N, 3, 3))
    refined = None
    if refinement is not None:
        Gt = refined_gains(G, refinement)
        refined = refinement.refined
    bp, br, tilt = _error_bounds(a, T_rel, rms, counts, lever, bridged, Gt)
    n_vis = np.maximum(vis.sum(axis=1), 1)
    rigid_frac = float(np.mean(np.minimum(counts[1:] / n_vis[1:], 1.0))) if N > 1 else 1.0
    good = ~bridged
    good[0] = False
    rig_rms = float(np.sqrt(np.nanmean(rms[good] ** 2))) if good.any() else float("nan")
    causes = [
        *(_depth_causes(a) if a is not None else []),
        *_weak_axis_causes(Gt, X0[ok0], br, refined),
        *_frame_causes(jumped, bridged),
    ]
    return MotionDiagnosis(
        **_depth_model_fields(a),
        rigidity_rms_m=rig_rms,
        rigid_inlier_fraction=rigid_frac,
        bridged_frames=int(bridged.sum()),
        bound_pos_m=bp,
        bound_rot_deg=br,
        causes=causes,
        bound_tilt_deg=tilt,
        rot_gains=G,
        depth_refined=refined,
    )
