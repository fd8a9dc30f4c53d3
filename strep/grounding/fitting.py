"""Robust plane and line fits on noisy depth clouds (RANSAC + least-squares refit).

Pure numpy, seeded, so grounding is deterministic. Used for the table plane, the
plane / point_normal targets, grasp-anchor normals (paper Sec. III.C) and the axis
line. Points are (N, 3) world coordinates in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlaneFit:
    """Plane ``n . (x - point) = 0``; ``inliers`` (N,) bool over the fitted points; ``rms_m``."""

    point: np.ndarray
    normal: np.ndarray
    inliers: np.ndarray
    rms_m: float


@dataclass(frozen=True)
class LineFit:
    """Line ``point + s * direction``; ``inliers`` (N,) bool; ``rms_m`` orthogonal residual."""

    point: np.ndarray
    direction: np.ndarray
    inliers: np.ndarray
    rms_m: float


def plane_lstsq(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total-least-squares plane (centroid, unit normal) through (N >= 3, 3) points."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[2]


def fit_plane_ransac(
    points: np.ndarray,
    *,
    threshold: float,
    iterations: int = 300,
    seed: int = 0,
    up: np.ndarray | None = None,
    max_tilt_deg: float | None = None,
    eval_cap: int = 4000,
) -> PlaneFit:
    """RANSAC plane (3-point hypotheses), then two least-squares refits on the inliers.

    ``up`` + ``max_tilt_deg`` restrict hypotheses to planes whose normal is within the
    tilt of ``up`` (e.g. the table: world z). Hypotheses are scored on at most
    ``eval_cap`` points. Raises ValueError when fewer than 3 points or no hypothesis.
    """
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n < 3:
        raise ValueError("need at least 3 points for a plane")
    rng = np.random.default_rng(seed)
    ev = pts if n <= eval_cap else pts[rng.choice(n, eval_cap, replace=False)]
    idx = rng.integers(0, n, size=(iterations, 3))
    a, b, c = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals[ok] /= norms[ok, None]
    if up is not None and max_tilt_deg is not None:
        ok &= np.abs(normals @ np.asarray(up, float)) >= np.cos(np.radians(max_tilt_deg))
    if not np.any(ok):
        raise ValueError("no plane hypothesis satisfies the constraints")
    normals, a = normals[ok], a[ok]
    dist = _plane_dist(ev, a, normals)
    best = int(np.argmax((dist < threshold).sum(axis=0)))
    point, normal = a[best], normals[best]
    inliers = np.abs((pts - point) @ normal) < threshold
    for _ in range(2):
        if inliers.sum() < 3:
            break
        point, normal = plane_lstsq(pts[inliers])
        inliers = np.abs((pts - point) @ normal) < threshold
    res = (pts[inliers] - point) @ normal
    rms = float(np.sqrt(np.mean(res**2))) if res.size else float("inf")
    return PlaneFit(point=point, normal=normal, inliers=inliers, rms_m=rms)


def _plane_dist(ev: np.ndarray, a: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """|n_j . (x_i - a_j)| as (len(ev), len(a))."""
    return np.abs(ev @ normals.T - np.sum(a * normals, axis=1)[None, :])


def fit_line_ransac(
    points: np.ndarray, *, threshold: float, iterations: int = 200, seed: int = 0
) -> LineFit:
    """RANSAC line (2-point hypotheses) + PCA refit on the inliers; 2 points give their line.

    ``points`` (N, 3) in any one frame (world, metres, in grounding); ``threshold`` is the
    inlier distance to the line in the same unit. The fit's point, unit direction and
    ``rms_m`` are in that frame and unit.
    """
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n < 2:
        raise ValueError("need at least 2 points for a line")
    inliers = np.ones(n, dtype=bool)
    if n > 2:
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, n, size=(iterations, 2))
        d = pts[idx[:, 1]] - pts[idx[:, 0]]
        norms = np.linalg.norm(d, axis=1)
        ok = norms > 1e-9
        d, a = d[ok] / norms[ok, None], pts[idx[ok, 0]]
        if len(d):
            rel = pts[:, None, :] - a[None, :, :]  # (N, I, 3)
            along = np.einsum("nij,ij->ni", rel, d)
            perp = np.linalg.norm(rel - along[..., None] * d[None], axis=2)
            best = int(np.argmax((perp < threshold).sum(axis=0)))
            inliers = _line_dist(pts, a[best], d[best]) < threshold
            if inliers.sum() < 2:
                inliers = np.ones(n, dtype=bool)
    point, direction = _line_lstsq(pts[inliers])
    rms = float(np.sqrt(np.mean(_line_dist(pts[inliers], point, direction) ** 2)))
    return LineFit(point=point, direction=direction, inliers=inliers, rms_m=rms)


def _line_lstsq(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    return c, vt[0]


def _line_dist(points: np.ndarray, point: np.ndarray, direction: np.ndarray) -> np.ndarray:
    rel = points - point
    return np.linalg.norm(rel - np.outer(rel @ direction, direction), axis=1)


def robust_noise_m(residuals: np.ndarray) -> float:
    """Standard deviation estimate from residuals (N,): 1.4826 * median absolute deviation.

    The result is in the residuals' unit (metres for the point-to-plane and point-to-line
    distances of grounding); 0 for no residuals.
    """
    r = np.asarray(residuals, dtype=float)
    if r.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(r - np.median(r))))
