"""Batched weighted Kabsch: the least-squares rigid transform between point sets.

Used by motion recovery (RANSAC hypotheses and inlier refinement) and by anything
registering corresponding 3D points. Everything is vectorised over leading batch
dimensions so many hypotheses or frames are solved in one numpy call.
"""

from __future__ import annotations

import numpy as np


def kabsch(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) minimising sum_i w_i ||R src_i + p - dst_i||^2 (Kabsch / Umeyama, no scale).

    ``src``, ``dst``: (..., K, 3) corresponding points; ``weights``: (..., K) >= 0 or
    None (all ones). Returns R (..., 3, 3) proper rotations and p (..., 3). With
    c_s, c_d the weighted centroids and H = sum w (src - c_s)(dst - c_d)^T = U S V^T,
    R = V diag(1, 1, det(V U^T)) U^T and p = c_d - R c_s. Batches whose weights sum
    to 0 return the identity.
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    w = np.ones(src.shape[:-1]) if weights is None else np.asarray(weights, dtype=float)
    wsum = w.sum(axis=-1, keepdims=True)
    empty = wsum[..., 0] <= 0
    wn = w / np.where(wsum > 0, wsum, 1.0)
    c_s = (wn[..., None, :] @ src)[..., 0, :]
    c_d = (wn[..., None, :] @ dst)[..., 0, :]
    # H = sum_k w_k (src_k - c_s)(dst_k - c_d)^T = sum_k w_k src_k dst_k^T - c_s c_d^T
    H = np.swapaxes(src * wn[..., None], -1, -2) @ dst - c_s[..., :, None] * c_d[..., None, :]
    R = rotation_from_covariance(H)
    p = c_d - (R @ c_s[..., :, None])[..., 0]
    if np.any(empty):
        R[empty] = np.eye(3)
        p[empty] = 0.0
    return R, p


def rotation_from_covariance(H: np.ndarray) -> np.ndarray:
    """The Kabsch rotation of cross-covariances H (..., 3, 3) = sum w (src - c_s)(dst - c_d)^T.

    With H = U S V^T: R = V diag(1, 1, det(V U^T)) U^T, a proper rotation (..., 3, 3)
    maximising trace(R H) (the reflection case is flipped; det 0 counts as +1).
    """
    U, _, Vt = np.linalg.svd(H)
    V = np.swapaxes(Vt, -1, -2)
    d = np.sign(np.linalg.det(V @ np.swapaxes(U, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    V[..., :, 2] *= d[..., None]
    return np.asarray(V @ np.swapaxes(U, -1, -2))


def _triad(P: np.ndarray) -> np.ndarray:
    """Orthonormal frame (..., 3, 3) (columns e1, e2, e3) of triangles P (..., 3, 3)."""
    e1 = P[..., 1, :] - P[..., 0, :]
    e1 = e1 / np.maximum(np.linalg.norm(e1, axis=-1, keepdims=True), 1e-12)
    e3 = np.cross(e1, P[..., 2, :] - P[..., 0, :])
    e3 = e3 / np.maximum(np.linalg.norm(e3, axis=-1, keepdims=True), 1e-12)
    e2 = np.cross(e3, e1)
    return np.stack([e1, e2, e3], axis=-1)


def triad(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form rigid transform from three point pairs (TRIAD), batched: RANSAC hypotheses.

    ``src``, ``dst`` (..., 3, 3): three corresponding points per batch. With B(P) the
    frame [e1, e2, e3] of a triangle (e1 along P1 - P0, e3 normal to its plane),
    R = B(dst) B(src)^T and p = mean(dst) - R mean(src). Exact for noise-free,
    non-collinear points (then equal to Kabsch); cheaper than an SVD per hypothesis.
    Degenerate (collinear) triangles give an arbitrary rotation, which RANSAC scoring
    rejects.
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    R = _triad(dst) @ np.swapaxes(_triad(src), -1, -2)
    p = dst.mean(axis=-2) - (R @ src.mean(axis=-2)[..., None])[..., 0]
    return R, p


def kabsch_common_source(
    X0: np.ndarray, Xt: np.ndarray, w: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted Kabsch of one source set X0 (M, 3) onto every frame Xt (F, M, 3), weights (F, M).

    Same result as ``kabsch(broadcast(X0), Xt, w)``, with the sums written as matrix
    products on the shared source: H_f = X0^T diag(w_f) Y_f - c_s c_d^T.
    """
    wsum = w.sum(axis=1, keepdims=True)
    wn = w / np.where(wsum > 0, wsum, 1.0)  # (F, M)
    c_s = wn @ X0  # (F, 3)
    wY = wn[:, :, None] * Xt  # (F, M, 3)
    c_d = wY.sum(axis=1)
    H = X0.T @ wY - c_s[:, :, None] * c_d[:, None, :]  # (F, 3, 3)
    R = rotation_from_covariance(H)
    p = c_d - (R @ c_s[:, :, None])[:, :, 0]
    empty = wsum[:, 0] <= 0
    R[empty] = np.eye(3)
    p[empty] = 0.0
    return R, p
