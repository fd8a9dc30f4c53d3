"""Identifiable alignment of a point tracker's depth to metric depth (paper Sec. III.D, step 2).

A tracker's 3D points lie on the right viewing rays at the wrong depth. With d the
tracker's depth of a point (source camera z axis, metres at the tracker's scale) and
g_t a slow per-frame gain of frame t, the metric depth is z = f_theta(d / g_t), with f
one of three models (the candidates, nested in the first):

- ``scale``           z = s d                        theta = (s,)
- ``affine``          z = s d + b                    theta = (s, b [m])
- ``inverse-affine``  1/z = a / d + c, z = d / (a + c d)   theta = (a, c [1/m])
  (affine in disparity: what monocular video-depth models output)

and g_t either measured on static background tracks (``gain``) or modelled as
log g_t = sum_k w_k (P_k(tau_t) - P_k(tau_0)) (Legendre polynomials of the normalised
time, ``drift_terms`` of them: slow drift, g_0 = 1).

Everything that constrains theta is used at once (:func:`fit_model`):

1. frame-0 measured depth at every track (object and background): f(d_0i) = z_meas_i;
2. rigidity of the object's tracks over the whole video: at the wrong theta a rigid body
   deforms as it moves in depth (its image-plane size no longer matches its depth, its
   depth extent stretches), so after the best rigid motion of each frame the residuals
   R_t X_0i(theta) + p_t - X_ti(theta) grow. The rigid motions are solved in closed form
   (weighted Kabsch) inside the residual: variable projection, so the Jacobian in theta
   is that of the profile and its covariance accounts for the per-frame poses.
3. static background tracks, through the measured gain.

A uniform scale of every point keeps a rigid body rigid, so (2) fixes everything but the
overall scale and (1) fixes that. The robust cost (Cauchy, in units of the residuals'
robust spread) is minimised per candidate on the same rows; candidates are compared by a
BIC whose sample size and cost are corrected for the correlation of a track's residuals
(:func:`select_model`), so the simpler model wins when the data cannot tell them apart.
The covariance of theta is the track-clustered sandwich H^-1 (sum_c g_c g_c^T) H^-1,
which stays honest when one track's errors are correlated over the video.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import legendre

from strep.geometry.kabsch import kabsch_common_source

BASE_MODELS: tuple[str, ...] = ("scale", "affine", "inverse-affine")
_N_BASE = {"scale": 1, "affine": 2, "inverse-affine": 2}
_PARAM_NAMES = {"scale": ("s",), "affine": ("s", "b_m"), "inverse-affine": ("a", "c_per_m")}
#: A richer candidate is chosen only if its BIC is lower by more than this (Kass-Raftery).
STRONG_EVIDENCE = 6.0
#: Cauchy loss scale, in units of the residuals' robust standard deviation.
CAUCHY_SCALE = 2.5


def depth_map(model: str, theta: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Metric depth z = f_theta(d) of tracker depths ``d`` (any shape) under ``model``."""
    if model == "scale":
        return theta[0] * d
    if model == "affine":
        return theta[0] * d + theta[1]
    if model == "inverse-affine":
        return d / np.maximum(theta[0] + theta[1] * d, 1e-3)
    raise ValueError(f"unknown depth model {model!r}")


def depth_slope(model: str, theta: np.ndarray, d: np.ndarray) -> np.ndarray:
    """dz/dd of the model at tracker depths ``d``."""
    if model in ("scale", "affine"):
        return np.full_like(d, theta[0], dtype=float)
    if model == "inverse-affine":
        return theta[0] / np.maximum(theta[0] + theta[1] * d, 1e-3) ** 2
    raise ValueError(f"unknown depth model {model!r}")


def drift_basis(n_frames: int, terms: int) -> np.ndarray:
    """(N, terms): Legendre P_1..P_terms of tau in [-1, 1] minus their frame-0 values."""
    tau = np.linspace(-1.0, 1.0, n_frames) if n_frames > 1 else np.zeros(1)
    cols = []
    for k in range(1, terms + 1):
        c = np.zeros(k + 1)
        c[k] = 1.0
        v = legendre.legval(tau, c)
        cols.append(v - v[0])
    return np.stack(cols, axis=1) if cols else np.zeros((n_frames, 0))


