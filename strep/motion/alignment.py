"""Depth alignment of a flow's object tracks: candidates fitted, one chosen, its uncertainty.

Pipeline position: step 2 of motion recovery (``strep.motion.recovery``), between track
selection and the rigid registration. The maths is in :mod:`strep.motion.depth`; this
module picks the rows (a subset of frames and tracks), the rigid inliers (RANSAC at the
current estimate, twice), the per-frame gain (measured on static background tracks when
there are enough of them, otherwise modelled as slow drift), fits every candidate and
propagates the chosen one's covariance, and the spread between it and the candidates the
evidence cannot rule out, to the recovered motion (per-frame position and rotation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.motion.depth import (
    BASE_MODELS,
    STRONG_EVIDENCE,
    AlignmentData,
    ModelFit,
    ModelSpec,
    depth_map,
    drift_basis,
    fit_model,
    motion_difference,
    motion_spread,
    select_model,
    set_scales,
    sigma_points,
)
from strep.motion.register import RegistrationSettings, register_frames

#: Candidates within this BIC of the chosen one count as not ruled out (Kass-Raftery "strong").
AMBIGUOUS_BIC = 2.0 * STRONG_EVIDENCE
DRIFT_TERMS = 3


@dataclass(frozen=True)
class DepthAlignment:
    """The chosen depth model and what it leaves uncertain.

    ``fit`` the chosen candidate, ``fits`` all of them (BIC set); ``gain`` (N,) the
    per-frame gain g_t removed (measured and/or drift); ``gain_source`` "background",
    "drift" or "none"; ``spread_pos_m`` / ``spread_rot_rad`` (N,) one standard deviation
    of the recovered motion (object centroid, rotation) from the parameters' covariance;
    ``ambiguity_pos_m`` / ``ambiguity_rot_rad`` (N,) the largest difference of the motion
    under a candidate within ``AMBIGUOUS_BIC`` of the chosen one; ``n_fit_frames`` /
    ``n_fit_tracks`` the rows' size; ``n_background`` static background tracks used.
    """

    fit: ModelFit
    fits: list[ModelFit]
    gain: np.ndarray
    gain_source: str
    spread_pos_m: np.ndarray
    spread_rot_rad: np.ndarray
    ambiguity_pos_m: np.ndarray
    ambiguity_rot_rad: np.ndarray
    n_fit_frames: int
    n_fit_tracks: int
    n_background: int

    def metric_depth(self, d: np.ndarray) -> np.ndarray:
        """Metric depths (N, M) of tracker depths d (N, M) (all frames of the video)."""
        nb = self.fit.spec.n_params - self.fit.spec.drift_terms
        return depth_map(self.fit.spec.base, self.fit.theta[:nb], d / self.gain[:, None])


def static_background_gain(
    uv: np.ndarray, z: np.ndarray, visible: np.ndarray, *, static_px: float, min_tracks: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame gain g_t (N,) from static background tracks and which frames measured it.

    ``uv`` (N, B, 2), ``z`` (N, B) tracker depths, ``visible`` (N, B). A track within
    ``static_px`` of its frame-0 pixel is static; g_t = median z_t / z_0 over frames with
    at least ``min_tracks`` of them (others interpolated; g_0 = 1).
    """
    N = z.shape[0]
    g = np.ones(N)
    good = np.zeros(N, dtype=bool)
    good[0] = True
    if z.shape[1] == 0:
        return g, good
    z0 = z[0].astype(float)
    moved = np.linalg.norm(uv - uv[:1], axis=-1) > static_px
    ok = visible & visible[:1] & ~moved & (z > 1e-6) & (z0 > 1e-6)
    good |= ok.sum(axis=1) >= min_tracks
    ratio = np.where(ok, z / np.where(z0 > 1e-6, z0, 1.0), np.nan)
    rows = np.flatnonzero(good[1:]) + 1
    if rows.size:
        g[rows] = np.nanmedian(ratio[rows], axis=1)
    known = np.flatnonzero(good)
    return np.interp(np.arange(N), known, g[known]), good


