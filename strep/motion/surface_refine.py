"""Per-frame refinement of the object's motion on each frame's depth (point-to-plane).

Pipeline position: inside motion recovery (``strep.motion.recovery``, step 4c), after the tracks'
rigid registration and before the temporal smoothing, when the scene carries a metric
depth map per video frame (``SCENE/depth_frames``: an RGB-D recording, the world's
rendered video). Skipped otherwise.

Why: rigid registration of tracks sees the rotation about an axis through the tracks'
lever about it (``strep.motion.diagnosis.rotation_gains``): a thin bar's tracks lie within
a centimetre of its long axis, so the rotation about that axis is seen with several
times the noise about the other two. The depth image sees the object's faces: a face's
plane turns with that rotation, whatever the texture.

The model: the object's frame-0 surface, its pixels in the frame-0 segment (eroded by
``erode_px``) lifted through the frame-0 depth, each with a normal from the plane fitted
to its ``normal_window`` x ``normal_window`` neighbourhood (points whose neighbourhood is
not planar, an edge, or that face the camera at grazing incidence are dropped). World
frame, points x_i, normals n_i.

Per frame t, starting from the tracks' motion A_t (world frame, A_t = T(t) T(0)^-1):
the increment delta = (omega, v) about the tracks' frame-0 centroid c, in frame-0
coordinates, x -> A_t (c + Exp(omega) (x - c) + v), minimises

    delta^T Lambda_k delta + sum_i w_i r_i(delta)^2 / (kappa sigma_d^2)

with r_i = m_i . (A x_i - y_i) the point-to-plane residual of model point i against
the frame's depth point y_i at the pixel it projects to (projective association) and
m_i the frame's own surface normal there (the plane fitted to the 5 x 5 readings within
1 cm of it: as the point slides, y_i moves in that plane, so m_i is the residual's exact
first-order direction; the model's normal n_i would bias the fixed point when it is
off), the model normals deciding only which points face the camera,
Lambda_k the tracks' information about the motion (their registration noise and lever,
calibrated like the bound: ``CALIBRATION_ROT``), sigma_d the depth residuals' robust
spread, kappa the deflation for correlated depth noise, w_i Huber weights. So the depth
moves the motion only along what the tracks see poorly. Gauss-Newton, re-associating each
iteration. A correspondence is used only when the measured depth is within a gate of the
predicted one (``gate_m``, then 3 sigma_d, at least ``min_gate_m``): what lies in front of
the object (the hand holding it, anything occluding it) and what lies behind its
predicted silhouette are not the object's surface and do not pull. A frame is refined
only when at least ``min_points`` points agree and the shift is consistent with the
tracks (Mahalanobis distance under ``max_chi2``); otherwise it keeps the tracks' motion.

Its uncertainty: the fused covariance (Lambda_k + H_d / kappa)^-1 (rotation block)
replaces the tracks' own in the recovered motion's rotation bound, per frame and per
axis (``gains``: the per-frame rotation-noise gain matrices G_t in the bound's units,
``strep.motion.diagnosis``), so the bound shrinks only where the depth constrains the
motion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from strep.scene.camera import Camera


@dataclass(frozen=True)
class DepthRefineSettings:
    """Options of the per-frame depth refinement (lengths in metres)."""

    enabled: bool = True
    erode_px: int = 2
    normal_window: int = 7
    max_planarity_m: float = 0.0025
    min_cos_incidence: float = 0.3
    max_model_points: int = 2500
    iterations: int = 8
    gate_m: float = 0.01
    min_gate_m: float = 0.004
    sigma_floor_m: float = 0.0005
    huber_k: float = 1.5
    kappa: float = 4.0
    min_points: int = 40
    max_chi2: float = 30.0
    seed: int = 0


@dataclass(frozen=True)
class SurfaceModel:
    """The object's frame-0 surface: points (S, 3) and unit normals (S, 3), world frame."""

    points: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class DepthRefinement:
    """Result of :func:`refine_motion_on_depth`.

    ``A`` (N, 4, 4) the refined relative motion (world frame); ``refined`` (N,) frames
    whose motion the depth moved; ``n_points`` (N,) depth correspondences used;
    ``sigma_d_m`` (N,) robust spread of their residuals [m] (NaN where not refined);
    ``chi2`` (N,) the shift's Mahalanobis distance under the tracks' information;
    ``cov_rot`` (N, 3, 3) the fused rotation covariance [rad^2] (frame-0 coordinates;
    the tracks' own where not refined); ``cov_rot_tracks`` (N, 3, 3) the tracks' own;
    ``n_model`` the model's point count.
    """

    A: np.ndarray
    refined: np.ndarray
    n_points: np.ndarray
    sigma_d_m: np.ndarray
    chi2: np.ndarray
    cov_rot: np.ndarray
    cov_rot_tracks: np.ndarray
    n_model: int