@dataclass(frozen=True)
class ModelSpec:
    """A candidate: the base model and how many drift terms it fits."""

    base: str
    drift_terms: int = 0

    @property
    def name(self) -> str:
        return self.base + (f"+drift{self.drift_terms}" if self.drift_terms else "")

    @property
    def n_params(self) -> int:
        return _N_BASE[self.base] + self.drift_terms

    def param_names(self) -> list[str]:
        return [*_PARAM_NAMES[self.base], *(f"drift_w{k + 1}" for k in range(self.drift_terms))]

    def initial(self, s0: float) -> np.ndarray:
        base = {"scale": [s0], "affine": [s0, 0.0], "inverse-affine": [1.0 / s0, 0.0]}[self.base]
        return np.array([*base, *([0.0] * self.drift_terms)], dtype=float)


@dataclass
class AlignmentData:
    """The rows the alignment is fitted on (a subset of frames and object tracks).

    ``rays`` (F, M, 3) camera-frame viewing rays (z = 1) of M object tracks at F frames,
    frame 0 first; ``d`` (F, M) their tracker depths; ``w`` (F, M) rigid-inlier weights
    (row 0 unused); ``gain`` (F,) measured per-frame gain (ones when not measured);
    ``basis`` (F, K) the drift basis at those frames; ``d0``, ``z0`` (K0,) tracker and
    measured frame-0 depths of tracks with a measurement, ``cluster0`` (K0,) their track
    ids (object tracks 0..M-1, background tracks after); ``sigma0`` / ``sigma_r`` robust
    spreads [m] of the depth and rigidity residuals (set by :func:`set_scales`).
    """

    rays: np.ndarray
    d: np.ndarray
    w: np.ndarray
    gain: np.ndarray
    basis: np.ndarray
    d0: np.ndarray
    z0: np.ndarray
    cluster0: np.ndarray
    sigma0: float = 0.003
    sigma_lat: float = 0.002
    sigma_rel: float = 0.004
    pooled_frame0: bool = True

    @property
    def n_clusters(self) -> int:
        ids = np.unique(np.concatenate([self.cluster0, np.flatnonzero(self.w[1:].any(axis=0))]))
        return int(min(ids.size, self.d.shape[0]))


