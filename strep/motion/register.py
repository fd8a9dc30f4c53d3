"""Robust rigid registration of a frame's points to frame 0 (RANSAC + Kabsch, batched over frames).

Used by motion recovery (the object's tracks, every frame) and by the depth alignment
(the inlier sets its rigidity residuals are computed on).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from strep.geometry.kabsch import kabsch_common_source, triad


class RegistrationSettings(Protocol):
    """The fields of ``RecoverySettings`` the registration reads."""

    @property
    def n_hypotheses(self) -> int: ...
    @property
    def n_score_points(self) -> int: ...
    @property
    def inlier_threshold_m(self) -> float: ...
    @property
    def refine_iterations(self) -> int: ...


def _sample_visible(
    order: np.ndarray, n_vis: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator
) -> np.ndarray:
    """Random indices (F, *shape) of visible tracks per frame (with replacement)."""
    r = rng.random((order.shape[0], *shape))
    k = np.floor(r * n_vis.reshape((-1,) + (1,) * len(shape))).astype(np.int64)
    k = np.minimum(k, np.maximum(n_vis.reshape((-1,) + (1,) * len(shape)) - 1, 0))
    return np.take_along_axis(order, k.reshape(order.shape[0], -1), axis=1).reshape(k.shape)


def register_frames(
    X0: np.ndarray,
    Xt: np.ndarray,
    vis: np.ndarray,
    s: RegistrationSettings,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC + Kabsch registration of frames Xt (F, M, 3) to the frame-0 points X0 (M, 3).

    Returns R (F, 3, 3), p (F, 3) with Xt ~ R X0 + p, the inlier mask (F, M) and the
    RMS inlier residual (F,) [m].
    """
    F = Xt.shape[0]
    # Work about the frame-0 centroid c (small coordinates: no cancellation in d2 below);
    # y - c = R (x - c) + p'  <=>  y = R x + (p' + c - R c).
    c = X0.mean(axis=0)
    X0 = X0 - c
    Xt = Xt - c
    order = np.argsort(~vis, axis=1, kind="stable")  # visible tracks first
    n_vis = vis.sum(axis=1)
    H, S = s.n_hypotheses, s.n_score_points
    thr2 = s.inlier_threshold_m**2
    # Hypotheses: 3-point closed-form (TRIAD) transforms, batched over (F, H).
    tri = _sample_visible(order, n_vis, (H, 3), rng)  # (F, H, 3)
    fr = np.arange(F)[:, None, None]
    R_h, p_h = triad(X0[tri], Xt[fr, tri])  # (F, H, 3, 3), (F, H, 3)
    # MSAC score on a random subset of visible tracks. With x the frame-0 point and y
    # the frame-t point, ||R x + p - y||^2 = |x|^2 + |y|^2 + |p|^2 + 2 (R^T p).x
    # - 2 p.y - 2 vec(R).vec(y x^T): one batched (H, 15) @ (15, S) product per frame.
    sub = _sample_visible(order, n_vis, (S,), rng)  # (F, S)
    x = X0[sub]  # (F, S, 3)
    y = Xt[np.arange(F)[:, None], sub]
    phi = np.concatenate([(y[..., :, None] * x[..., None, :]).reshape(F, S, 9), x, y], axis=-1)
    q = np.einsum("fhji,fhj->fhi", R_h, p_h)  # R^T p
    psi = np.concatenate([-2.0 * R_h.reshape(F, H, 9), 2.0 * q, -2.0 * p_h], axis=-1)
    d2 = psi @ np.swapaxes(phi, 1, 2)  # (F, H, S)
    d2 += (np.einsum("fsi,fsi->fs", x, x) + np.einsum("fsi,fsi->fs", y, y))[:, None, :]
    d2 += np.einsum("fhi,fhi->fh", p_h, p_h)[:, :, None]
    cost = np.minimum(d2, thr2).sum(-1)
    best = np.argmin(cost, axis=1)
    R = R_h[np.arange(F), best]
    p = p_h[np.arange(F), best]
    R, p, inl, rms = _refine(X0, Xt, vis, R, p, s)
    return R, p + c - R @ c, inl, rms


def refine_frames(
    X0: np.ndarray,
    Xt: np.ndarray,
    vis: np.ndarray,
    R: np.ndarray,
    p: np.ndarray,
    s: RegistrationSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inlier-Kabsch refinement of frames Xt (F, M, 3) from initial poses R (F, 3, 3), p (F, 3).

    Xt ~ R X0 + p (world frame, metres). The inliers of the initial pose (residual below
    ``inlier_threshold_m``) seed ``refine_iterations`` rounds of weighted Kabsch; returns
    R, p, the inlier mask (F, M) and the RMS inlier residual (F,) as ``register_frames``.
    """
    c = X0.mean(axis=0)
    p_c = p + np.einsum("fij,j->fi", R, c) - c  # the same motion about the centroid
    R, p_c, inl, rms = _refine(X0 - c, Xt - c, vis, R, p_c, s)
    return R, p_c + c - R @ c, inl, rms


def _refine(
    X0: np.ndarray,
    Xt: np.ndarray,
    vis: np.ndarray,
    R: np.ndarray,
    p: np.ndarray,
    s: RegistrationSettings,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inlier-Kabsch rounds on centred coordinates (see ``refine_frames``)."""
    thr2 = s.inlier_threshold_m**2
    X0T, XtT = np.ascontiguousarray(X0.T), np.ascontiguousarray(np.swapaxes(Xt, 1, 2))
    for _ in range(max(s.refine_iterations, 1)):
        res2 = residual2(R, p, X0T, XtT)
        inl = vis & (res2 < thr2)
        R, p = kabsch_common_source(X0, Xt, inl.astype(float))
    res2 = residual2(R, p, X0T, XtT)
    inl = vis & (res2 < thr2)
    cnt = inl.sum(axis=1)
    rms = np.sqrt((res2 * inl).sum(axis=1) / np.maximum(cnt, 1))
    return R, p, inl, rms


def residual2(R: np.ndarray, p: np.ndarray, X0T: np.ndarray, XtT: np.ndarray) -> np.ndarray:
    """||R_f x_m + p_f - y_fm||^2 as (F, M); R (F,3,3), p (F,3), X0T (3,M), XtT (F,3,M).

    One (3F, 3) @ (3, M) matrix product for all frames.
    """
    F = R.shape[0]
    d = (R.reshape(F * 3, 3) @ X0T).reshape(F, 3, -1)
    d += p[:, :, None] - XtT
    return np.einsum("fim,fim->fm", d, d)