def _box(img: np.ndarray, k: int) -> np.ndarray:
    import cv2

    return np.asarray(
        cv2.boxFilter(img.astype(np.float64), -1, (k, k), normalize=False, borderType=0)
    )


def surface_model(
    mask: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    s: DepthRefineSettings | None = None,
) -> SurfaceModel:
    """The object's frame-0 surface points and normals (world frame) from its segment.

    ``mask`` (H, W) bool the frame-0 segment; ``depth_m`` (H, W) the frame-0 measured
    depth [m] (0 = missing). Normals: the smallest-eigenvalue direction of the covariance
    of the segment's points in the ``normal_window`` square around each pixel, turned
    towards the camera; dropped where that spread exceeds ``max_planarity_m`` (an edge,
    a corner) or the surface is seen at grazing incidence.
    """
    from scipy.ndimage import binary_erosion

    s = s if s is not None else DepthRefineSettings()
    H, W = depth_m.shape
    d = np.asarray(depth_m, dtype=np.float64)
    m = np.asarray(mask, bool) & (d > 0)
    if s.erode_px > 0:
        m &= np.asarray(binary_erosion(np.asarray(mask, bool), iterations=s.erode_px))
    v, u = np.mgrid[0:H, 0:W]
    P = camera.pixels_to_camera(np.stack([u, v], -1).astype(np.float64), d)
    k = s.normal_window
    w = m.astype(np.float64)
    n = _box(w, k)
    Pm = P * w[..., None]
    mean = np.stack([_box(Pm[..., i], k) for i in range(3)], -1) / np.maximum(n, 1)[..., None]
    C = np.empty((H, W, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            c = _box(Pm[..., i] * P[..., j], k) / np.maximum(n, 1) - mean[..., i] * mean[..., j]
            C[..., i, j] = C[..., j, i] = c
    ok = m & (n >= 0.6 * k * k)
    idx = np.flatnonzero(ok.ravel())
    if idx.size == 0:
        return SurfaceModel(np.zeros((0, 3)), np.zeros((0, 3)))
    evals, evecs = np.linalg.eigh(C.reshape(-1, 3, 3)[idx])
    nrm = evecs[:, :, 0]
    pts = P.reshape(-1, 3)[idx]
    ray = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", nrm, ray)
    nrm = np.where(cos[:, None] > 0, -nrm, nrm)  # towards the camera
    good = (np.sqrt(np.maximum(evals[:, 0], 0.0)) <= s.max_planarity_m) & (
        np.abs(cos) >= s.min_cos_incidence
    )
    pts, nrm = pts[good], nrm[good]
    if len(pts) > s.max_model_points:
        pick = np.sort(
            np.random.default_rng(s.seed).choice(len(pts), s.max_model_points, replace=False)
        )
        pts, nrm = pts[pick], nrm[pick]
    Twc = camera.T_wc
    return SurfaceModel(pts @ Twc[:3, :3].T + Twc[:3, 3], nrm @ Twc[:3, :3].T)


def track_information(X0: np.ndarray, c: np.ndarray) -> np.ndarray:
    """sum_i J_i^T J_i (6, 6) of rigid registration on points X0 (M, 3) about ``c``.

    Rows/columns [omega, v] in frame-0 coordinates: J_i = [-[x_i - c]_x, I] (a point's
    displacement under x -> c + Exp(omega)(x - c) + v, to first order).
    """
    d = np.asarray(X0, float) - c
    M = len(d)
    Jr = np.sum(d**2) * np.eye(3) - d.T @ d  # sum [d]_x^T [d]_x
    sd = d.sum(axis=0)
    Sx = np.array([[0.0, -sd[2], sd[1]], [sd[2], 0.0, -sd[0]], [-sd[1], sd[0], 0.0]])
    L = np.zeros((6, 6))
    L[:3, :3] = Jr
    L[:3, 3:] = Sx  # sum -[d]_x^T = [sum d]_x
    L[3:, :3] = Sx.T
    L[3:, 3:] = M * np.eye(3)
    return L


def increment_pose(delta: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The (4, 4) map x -> c + Exp(omega)(x - c) + v of delta = (omega, v)."""
    E = np.eye(4)
    R = Rotation.from_rotvec(delta[:3]).as_matrix()
    E[:3, :3] = R
    E[:3, 3] = c - R @ c + delta[3:]
    return E


def _sample(depth: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth (K,) at the nearest pixels of uv (K, 2), 0 outside; their u, v (K,))."""
    H, W = depth.shape
    u = np.rint(np.nan_to_num(uv[:, 0], nan=-1.0)).astype(np.int64)
    v = np.rint(np.nan_to_num(uv[:, 1], nan=-1.0)).astype(np.int64)
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    z = np.zeros(len(uv))
    z[inside] = depth[v[inside], u[inside]]
    return z, np.clip(u, 0, W - 1), np.clip(v, 0, H - 1)


def patch_normals(
    depth_m: np.ndarray, camera: Camera, u: np.ndarray, v: np.ndarray, *, radius: int = 2
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (K, 3) of the depth surface at pixels (u, v) (K,) and which are valid.

    Camera frame. The plane fitted (smallest covariance eigenvector) to the readings of
    the (2 radius + 1)^2 patch within 1 cm of the centre's (the same surface: not the
    hand's, not the background's), valid with at least 60 % of the patch and a spread
    off the plane under 2.5 mm.
    """
    H, W = depth_m.shape
    r = radius
    du, dv = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
    uu = np.clip(u[:, None] + du.ravel(), 0, W - 1)
    vv = np.clip(v[:, None] + dv.ravel(), 0, H - 1)
    z = depth_m[vv, uu].astype(np.float64)
    zc = depth_m[v, u].astype(np.float64)[:, None]
    w = (z > 0) & (np.abs(z - zc) < 0.01)
    P = camera.pixels_to_camera(np.stack([uu, vv], -1).astype(np.float64), z)
    n = w.sum(axis=1)
    wf = w[..., None].astype(np.float64)
    mean = (P * wf).sum(axis=1) / np.maximum(n, 1)[:, None]
    D = (P - mean[:, None]) * wf
    C = np.einsum("kpi,kpj->kij", D, D) / np.maximum(n, 1)[:, None, None]
    evals, evecs = np.linalg.eigh(C)
    ok = (n >= 0.6 * du.size) & (np.sqrt(np.maximum(evals[:, 0], 0.0)) < 0.0025)
    return evecs[:, :, 0], ok


def refine_frame(
    model: SurfaceModel,
    depth_m: np.ndarray,
    camera: Camera,
    A: np.ndarray,
    c: np.ndarray,
    L_k: np.ndarray,
    s: DepthRefineSettings,
) -> tuple[np.ndarray, int, float, np.ndarray]:
    """One frame: (delta (6,), correspondences used, sigma_d [m], H_d (6, 6) / kappa).

    ``A`` (4, 4) the tracks' relative motion of this frame; ``L_k`` (6, 6) their
    information; ``c`` the centre of the increment (see the module docstring).
    """
    Tcw = np.linalg.inv(camera.T_wc)
    d0 = model.points - c
    delta = np.zeros(6)
    sigma = 0.002
    gate = s.gate_m
    n_used = 0
    Hd = np.zeros((6, 6))
    for it in range(s.iterations):
        T = A @ increment_pose(delta, c)
        X = model.points @ T[:3, :3].T + T[:3, 3]
        Nw = model.normals @ T[:3, :3].T
        Xc = X @ Tcw[:3, :3].T + Tcw[:3, 3]
        Nc = Nw @ Tcw[:3, :3].T
        zc = Xc[:, 2]
        front = (zc > 1e-3) & (np.einsum("ij,ij->i", Nc, Xc) < -s.min_cos_incidence * np.abs(zc))
        uv = camera.project_camera(np.where(front[:, None], Xc, 1.0))
        zm, pu, pv = _sample(depth_m, uv)
        ok = front & (zm > 0) & (np.abs(zm - zc) < gate)
        nt, good = patch_normals(depth_m, camera, pu[ok], pv[ok])
        ok[np.flatnonzero(ok)[~good]] = False
        nt = nt[good]
        if int(ok.sum()) < s.min_points:
            return delta, int(ok.sum()), float("nan"), np.zeros((6, 6))
        Y = camera.pixels_to_camera(np.stack([pu[ok], pv[ok]], -1).astype(np.float64), zm[ok])
        # point-to-plane on the frame's own surface (its plane at the pixel: y moves in it
        # as the point slides, so n_t is the residual's exact first-order direction)
        r = np.einsum("ij,ij->i", nt, Xc[ok] - Y)  # [m]
        # d r / d(omega, v) in frame-0 coordinates: m . (omega x d + v), m = R^T n_t (world)
        mvec = nt @ Tcw[:3, :3] @ T[:3, :3]
        ai = np.concatenate([np.cross(d0[ok], mvec), mvec], axis=1)
        med = float(np.median(r))
        sigma = max(1.4826 * float(np.median(np.abs(r - med))), s.sigma_floor_m)
        wgt = np.minimum(1.0, s.huber_k * sigma / np.maximum(np.abs(r), 1e-12))
        Hd = (ai * (wgt / (s.kappa * sigma**2))[:, None]).T @ ai
        # linearised at delta: r(delta') ~ r + a (delta' - delta)
        b = (ai * (wgt / (s.kappa * sigma**2))[:, None]).T @ (r - ai @ delta)
        new = -np.linalg.solve(L_k + Hd, b)
        step = float(np.max(np.abs(new - delta)))
        delta = new
        n_used = int(ok.sum())
        gate = max(3.0 * sigma, s.min_gate_m) if it >= 1 else gate
        if it >= 2 and step < 1e-6:
            break
    return delta, n_used, sigma, Hd


def refine_motion_on_depth(
    A: np.ndarray,
    model: SurfaceModel,
    depth_frame: Callable[[int], np.ndarray],
    camera: Camera,
    X0: np.ndarray,
    residual_rms_m: np.ndarray,
    inliers: np.ndarray,
    skip: np.ndarray,
    s: DepthRefineSettings | None = None,
    *,
    calibration_rot: float = 1.0,
) -> DepthRefinement:
    """Refine every frame's relative motion ``A`` (N, 4, 4) on that frame's depth.

    ``model``: :func:`surface_model`; ``depth_frame(t)`` (H, W) metric depth [m] of frame
    t; ``X0`` (M, 3) the object tracks' frame-0 points (world frame; their centroid is the
    increment's centre); ``residual_rms_m`` / ``inliers`` (N,) the tracks' registration
    residual and inlier count per frame (their information: M-point geometry of X0 scaled
    to the frame's inliers, noise variance rms^2 / 3 per coordinate times
    ``calibration_rot``^2); ``skip`` (N,) frames left alone (frame 0, bridged frames).
    """
    s = s if s is not None else DepthRefineSettings()
    N = A.shape[0]
    X0 = np.asarray(X0, float)
    c = X0.mean(axis=0)
    M = max(len(X0), 1)
    L0 = track_information(X0, c)
    out = A.copy()
    refined = np.zeros(N, bool)
    n_pts = np.zeros(N, np.int64)
    sig = np.full(N, np.nan)
    chi2 = np.full(N, np.nan)
    cov_k = np.zeros((N, 3, 3))
    cov_f = np.zeros((N, 3, 3))
    for t in range(N):
        rms = float(residual_rms_m[t]) if np.isfinite(residual_rms_m[t]) else 0.0
        var = max(rms, 1e-4) ** 2 / 3.0 * calibration_rot**2
        L_k = L0 * (max(int(inliers[t]), 1) / M) / var
        cov_k[t] = cov_f[t] = _rot_marginal(L_k)
        if skip[t] or len(model.points) < s.min_points:
            continue
        delta, n_used, sigma, Hd = refine_frame(model, depth_frame(t), camera, A[t], c, L_k, s)
        n_pts[t] = n_used
        if n_used < s.min_points or not np.isfinite(sigma):
            continue
        x2 = float(delta @ L_k @ delta)
        chi2[t] = x2
        if x2 > s.max_chi2:
            continue
        out[t] = A[t] @ increment_pose(delta, c)
        refined[t] = True
        sig[t] = sigma
        cov_f[t] = _rot_marginal(L_k + Hd)
    return DepthRefinement(out, refined, n_pts, sig, chi2, cov_f, cov_k, len(model.points))


def _rot_marginal(L: np.ndarray) -> np.ndarray:
    """The rotation block (3, 3) of the covariance L^-1 (rotation marginal)."""
    return np.asarray(np.linalg.pinv(L)[:3, :3])
