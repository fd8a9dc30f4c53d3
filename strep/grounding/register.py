"""Source -> deployment rigid registration of one object (paper Sec. III.C).

Segment the object in both scenes, match pixels between the two images (matcher
seam), lift the matches to 3D world points with each scene's object-only depth,
estimate the rigid transform by RANSAC over 3-point Kabsch hypotheses, refit Kabsch on
the inliers, and refine jointly with point-to-plane ICP on the two segmented clouds
(:func:`joint_refine`; plain open3d ICP, ``refine="icp"``, slides along symmetries).
Too few matches or inliers fall back to :func:`geometric_registration` (shape +
colour, rotation about the table normal), or raise GroundingError naming the object.
``T_dep_src`` maps source-world points to deployment-world points:
``x_dep = T_dep_src @ x_src``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from strep.geometry.kabsch import kabsch as _kabsch
from strep.geometry.se3 import make_pose
from strep.grounding.errors import GroundingError
from strep.grounding.lift import mask_points, pixel_depths
from strep.grounding.match import DEFAULT_MATCHER, Matcher, get_matcher
from strep.grounding.memo import digest
from strep.grounding.segment import DEFAULT_SEGMENTER, Segmenter, segment_object
from strep.grounding.table import table_plane
from strep.interrupts import interrupts_deferred
from strep.scene import Scene

#: Minimum 2D correspondences and 3D RANSAC inliers for a registration.
MIN_MATCHES = 8
MIN_INLIERS = 6


@dataclass(frozen=True)
class Registration:
    """``T_dep_src`` (4, 4); ``n_matches`` lifted 2D matches; ``n_inliers``; ``rmse_m``.

    ``rmse_m`` is the RMS 3D distance of the inlier correspondences under the final
    ``T_dep_src``; ``icp_fitness`` the overlap fraction of the surface refinement (0
    when it was not used); ``method`` "features" (matches + RANSAC) or "geometric"
    (the shape + colour fallback for weakly textured objects); ``n_second_body`` the
    inliers of the loose fit that moved as another rigid body and were dropped.
    """

    T_dep_src: np.ndarray
    n_matches: int
    n_inliers: int
    rmse_m: float
    icp_fitness: float = 0.0
    icp_used: bool = False
    method: Literal["features", "geometric"] = "features"
    #: Matches set aside as a second rigid motion (:func:`split_two_bodies`), 0 if none.
    n_second_body: int = 0


def kabsch(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Batched least-squares rigid transform with ``Q ~ R P + t`` (metres, any common frame).

    ``P``, ``Q``: (..., N, 3) corresponding points. Returns (..., 4, 4) proper rigid
    transforms (:func:`strep.geometry.kabsch.kabsch` with equal weights).
    """
    R, t = _kabsch(P, Q)
    return make_pose(R, t)