def _rays(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    z = P[..., 2]
    ok = np.isfinite(P).all(axis=-1) & (z > 1e-6)
    zs = np.where(ok, z, 1.0)
    return np.where(ok[..., None], P / zs[..., None], 0.0), np.where(ok, z, 1.0), ok


def _frame_gain(
    background: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    n_frames: int,
    *,
    measure_gain: bool,
    static_px: float,
    min_background_tracks: int,
) -> tuple[np.ndarray, str, int, int]:
    """(gain (N,), its source, background tracks, drift terms to fit): the per-frame gain
    measured on static background tracks when at least half the frames have enough of
    them (5 per frame will do when there are few); otherwise ``DRIFT_TERMS`` drift terms."""
    uv_b, z_b, vis_b, _ = background
    gain = np.ones(n_frames)
    gain_source = "none"
    n_bg = 0
    drift = 0
    if measure_gain:
        g, good = static_background_gain(
            uv_b, z_b, vis_b, static_px=static_px, min_tracks=min_background_tracks
        )
        n_bg = int(uv_b.shape[1])
        if good.mean() < 0.5 and n_bg >= 5:  # few background tracks: fewer per frame will do
            g, good = static_background_gain(uv_b, z_b, vis_b, static_px=static_px, min_tracks=5)
        if good.mean() >= 0.5:
            gain, gain_source = g, "background"
        else:
            drift, gain_source = DRIFT_TERMS, "drift"
    return gain, gain_source, n_bg, drift


def _alignment_rows(
    P: np.ndarray,
    vis: np.ndarray,
    z_meas0: np.ndarray,
    background: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    gain: np.ndarray,
    rng: np.random.Generator,
    *,
    max_frames: int,
    max_tracks: int,
    max_background_rows: int,
) -> tuple[AlignmentData, np.ndarray, np.ndarray]:
    """(the rows, their frames (F,), their object tracks (M,)): up to ``max_frames``
    frames (frame 0 first), up to ``max_tracks`` object tracks seen at frame 0 and in
    another, and for frame 0 the tracks with a measured depth (object tracks first, then
    up to ``max_background_rows`` background tracks)."""
    N = vis.shape[0]
    _, z_b, vis_b, zm_b = background
    frames = np.unique(np.round(np.linspace(0, N - 1, min(N, max_frames))).astype(int))
    seen = vis[frames].sum(axis=0)
    usable = np.flatnonzero(vis[0] & (seen >= 2))
    if usable.size < 3:
        raise ValueError(f"only {usable.size} object tracks are seen in two or more frames")
    if usable.size > max_tracks:
        usable = np.sort(rng.choice(usable, max_tracks, replace=False))
    rays, d, ok = _rays(P[np.ix_(frames, usable)])
    w = (vis[np.ix_(frames, usable)] & ok).astype(float)
    has0 = (z_meas0[usable] > 0) & ok[0]
    d0 = [d[0][has0]]
    z0 = [z_meas0[usable][has0]]
    c0 = [np.flatnonzero(has0)]
    bg_rows = np.flatnonzero(vis_b[0] & (zm_b > 0) & (z_b[0] > 1e-6)) if zm_b.size else np.zeros(0)
    if bg_rows.size > max_background_rows:
        bg_rows = np.sort(rng.choice(bg_rows, max_background_rows, replace=False))
    if bg_rows.size:
        d0.append(z_b[0, bg_rows].astype(float))
        z0.append(zm_b[bg_rows].astype(float))
        c0.append(usable.size + np.arange(bg_rows.size))
    data = AlignmentData(
        rays=rays,
        d=d,
        w=w,
        gain=gain[frames],
        basis=drift_basis(N, DRIFT_TERMS)[frames],
        d0=np.concatenate(d0),
        z0=np.concatenate(z0),
        cluster0=np.concatenate(c0).astype(np.int64),
    )
    if data.d0.size < 3:
        raise ValueError("fewer than 3 tracks have a measured frame-0 depth")
    return data, frames, usable


def _fit_candidates(
    data: AlignmentData,
    drift: int,
    candidates: tuple[str, ...],
    settings: RegistrationSettings,
    rng: np.random.Generator,
) -> tuple[list[ModelFit], ModelFit]:
    """(every candidate's fit, the one chosen by BIC) on the same rows and rigid inliers.

    Two rounds find the inliers: RANSAC at the pure scale, then at a first robust fit of
    the richest model (affine, with ``drift`` terms); the robust scales are set at each.
    """
    s0 = float(np.median(data.z0 / data.d0))
    w_vis = data.w.copy()

    def inliers(spec: ModelSpec, theta: np.ndarray) -> None:
        from strep.motion.depth import points

        X = points(spec, theta, data)
        _, _, inl, _ = register_frames(X[0], X[1:], w_vis[1:] > 0, settings, rng)
        data.w = np.concatenate([w_vis[:1], inl.astype(float)])

    scale = ModelSpec("scale")
    inliers(scale, scale.initial(s0))
    set_scales(scale, scale.initial(s0), data)
    rich = ModelSpec("affine", drift)
    first = fit_model(rich, data, s0, loss="soft_l1")
    inliers(rich, first.theta)
    set_scales(rich, first.theta, data)
    specs = [ModelSpec(b, k) for b in candidates for k in sorted({0, drift})]
    fits = [fit_model(sp, data, s0) for sp in specs]
    return fits, select_model(fits)


def _ambiguity(
    best: ModelFit, fits: list[ModelFit], data: AlignmentData, centroid_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Largest difference (position [m], rotation [rad]) per row frame (F,) of the motion
    under a candidate within ``AMBIGUOUS_BIC`` of ``best``; zeros when none is."""
    F = data.d.shape[0]
    amb_p = np.zeros(F)
    amb_r = np.zeros(F)
    for f in fits:
        if f is best or f.bic - best.bic >= AMBIGUOUS_BIC:
            continue
        dp, dr = motion_difference(best.spec, best.theta, f.spec, f.theta, data, centroid_cam)
        amb_p, amb_r = np.maximum(amb_p, dp), np.maximum(amb_r, dr)
    return amb_p, amb_r


def align_depth(
    P: np.ndarray,
    vis: np.ndarray,
    z_meas0: np.ndarray,
    background: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    centroid_cam: np.ndarray,
    settings: RegistrationSettings,
    rng: np.random.Generator,
    *,
    measure_gain: bool = True,
    static_px: float = 2.0,
    min_background_tracks: int = 20,
    max_frames: int = 61,
    max_tracks: int = 300,
    max_background_rows: int = 300,
    candidates: tuple[str, ...] = BASE_MODELS,
) -> DepthAlignment:
    """Fit the depth model of the object tracks ``P`` (N, M, 3), camera frame, tracker depth.

    ``vis`` (N, M) visibility; ``z_meas0`` (M,) measured frame-0 depth at each track's
    pixel [m] (0 = missing); ``background`` = (uv (N, B, 2), tracker depth (N, B),
    visible (N, B), measured frame-0 depth (B,)) of the tracks outside the object mask;
    ``centroid_cam`` (3,) the object's frame-0 centroid in the camera frame [m].
    Raises ``ValueError`` when there is nothing to fit on.
    """
    N = vis.shape[0]
    gain, gain_source, n_bg, drift = _frame_gain(
        background,
        N,
        measure_gain=measure_gain,
        static_px=static_px,
        min_background_tracks=min_background_tracks,
    )
    data, frames, usable = _alignment_rows(
        P,
        vis,
        z_meas0,
        background,
        gain,
        rng,
        max_frames=max_frames,
        max_tracks=max_tracks,
        max_background_rows=max_background_rows,
    )
    fits, best = _fit_candidates(data, drift, candidates, settings, rng)
    ref = best.theta
    sp_p, sp_r = motion_spread(best.spec, sigma_points(best), ref, data, centroid_cam)
    amb_p, amb_r = _ambiguity(best, fits, data, centroid_cam)
    full_gain = gain.copy()
    if best.spec.drift_terms:
        nb = best.spec.n_params - best.spec.drift_terms
        full_gain = full_gain * np.exp(drift_basis(N, best.spec.drift_terms) @ best.theta[nb:])
    t = np.arange(N)
    return DepthAlignment(
        fit=best,
        fits=fits,
        gain=full_gain,
        gain_source=gain_source if (gain_source != "drift" or best.spec.drift_terms) else "none",
        spread_pos_m=np.interp(t, frames, sp_p),
        spread_rot_rad=np.interp(t, frames, sp_r),
        ambiguity_pos_m=np.interp(t, frames, amb_p),
        ambiguity_rot_rad=np.interp(t, frames, amb_r),
        n_fit_frames=int(frames.size),
        n_fit_tracks=int(usable.size),
        n_background=n_bg,
    )