def _aligned(
    spec: ModelSpec, theta: np.ndarray, data: AlignmentData
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Metric depth z (F, M), dz/dd d (F, M) and the gain-free tracker depth d' (F, M)."""
    nb = _N_BASE[spec.base]
    g = data.gain.copy()
    if spec.drift_terms:
        g = g * np.exp(data.basis[:, : spec.drift_terms] @ theta[nb:])
    dp = data.d / g[:, None]
    z = depth_map(spec.base, theta[:nb], dp)
    return z, depth_slope(spec.base, theta[:nb], dp) * dp, dp


def points(spec: ModelSpec, theta: np.ndarray, data: AlignmentData) -> np.ndarray:
    """Aligned camera-frame points (F, M, 3) of the fit tracks under ``theta``."""
    z, _, _ = _aligned(spec, theta, data)
    return data.rays * z[..., None]


def rigid_motions(
    spec: ModelSpec, theta: np.ndarray, data: AlignmentData
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame rigid motions (R (F-1, 3, 3), p (F-1, 3)) of frame 0 onto frames 1.. and X."""
    R, p, X, _ = _profile_motions(spec, theta, data)
    return R, p, X


def residuals(spec: ModelSpec, theta: np.ndarray, data: AlignmentData) -> np.ndarray:
    """Stacked normalised residuals: frame-0 depth rows, then rigidity rows (t, i, 3).

    A rigidity residual e = R_t X_0i + p_t - X_ti (camera frame) is whitened by the noise
    the tracker makes at both of its ends: across the viewing ray z sigma_lat (pixel
    noise grows with depth), along it (dz/dd) d sigma_rel (a relative depth error of the
    tracker, through the model), each end's covariance about its own ray (the frame-0
    end's turned by R_t): e^T Sigma^-1 e with Sigma = R_t S_0 R_t^T + S_t,
    S = z^2 sigma_lat^2 (I - u u^T) + ((dz/dd) d sigma_rel)^2 u u^T. So a model cannot
    lower its cost by shrinking every depth (the whitened residual is invariant to a
    global scale), nor by flattening the slope dz/dd: whitened along camera x, y, z
    instead, the depth noise an off-axis ray puts into x and y was divided by the
    lateral noise, and a lower slope (with a larger shift) made it cheaper (on
    object-only flows s came out 5 % low, 5.7 of its own sigmas).

    The frame-0 depth rows compare the measured depth with the track's frame-0 depth
    pooled over the video (:func:`pooled_frame0_depth`) when ``data.pooled_frame0``.
    """
    nb = _N_BASE[spec.base]
    z0_pred = depth_map(spec.base, theta[:nb], data.d0)
    R, p, X, L = _profile_motions(spec, theta, data)
    if data.pooled_frame0:
        obj = data.cluster0 < X.shape[1]
        z0_pred = z0_pred.copy()
        z0_pred[obj] = pooled_frame0_depth(R, p, X, data.w)[data.cluster0[obj]]
    r0 = (z0_pred - data.z0) / data.sigma0
    pred = np.einsum("fij,mj->fmi", R, X[0]) + p[:, None, :]
    rr = _whiten(L, pred - X[1:]) * np.sqrt(data.w[1:])[..., None]
    return np.concatenate([r0, rr.ravel()])


def _whiten(L: np.ndarray, e: np.ndarray) -> np.ndarray:
    """L^-1 e for lower-triangular L (..., 3, 3) and e (..., 3) (forward substitution)."""
    y0 = e[..., 0] / L[..., 0, 0]
    y1 = (e[..., 1] - L[..., 1, 0] * y0) / L[..., 1, 1]
    y2 = (e[..., 2] - L[..., 2, 0] * y0 - L[..., 2, 1] * y1) / L[..., 2, 2]
    return np.stack([y0, y1, y2], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
    """Unit vectors along ``v`` (..., 3); 0 where v is 0 (a track without a point there)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.asarray(v / np.where(n > 0, n, 1.0))


def _ray_cov(u: np.ndarray, lat: np.ndarray, along: np.ndarray) -> np.ndarray:
    """Covariance (..., 3, 3) of a point with noise ``lat`` across and ``along`` its unit ray u."""
    uu = u[..., :, None] * u[..., None, :]
    return (lat**2)[..., None, None] * (np.eye(3) - uu) + (along**2)[..., None, None] * uu


def pooled_frame0_depth(R: np.ndarray, p: np.ndarray, X: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Each object track's frame-0 depth from every frame it is a rigid inlier in (M,), m.

    The track's point at frame t pulled back to frame 0 by that frame's rigid motion,
    R_t^T (X_ti - p_t), averaged with its frame-0 point X_0i (weights ``w`` (F, M), row 0
    unused: frame 0 counts once); the camera-frame z of the mean. ``R`` (F-1, 3, 3),
    ``p`` (F-1, 3), ``X`` (F, M, 3) camera frame at frame 0. The frame-0 depth rows then
    compare the measured depth with a track depth whose tracker noise is averaged down
    (less error in the regressor: less regression dilution of the slope).
    """
    back = np.einsum("fji,fmj->fmi", R, X[1:] - p[:, None, :])
    wt = w[1:, :, None]
    num = X[0] + (wt * back).sum(axis=0)
    den = 1.0 + wt.sum(axis=0)
    return np.asarray((num / den)[:, 2])


def _profile_motions(
    spec: ModelSpec, theta: np.ndarray, data: AlignmentData
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The per-frame rigid motions at ``theta`` and the whitening of their residuals.

    Returns R (F-1, 3, 3), p (F-1, 3) (weighted Kabsch on the inliers), the points
    X (F, M, 3) and L (F-1, M, 3, 3), the Cholesky factor of each rigidity residual's
    covariance R_t S_0 R_t^T + S_t (see :func:`residuals`).
    """
    z, dz, _ = _aligned(spec, theta, data)
    X = data.rays * z[..., None]
    u = _unit(data.rays)
    S = _ray_cov(u, z * data.sigma_lat, np.abs(dz) * data.sigma_rel)  # (F, M, 3, 3)
    R, p = kabsch_common_source(X[0], X[1:], data.w[1:])
    S0 = np.einsum("fij,mjk,flk->fmil", R, S[0], R)
    cov = S0 + S[1:] + 1e-14 * np.eye(3)
    return R, p, X, np.linalg.cholesky(cov)


def _clusters(data: AlignmentData) -> tuple[np.ndarray, np.ndarray]:
    """Per-row cluster ids: by track, and by frame (F, M = frames, tracks).

    The frame-0 depth rows are one cluster each in the by-frame clustering, not one
    cluster "frame 0": where they are all of a parameter's evidence (the overall scale,
    which rigidity cannot see), the summed score of that one cluster is zero at the
    optimum and the two-way covariance of the parameter collapsed to nothing (s +- 5e-6).
    """
    F, M = data.d.shape
    rig = np.broadcast_to(np.arange(M)[None, :, None], (F - 1, M, 3)).ravel()
    frm = np.broadcast_to(np.arange(1, F)[:, None, None], (F - 1, M, 3)).ravel()
    return (
        np.concatenate([data.cluster0, rig]),
        np.concatenate([F + np.arange(data.cluster0.size, dtype=np.int64), frm]),
    )


def two_way_cluster_cov(
    Hinv: np.ndarray, score: np.ndarray, by_track: np.ndarray, by_frame: np.ndarray
) -> np.ndarray:
    """Sandwich covariance clustered two ways (Cameron, Gelbach & Miller 2011).

    V = V_track + V_frame - V_rows, each H^-1 (sum_c g_c g_c^T) H^-1 with g_c the summed
    score of a cluster's rows: errors shared by one track over the video (tracker
    drift) and by one frame over its tracks (per-frame depth or pose error) both widen
    it. Negative eigenvalues (possible in small samples) are clipped to 0.
    """

    def meat(ids: np.ndarray) -> np.ndarray:
        G = np.zeros((int(ids.max()) + 1 if ids.size else 1, score.shape[1]))
        np.add.at(G, ids, score)
        C = int(np.count_nonzero(np.any(G != 0, axis=1)))
        k = score.shape[1]
        return G.T @ G * (C / max(C - k, 1))  # small-sample correction, C clusters, k params

    V_t = Hinv @ meat(by_track) @ Hinv
    V_f = Hinv @ meat(by_frame) @ Hinv
    V_r = Hinv @ (score.T @ score) @ Hinv
    lam, Q = np.linalg.eigh(0.5 * ((V_t + V_f - V_r) + (V_t + V_f - V_r).T))
    return np.asarray((Q * np.maximum(lam, 0.0)) @ Q.T)


def set_scales(spec: ModelSpec, theta: np.ndarray, data: AlignmentData) -> None:
    """Robust spreads (1.4826 MAD) of the depth and rigidity residuals at ``theta``.

    The rigidity residual's components across frame t's viewing ray, over z (both ends'
    in quadrature), give sigma_lat; along it, over (dz/dd) d, sigma_rel.
    """
    data.sigma0, data.sigma_lat, data.sigma_rel = 1.0, 1.0, 1.0
    r = residuals(spec, theta, data)
    k0 = data.d0.size
    r0 = r[:k0]
    z, dz, _ = _aligned(spec, theta, data)
    R, p, X = rigid_motions(spec, theta, data)
    e = np.einsum("fij,mj->fmi", R, X[0]) + p[:, None, :] - X[1:]
    u = _unit(data.rays[1:])
    along = np.einsum("fmi,fmi->fm", e, u)
    across = np.linalg.norm(e - along[..., None] * u, axis=-1) / np.sqrt(2.0)
    across = across / np.sqrt(z[:1] ** 2 + z[1:] ** 2)
    along = along / np.maximum(np.sqrt(dz[:1] ** 2 + dz[1:] ** 2), 1e-9)
    on = data.w[1:] > 0

    def mad(x: np.ndarray, floor: float) -> float:
        return max(1.4826 * float(np.median(np.abs(x))), floor) if x.size else 1.0

    data.sigma0 = mad(r0 - np.median(r0), 1e-4) if k0 else 1.0
    # |across| / sqrt(2) of a 2D Gaussian: its median is 0.833 sigma (Rayleigh), not 0.674
    data.sigma_lat = max(float(np.median(across[on])) / 0.8326, 1e-5) if on.any() else 1.0
    data.sigma_rel = mad(along[on], 1e-5)


@dataclass
class ModelFit:
    """One candidate fitted: parameters, covariance (track-clustered sandwich), evidence."""

    spec: ModelSpec
    theta: np.ndarray
    cov: np.ndarray
    cost: float
    n_rows: int
    n_clusters: int
    design_effect: float = 1.0
    bic: float = float("nan")
    rigidity_rms_m: float = float("nan")
    depth_rms_m: float = float("nan")
    depth_inlier_fraction: float = float("nan")
    rigidity_inlier_fraction: float = float("nan")
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.cov), 0.0))

    def params(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.spec.param_names(), self.theta, strict=True)}

    def scale_shift(self, d_ref: float) -> tuple[float, float]:
        """(s, b [m]) of z = s d + b: exact for scale and affine, the tangent at ``d_ref``."""
        th = self.theta
        if self.spec.base == "scale":
            return float(th[0]), 0.0
        if self.spec.base == "affine":
            return float(th[0]), float(th[1])
        den = th[0] + th[1] * d_ref
        slope = float(th[0] / den**2)
        return slope, float(d_ref / den - slope * d_ref)

    def param_std(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.spec.param_names(), self.std, strict=True)}