def ransac_rigid(
    P: np.ndarray,
    Q: np.ndarray,
    *,
    threshold: float = 0.01,
    iterations: int = 1000,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """RANSAC rigid fit ``Q ~ T P``: (T (4, 4), inlier mask (N,)); Kabsch refit on inliers."""
    n = len(P)
    rng = np.random.default_rng(seed)
    idx = np.stack([rng.choice(n, 3, replace=False) for _ in range(iterations)])
    Ts = kabsch(P[idx], Q[idx])
    res = _hypothesis_residuals(Ts, P, Q)
    score = (res < threshold).sum(axis=1)
    best = int(np.argmax(score))
    inl = res[best] < threshold
    T = Ts[best]
    thr = threshold
    for _ in range(4):
        if inl.sum() < 3:
            break
        T = kabsch(P[inl], Q[inl])
        res = np.linalg.norm(P @ T[:3, :3].T + T[:3, 3] - Q, axis=1)
        # tighten to the measured residual scale (3 x RMS of the inliers), never below 4 mm
        thr = float(np.clip(3.0 * np.sqrt(np.mean(res[inl] ** 2)), 0.004, threshold))
        inl = res < thr
    return T, inl


def _hypothesis_residuals(Ts: np.ndarray, P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``|T_k p_n - q_n|`` (K, N) [m] of K hypotheses ``Ts`` (K, 4, 4) on the pairs ``P``,
    ``Q`` (N, 3), one coordinate at a time on (K, N) planes (an einsum over (K, N, 3) is
    ~10x slower; the two round differently in the last bit, below any threshold's
    resolution)."""
    R, t = Ts[:, :3, :3], Ts[:, :3, 3]
    sq = np.zeros((len(Ts), len(P)))
    for i in range(3):
        x = R[:, i, 0, None] * P[:, 0] + R[:, i, 1, None] * P[:, 1]
        x += R[:, i, 2, None] * P[:, 2]
        x += t[:, i, None] - Q[:, i]
        sq += x * x
    return np.sqrt(sq)


def register_object(
    src_scene: Scene,
    src_box: Sequence[int],
    dep_scene: Scene,
    dep_box: Sequence[int],
    *,
    src_point: Sequence[int] | None = None,
    dep_point: Sequence[int] | None = None,
    label: str = "object",
    segmenter: str | Segmenter = DEFAULT_SEGMENTER,
    matcher: str | Matcher = DEFAULT_MATCHER,
) -> Registration:
    """Register the object in ``src_box`` of the source scene to ``dep_box`` of the deployment."""
    src_mask = segment_object(
        src_scene, src_box, point=src_point, segmenter=segmenter, cue=f"source {label} box"
    )
    dep_mask = segment_object(
        dep_scene, dep_box, point=dep_point, segmenter=segmenter, cue=f"deployment {label} box"
    )
    return register_masks(src_scene, src_mask, dep_scene, dep_mask, label=label, matcher=matcher)


def register_masks(
    src_scene: Scene,
    src_mask: np.ndarray,
    dep_scene: Scene,
    dep_mask: np.ndarray,
    *,
    label: str = "object",
    matcher: str | Matcher = DEFAULT_MATCHER,
    threshold_m: float = 0.01,
    refine: Literal["joint", "icp", "none"] = "joint",
    fallback: bool = True,
) -> Registration:
    """Registration of two already segmented object masks (see :func:`register_object`).

    With ``fallback`` (default), too few correspondences or inliers (a small or weakly
    textured object) fall back to :func:`geometric_registration`; the error is raised
    only when that fails too.
    """
    m = get_matcher(matcher) if isinstance(matcher, str) else matcher
    uv0, uv1 = m(src_scene.rgb, src_mask, dep_scene.rgb, dep_mask)
    P, Q = _lift_matches(src_scene, uv0, dep_scene, uv1, src_mask, dep_mask)
    cue = f"registration of {label!r}"
    try:
        T, inl = _feature_fit(P, Q, n_2d=len(uv0), threshold_m=threshold_m, cue=cue)
    except GroundingError as exc:
        if not fallback:
            raise
        return geometric_registration(
            src_scene, src_mask, dep_scene, dep_mask, P, Q, cue=cue, why=str(exc)
        )
    n_loose = int(inl.sum())
    T, inl = split_two_bodies(P, Q, T, inl)
    n_inl = int(inl.sum())
    rmse = _rmse(T, P[inl], Q[inl])
    fitness, used = 0.0, False
    src_pts, dep_pts = mask_points(src_scene, src_mask), mask_points(dep_scene, dep_mask)
    if refine != "none" and len(src_pts) >= 50 and len(dep_pts) >= 50:
        if refine == "joint":
            noise = max(table_plane(src_scene).noise_m, table_plane(dep_scene).noise_m)
            T_icp, fitness = joint_refine(
                T,
                P[inl],
                Q[inl],
                src_pts,
                dep_pts,
                sigma_match=max(rmse, 0.002),
                sigma_surface=max(2 * noise, 0.002),
            )
        else:
            T_icp, fitness = _icp(src_pts, dep_pts, T)
        rmse_icp = _rmse(T_icp, P[inl], Q[inl])
        # keep ICP only where it agrees with the correspondences (partial views can drag it)
        if fitness > 0.3 and rmse_icp <= 1.1 * rmse + 0.0002:
            T, rmse, used = T_icp, rmse_icp, True
    return Registration(
        T_dep_src=T,
        n_matches=len(P),
        n_inliers=n_inl,
        rmse_m=rmse,
        icp_fitness=fitness,
        icp_used=used,
        n_second_body=n_loose - n_inl,
    )


#: Tight consensus threshold [m] of the two-body check (ransac_rigid's own floor).
SPLIT_THRESHOLD_M = 0.004
#: A second body: at least this share of the inliers, this share of it coherent, and
#: the one-motion fit this many times worse (RMS) than either body's own.
SPLIT_MIN_SHARE = 0.2
SPLIT_COHERENCE = 0.7
SPLIT_RMSE_RATIO = 2.0


def split_two_bodies(
    P: np.ndarray, Q: np.ndarray, T: np.ndarray, inl: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(T, inliers) of the larger of two rigid motions when the inlier matches move as two.

    ``P``, ``Q`` (N, 3) matched world points [m] (source, deployment), ``T`` the loose
    fit ``Q ~ T P`` with inlier mask ``inl`` (N,). A mask that spills over a neighbouring
    part (a drawer's box taking in the cabinet frame around it) gives matches of two
    rigid motions; when they differ by less than the loose RANSAC threshold (10 mm)
    both are inliers and their Kabsch fit is a compromise that tilts (generalization
    trial #14: 89 drawer and 54 cabinet matches 13 mm apart along the slide, fitted
    with a 5.3 deg tilt neither body has). Test: a tight (4 mm) RANSAC over the inliers
    gives body A; the rest, if >= 20 % of the inliers and >= ``MIN_INLIERS``, is a
    second body when >= 70 % of it has its own tight consensus B and the loose fit's
    RMS is >= 2x that of A and of B. Then the larger of A and B is returned (the
    object's own matches outnumber those of the part its mask spilled onto);
    otherwise ``(T, inl)`` unchanged.
    """
    idx = np.flatnonzero(inl)
    Pl, Ql = P[idx], Q[idx]
    T_a, a = ransac_rigid(Pl, Ql, threshold=SPLIT_THRESHOLD_M)
    rest = np.flatnonzero(~a)
    if a.sum() < MIN_INLIERS or len(rest) < max(MIN_INLIERS, SPLIT_MIN_SHARE * len(idx)):
        return T, inl
    T_b, b = ransac_rigid(Pl[rest], Ql[rest], threshold=SPLIT_THRESHOLD_M)
    if b.sum() < SPLIT_COHERENCE * len(rest):
        return T, inl
    rms_a, rms_b = _rmse(T_a, Pl[a], Ql[a]), _rmse(T_b, Pl[rest[b]], Ql[rest[b]])
    if _rmse(T, Pl, Ql) < SPLIT_RMSE_RATIO * max(rms_a, rms_b):
        return T, inl
    keep, T_keep = (rest[b], T_b) if b.sum() > a.sum() else (np.flatnonzero(a), T_a)
    out = np.zeros_like(inl)
    out[idx[keep]] = True
    return T_keep, out


def _feature_fit(
    P: np.ndarray, Q: np.ndarray, *, n_2d: int, threshold_m: float, cue: str
) -> tuple[np.ndarray, np.ndarray]:
    if len(P) < MIN_MATCHES:
        raise GroundingError(
            cue,
            f"too few correspondences between the source and deployment images: "
            f"{len(P)} lifted matches (of {n_2d} 2D), need {MIN_MATCHES}",
        )
    T, inl = ransac_rigid(P, Q, threshold=threshold_m)
    n_inl = int(inl.sum())
    if n_inl < MIN_INLIERS:
        raise GroundingError(
            cue, f"too few rigid inliers: {n_inl} of {len(P)} correspondences, need {MIN_INLIERS}"
        )
    spread = np.linalg.svd(P[inl] - P[inl].mean(axis=0), compute_uv=False)
    if spread[1] / np.sqrt(n_inl) < 0.003:
        raise GroundingError(
            cue, "the inlier correspondences are (nearly) collinear; the rotation is not determined"
        )
    return T, inl


#: Yaw hypotheses of the geometric fallback [deg], and its acceptance overlap.
FALLBACK_YAW_STEP_DEG = 15.0
FALLBACK_MIN_FITNESS = 0.5
FALLBACK_MIN_COVERAGE = 0.3


def geometric_registration(
    src_scene: Scene,
    src_mask: np.ndarray,
    dep_scene: Scene,
    dep_mask: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    *,
    cue: str,
    why: str,
) -> Registration:
    """Shape + colour registration for objects with too few feature matches.

    Assumes what a table top gives: the object rests on the table in both scenes, so
    the motion is a rotation about the table normal (world z) plus a translation.
    Hypotheses: centroids aligned, yaw every 15 deg; each refined by coarse-to-fine
    point-to-point ICP and scored by overlap (source points within 6 mm of the deployment
    cloud). Among those within 90 % of the best overlap (the shape's symmetries): the
    one explaining >= 3 feature matches, else a clearly best colour agreement
    (chromaticity of paired points, 20 % below the median), else the one carrying the
    source's visible centroid closest to the deployment's. The chosen one is refined
    jointly with its matches. Raises :class:`GroundingError` (with ``why``, the feature
    failure) when its overlap stays below 0.5 (source) or 0.3 (deployment).
    ``P``, ``Q`` (N, 3): the lifted feature matches (world, metres) of both scenes.
    """
    from scipy.spatial import cKDTree

    S, Sc = _cloud_colours(src_scene, src_mask)
    D, Dc = _cloud_colours(dep_scene, dep_mask)
    if len(S) < 50 or len(D) < 50:
        raise GroundingError(cue, f"{why}; and too few depth points for shape registration")
    src, dep = _pcd(S, Sc, 0.004), _pcd(D, Dc, 0.004)
    hyps = _yaw_hypotheses(src, dep, P, Q)
    fitness, _, _, _, T, votes = _choose_hypothesis(hyps)
    # overlap both ways: a small object also "fits" on a face of a large one
    Sd, Dd = np.asarray(src.points), np.asarray(dep.points)
    back, _ = cKDTree(Sd @ T[:3, :3].T + T[:3, 3]).query(Dd, distance_upper_bound=0.006)
    coverage = float(np.isfinite(back).mean())
    if fitness < FALLBACK_MIN_FITNESS or coverage < FALLBACK_MIN_COVERAGE:
        raise GroundingError(
            cue,
            f"{why}; and shape registration found no good overlap (source {fitness:.2f}, "
            f"deployment {coverage:.2f}; need {FALLBACK_MIN_FITNESS} and {FALLBACK_MIN_COVERAGE})",
        )
    n_inl = int(votes.sum())
    if n_inl >= 3:
        noise = max(table_plane(src_scene).noise_m, table_plane(dep_scene).noise_m)
        T, fitness = joint_refine(
            T, P[votes], Q[votes], S, D, sigma_match=0.004, sigma_surface=max(2 * noise, 0.002)
        )
    rmse = _rmse(T, P[votes], Q[votes]) if n_inl else float("nan")
    return Registration(
        T_dep_src=T,
        n_matches=len(P),
        n_inliers=n_inl,
        rmse_m=rmse,
        icp_fitness=fitness,
        icp_used=True,
        method="geometric",
    )


#: One yaw hypothesis of the fallback: (overlap, colour distance, feature votes,
#: centroid shift [m], T_dep_src (4, 4), vote mask (N,)).
_Hypothesis = tuple[float, float, int, float, np.ndarray, np.ndarray]


def _yaw_hypotheses(src, dep, P: np.ndarray, Q: np.ndarray) -> list[_Hypothesis]:
    """Every 15 deg yaw about world z, centroids aligned, refined by point-to-point ICP.

    ``src``, ``dep``: the voxelled open3d clouds (world frame, with colours); ``dep``
    gets its normals here. Each hypothesis is scored by its overlap (source points
    within 6 mm of the deployment cloud), the chromaticity distance of those pairs,
    the feature matches it explains within 15 mm, and the shift of the source's
    visible centroid from the deployment's.
    """
    from scipy.spatial import cKDTree

    from strep._open3d import o3d

    dep.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.015, max_nn=30))
    Sd, Sdc = np.asarray(src.points), _chroma(np.asarray(src.colors))
    Dd, Ddc = np.asarray(dep.points), _chroma(np.asarray(dep.colors))
    tree = cKDTree(Dd)
    cs, cd = Sd.mean(axis=0), Dd.mean(axis=0)
    reg = o3d.pipelines.registration
    hyps: list[_Hypothesis] = []
    for yaw in np.arange(0.0, 360.0, FALLBACK_YAW_STEP_DEG):
        T0 = np.eye(4)
        c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
        T0[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        T0[:3, 3] = cd - T0[:3, :3] @ cs
        T = T0
        for dmax in (0.03, 0.015, 0.008):  # point-to-point: point-to-plane diverges on slabs
            res = reg.registration_icp(
                src,
                dep,
                dmax,
                T,
                reg.TransformationEstimationPointToPoint(),
                reg.ICPConvergenceCriteria(max_iteration=30),
            )
            T = np.asarray(res.transformation, dtype=float)
        dist, j = tree.query(Sd @ T[:3, :3].T + T[:3, 3], distance_upper_bound=0.006)
        ok = np.isfinite(dist)
        colour = float(np.abs(Sdc[ok] - Ddc[j[ok]]).sum(axis=1).mean()) if ok.any() else 1.0
        votes = (
            np.linalg.norm(P @ T[:3, :3].T + T[:3, 3] - Q, axis=1) < 0.015
            if len(P)
            else np.zeros(0, bool)
        )
        shift = float(np.linalg.norm(T[:3, :3] @ cs + T[:3, 3] - cd))
        hyps.append((float(ok.mean()), colour, int(votes.sum()), shift, T, votes))
    return hyps


def _choose_hypothesis(hyps: list[_Hypothesis]) -> _Hypothesis:
    """Among the hypotheses within 90 % of the best overlap, the one texture picks.

    Hypotheses that fit the shape about equally well are its symmetries; texture (a
    few matches, then colour) picks among them; when neither does, the one carrying
    the source's visible centroid onto the deployment's: the spin a symmetric shape
    does not show is then chosen so that the object frame lands where it is seen.
    """
    top = max(h[0] for h in hyps)
    tied = [h for h in hyps if h[0] >= 0.9 * top]
    if max(h[2] for h in tied) >= 3:
        return max(tied, key=lambda h: (h[2], h[0]))
    colours = np.array([h[1] for h in tied])
    clear = colours.min() < 0.8 * np.median(colours)
    return tied[int(np.argmin(colours))] if clear else min(tied, key=lambda h: h[3])


def _cloud_colours(scene: Scene, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    valid = np.asarray(mask, bool) & (scene.depth > 0)
    return mask_points(scene, mask), scene.rgb[valid].astype(float) / 255.0


def _pcd(points: np.ndarray, colours: np.ndarray, voxel: float):
    from strep._open3d import o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.colors = o3d.utility.Vector3dVector(colours)
    return pcd.voxel_down_sample(voxel)


def _chroma(colours: np.ndarray) -> np.ndarray:
    """Colour without brightness (shading differs between scenes): rgb / (r + g + b)."""
    return colours / np.maximum(colours.sum(axis=1, keepdims=True), 1e-6)


def _lift_matches(
    src: Scene,
    uv0: np.ndarray,
    dep: Scene,
    uv1: np.ndarray,
    src_mask: np.ndarray | None = None,
    dep_mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World points (M, 3), (M, 3) of the matched pixel pairs (N, 2) whose pixels both have
    a depth reading; depth from the object's own readings only (:func:`pixel_depths`)."""
    uv0 = np.asarray(uv0, dtype=float).reshape(-1, 2)
    uv1 = np.asarray(uv1, dtype=float).reshape(-1, 2)
    za = pixel_depths(src, uv0, radius_px=2, mask=src_mask)
    zb = pixel_depths(dep, uv1, radius_px=2, mask=dep_mask)
    ok = ~(np.isnan(za) | np.isnan(zb))
    return _pixels_to_world(src, uv0[ok], za[ok]), _pixels_to_world(dep, uv1[ok], zb[ok])


def _pixels_to_world(scene: Scene, uv: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``camera.pixels_to_world`` of each pixel (N, 2) at its depth (N,) [m] -> (N, 3),
    row by row: a stack of (1, 3) @ (3, 3) products, bit for bit the single-pixel call's
    (one (N, 3) @ (3, 3) product goes through BLAS and rounds differently)."""
    cam = scene.camera
    pc = cam.pixels_to_camera(uv, z)
    T = cam.T_wc
    return (pc[:, None, :] @ T[:3, :3].T)[:, 0] + T[:3, 3]


def _rmse(T: np.ndarray, P: np.ndarray, Q: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((P @ T[:3, :3].T + T[:3, 3] - Q) ** 2, axis=1))))


def joint_refine(
    T0: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    src_pts: np.ndarray,
    dep_pts: np.ndarray,
    *,
    sigma_match: float,
    sigma_surface: float,
    max_dist: float = 0.006,
    iterations: int = 15,
) -> tuple[np.ndarray, float]:
    """Gauss-Newton on correspondences + point-to-plane ICP together: (T, ICP overlap fraction).

    Minimises ``sum ||T p_i - q_i||^2 / sigma_match^2 + sum (n_j . (T s_j - d_j))^2 /
    sigma_surface^2`` over the nearest deployment points ``d_j`` (within ``max_dist``,
    normals from open3d). The dense surface term fixes the directions the clouds
    constrain (e.g. the tilt of a cylinder); the matches fix the rest (its spin), so a
    symmetric object cannot slide along its symmetry as in plain ICP.
    """
    from scipy.spatial import cKDTree

    S, D = voxel_down_sample(src_pts, REFINE_VOXEL_M), voxel_down_sample(dep_pts, REFINE_VOXEL_M)
    N = refine_normals(D)
    tree = cKDTree(D)
    T = T0.copy()
    fitness = 0.0
    for _ in range(iterations):
        R, t = T[:3, :3], T[:3, 3]
        s = S @ R.T + t
        with interrupts_deferred():  # threads (same result): Ctrl-C after they are joined
            dist, j = tree.query(s, distance_upper_bound=max_dist, workers=-1)
        ok = np.isfinite(dist)
        fitness = float(ok.mean())
        s, d, n = s[ok], D[j[ok]], N[j[ok]]
        # point-to-plane rows: n . (dw x s + dt) = -n . (s - d)
        A_s = np.hstack([np.cross(s, n), n]) / sigma_surface
        b_s = -np.sum(n * (s - d), axis=1) / sigma_surface
        p = P @ R.T + t
        # point-to-point rows: [-[p]x, I] [dw; dt] = q - p
        A_p = np.zeros((3 * len(p), 6))
        skew = np.zeros((len(p), 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
        skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
        A_p[:, :3] = -skew.reshape(-1, 3)
        A_p[:, 3:] = np.tile(np.eye(3), (len(p), 1))
        A = np.vstack([A_s, A_p / sigma_match])
        b = np.concatenate([b_s, (Q - p).reshape(-1) / sigma_match])
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        dT = np.eye(4)
        dT[:3, :3] = _rotvec_matrix(x[:3])
        dT[:3, 3] = x[3:]
        T = dT @ T
        if np.linalg.norm(x[:3]) < 1e-5 and np.linalg.norm(x[3:]) < 1e-6:
            break
    return T, fitness


#: The joint refinement's voxel (m) and its deployment normals' neighbourhood (m, points).
REFINE_VOXEL_M = 0.003
NORMAL_RADIUS_M = 0.015
NORMAL_MAX_NN = 30


def _normals_key(D: np.ndarray) -> str:
    return digest("refine normals", D, NORMAL_RADIUS_M, NORMAL_MAX_NN)


def refine_normals(D: np.ndarray) -> np.ndarray:
    """The joint refinement's normals (N, 3) of the downsampled deployment cloud ``D``:
    :func:`estimate_normals`, or the same values computed ahead by a compile's
    prefetch child (:mod:`strep.grounding.prefetch`) when they have arrived."""
    from strep.grounding import prefetch

    got = prefetch.take(_normals_key(D))
    if got is not prefetch.MISSING:
        return np.asarray(got)
    return estimate_normals(D, radius=NORMAL_RADIUS_M, max_nn=NORMAL_MAX_NN)


def refine_normals_job(dep_scene: Scene, dep_mask: np.ndarray) -> tuple[str, np.ndarray]:
    """(key, normals) as :func:`joint_refine` of :func:`register_masks` computes them
    for the deployment segment ``dep_mask`` (the prefetch child's job)."""
    D = voxel_down_sample(mask_points(dep_scene, dep_mask), REFINE_VOXEL_M)
    return _normals_key(D), estimate_normals(D, radius=NORMAL_RADIUS_M, max_nn=NORMAL_MAX_NN)


def voxel_down_sample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Centroids (M, 3) of the points (N, 3) in each occupied voxel of edge ``voxel`` [m].

    open3d's ``PointCloud.voxel_down_sample`` in numpy (the same voxel grid: origin half a
    voxel below the cloud's minimum), without importing open3d (~0.9 s CPU) on the
    adapt path; voxels in lexicographic order of their grid index.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) == 0:
        return pts.reshape(0, 3)
    origin = pts.min(axis=0) - 0.5 * voxel
    idx = np.floor((pts - origin) / voxel).astype(np.int64)
    # one int64 per voxel, ordered as its (x, y, z) grid index (all indices >= 0)
    span = idx.max(axis=0) + 1
    flat = (idx[:, 0] * span[1] + idx[:, 1]) * span[2] + idx[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    # bincount adds in point order, as np.add.at does: the same sums bit for bit
    sums = np.stack(
        [np.bincount(inverse, weights=pts[:, i], minlength=counts.size) for i in range(3)], axis=1
    )
    return sums / counts[:, None]


def estimate_normals(points: np.ndarray, *, radius: float, max_nn: int) -> np.ndarray:
    """Unit normals (N, 3), unoriented: the least-variance direction of each point's
    neighbourhood (its ``max_nn`` nearest points within ``radius``, itself included).

    open3d's ``estimate_normals(KDTreeSearchParamHybrid(radius, max_nn))`` in numpy /
    scipy: (0, 0, 1) where fewer than 3 points are in reach. The sign is arbitrary (the
    point-to-plane residuals use n n^T).
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n == 0:
        return pts.reshape(0, 3)
    k = min(max_nn, n)
    with interrupts_deferred():  # threads: Ctrl-C after they are joined
        dist, j = cKDTree(pts).query(pts, k=k, distance_upper_bound=radius, workers=-1)
    dist, j = dist.reshape(n, k), j.reshape(n, k)
    ok = np.isfinite(dist)
    cnt = ok.sum(axis=1)
    nb = pts[np.where(ok, j, 0)] * ok[..., None]
    mean = nb.sum(axis=1) / np.maximum(cnt, 1)[:, None]
    d = (nb - mean[:, None, :]) * ok[..., None]
    cov = np.einsum("nki,nkj->nij", d, d) / np.maximum(cnt, 1)[:, None, None]
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    normals[cnt < 3] = (0.0, 0.0, 1.0)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def _rotvec_matrix(w: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


def _icp(src_pts: np.ndarray, dep_pts: np.ndarray, T0: np.ndarray) -> tuple[np.ndarray, float]:
    """Point-to-plane ICP of the source cloud onto the deployment cloud from ``T0``."""
    from strep._open3d import o3d

    if len(src_pts) < 50 or len(dep_pts) < 50:
        return T0, 0.0
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src_pts)).voxel_down_sample(0.003)
    dep = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dep_pts)).voxel_down_sample(0.003)
    dep.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.015, max_nn=30))
    reg = o3d.pipelines.registration
    result = reg.registration_icp(
        src,
        dep,
        0.008,
        T0,
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(max_iteration=30),
    )
    return np.asarray(result.transformation, dtype=float), float(result.fitness)