def _cauchy(u2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cauchy rho(u^2) and its derivative, scale CAUCHY_SCALE (rho ~ u^2 for small u)."""
    c2 = CAUCHY_SCALE**2
    return c2 * np.log1p(u2 / c2), 1.0 / (1.0 + u2 / c2)


def _jacobian(spec: ModelSpec, theta: np.ndarray, data: AlignmentData) -> np.ndarray:
    cols = []
    for j in range(theta.size):
        h = 1e-5 * max(abs(float(theta[j])), 0.05)
        tp, tm = theta.copy(), theta.copy()
        tp[j] += h
        tm[j] -= h
        cols.append((residuals(spec, tp, data) - residuals(spec, tm, data)) / (2 * h))
    return np.stack(cols, axis=1)


def fit_model(
    spec: ModelSpec,
    data: AlignmentData,
    s0: float,
    *,
    loss: str = "cauchy",
    x0: np.ndarray | None = None,
) -> ModelFit:
    """Robust fit of one candidate on ``data`` (normalised residuals, scipy least_squares)."""
    from scipy.optimize import least_squares

    start = spec.initial(s0) if x0 is None else np.asarray(x0, dtype=float)
    lower = np.full(start.size, -np.inf)
    lower[0] = 1e-3  # s > 0 (scale, affine) or a > 0 (inverse-affine)
    sol = least_squares(
        lambda th: residuals(spec, th, data),
        start,
        loss=loss,
        f_scale=CAUCHY_SCALE,
        bounds=(lower, np.inf),
        x_scale="jac",
        max_nfev=200,
    )
    theta = np.asarray(sol.x, dtype=float)
    r = residuals(spec, theta, data)
    rho, w = _cauchy(r**2)
    J = _jacobian(spec, theta, data)
    H = J.T @ (w[:, None] * J)
    Hinv = np.linalg.pinv(H)
    score = (w * r)[:, None] * J  # per-row gradient of the cost / 2
    cov = two_way_cluster_cov(Hinv, score, *_clusters(data))
    deff = float(np.median(np.diag(cov) / np.maximum(np.diag(Hinv), 1e-300)))
    k0 = data.d0.size
    r0 = r[:k0]
    rr = r[k0:].reshape(-1, 3)
    on = data.w[1:].ravel() > 0
    rn = np.linalg.norm(rr[on], axis=1)
    R, p, X = rigid_motions(spec, theta, data)
    pred = np.einsum("fij,mj->fmi", R, X[0]) + p[:, None, :]
    raw = np.linalg.norm(pred - X[1:], axis=-1)[data.w[1:] > 0]
    return ModelFit(
        spec=spec,
        theta=theta,
        cov=cov,
        cost=float(rho.sum()),
        n_rows=int(r.size),
        n_clusters=data.n_clusters,
        design_effect=max(deff, 1.0) if np.isfinite(deff) else 1.0,
        rigidity_rms_m=float(np.sqrt(np.mean(raw**2))) if raw.size else 0.0,
        depth_rms_m=float(np.sqrt(np.mean(np.minimum(r0**2, 9.0))) * data.sigma0) if k0 else 0.0,
        depth_inlier_fraction=float(np.mean(np.abs(r0) < 3.0)) if k0 else float("nan"),
        rigidity_inlier_fraction=float(np.mean(rn < 3.0 * np.sqrt(3.0))) if rn.size else 1.0,
    )


def select_model(fits: list[ModelFit]) -> ModelFit:
    """The candidate with the lowest corrected BIC (simpler first on ties); sets ``bic``.

    BIC_M = cost_M / D + k_M ln(n), with cost the robust cost of the normalised residuals
    (~ -2 log L), n the number of independent clusters (the fewer of tracks and frames)
    and D the design effect (two-way clustered over naive variance, >= 1) of the richest
    model: correlated rows count as fewer observations, so the penalty is not swamped by
    repeated measurements of one track or one frame. Of the candidates within
    ``STRONG_EVIDENCE`` of the lowest BIC the one with the fewest parameters is chosen.
    """
    richest = max(fits, key=lambda f: (f.spec.n_params, -f.cost))
    D = richest.design_effect
    for f in fits:
        f.bic = f.cost / D + f.spec.n_params * np.log(max(f.n_clusters, 2))
    best = min(f.bic for f in fits)
    # a richer model must win by strong evidence (Kass & Raftery: Delta BIC > 6)
    close = [f for f in fits if f.bic - best < STRONG_EVIDENCE]
    return min(close, key=lambda f: (f.spec.n_params, f.bic))


def sigma_points(fit: ModelFit) -> list[np.ndarray]:
    """theta +- sqrt(lambda_k) v_k along the principal axes of the covariance (2k points)."""
    lam, V = np.linalg.eigh(0.5 * (fit.cov + fit.cov.T))
    out = []
    for k in range(lam.size):
        step = np.sqrt(max(float(lam[k]), 0.0)) * V[:, k]
        out += [fit.theta + step, fit.theta - step]
    return out


def motion_spread(
    spec: ModelSpec,
    thetas: list[np.ndarray],
    theta_ref: np.ndarray,
    data: AlignmentData,
    centroid_cam: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """How the recovered motion moves with theta: per fit frame (F,) centroid [m], rotation [rad].

    For each theta of ``thetas`` the rigid motions of the fit frames are recomputed
    (fixed inliers) and compared with those at ``theta_ref``: the displacement of the
    object's frame-0 centroid ``centroid_cam`` (camera frame) under the motion and the
    angle between the rotations. Returns the root sum of squares over pairs of sigma
    points (each pair's larger side), i.e. one standard deviation to first order (a
    little more where the motion is not linear in theta); frame 0 is 0.
    """
    R0, p0, _ = rigid_motions(spec, theta_ref, data)
    y0 = R0 @ centroid_cam + p0
    F = data.d.shape[0]
    var_p = np.zeros(F)
    var_r = np.zeros(F)
    for a in range(0, len(thetas), 2):
        dps, drs = [], []
        for th in thetas[a : a + 2]:
            R, p, _ = rigid_motions(spec, th, data)
            y = R @ centroid_cam + p
            dps.append(np.linalg.norm(y - y0, axis=1))
            cos = (np.einsum("fij,fij->f", R, R0) - 1.0) / 2.0
            drs.append(np.arccos(np.clip(cos, -1.0, 1.0)))
        var_p[1:] += np.max(dps, axis=0) ** 2  # the larger side: f is not linear in theta
        var_r[1:] += np.max(drs, axis=0) ** 2
    return np.sqrt(var_p), np.sqrt(var_r)


def motion_difference(
    spec_a: ModelSpec,
    theta_a: np.ndarray,
    spec_b: ModelSpec,
    theta_b: np.ndarray,
    data: AlignmentData,
    centroid_cam: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Per fit frame (F,) difference of the motions under two fitted models: [m], [rad]."""
    Ra, pa, _ = rigid_motions(spec_a, theta_a, data)
    Rb, pb, _ = rigid_motions(spec_b, theta_b, data)
    dp = np.linalg.norm((Ra - Rb) @ centroid_cam + pa - pb, axis=1)
    cos = (np.einsum("fij,fij->f", Ra, Rb) - 1.0) / 2.0
    dr = np.arccos(np.clip(cos, -1.0, 1.0))
    return np.concatenate([[0.0], dp]), np.concatenate([[0.0], dr])
