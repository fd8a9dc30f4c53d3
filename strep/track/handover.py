"""Hand the object's tracks over to surfaces that appear later (metric depth only).

A face that turns away from the camera takes its tracks with it: a microwave door opening
by 95 deg shows its front face (every frame-0 track) edge-on after about 45 deg and then
its inner face, which frame 0 never saw. No track seeded at frame 0 can follow that.

While enough object tracks are visible, their lifted 3D points give the object's rigid
motion A_t (frame-0 camera points -> frame-t camera points; RANSAC + Kabsch,
``strep.motion.register``). When fewer than ``trigger_fraction`` of the frame-0 object
tracks remain visible at frame t and the object has turned by at least
``min_turn_deg`` since frame 0 (a face turns away only then; tracks lost to the hand or
to blur are re-acquisition's job, and a hand-over there costs accuracy), new tracks
are seeded at t on the pixels whose depth point, mapped back by A_t^-1, lies inside the
object's slab: the frame-0 tracks' 3D
footprint (their convex hull in the plane of their two principal directions, plus
``hull_margin_m``) extruded from ``slab_out_m`` in front of that plane to ``slab_in_m``
behind it (a door's thickness, the edge and the inner face; a hand in front of the
object is outside). They are tracked forward from t by the same LK tracker and lifted
through depth; each gets its frame-0 point X_0 = A_t^-1 Y_t. In ``flow.npz`` their
frame-0 entry holds that point and is flagged visible (the recovery needs a frame-0
point for every object track): for these tracks "visible at frame 0" means "frame-0
position inferred through the rigid chain", not "seen". Frames between 0 and t hold
A_f X_0, invisible. The chain is only as good as A_t: its error enters every
handed-over track, and a non-metric depth (a scale or shift off) bends it, so the
hand-over runs only on metric depth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from strep.errors import StrepInputError
from strep.motion.flow import Flow
from strep.scene import Camera
from strep.track.base import Tracks2D
from strep.track.io import DepthSequence


@dataclass(frozen=True)
class HandoverSettings:
    """Options of :func:`hand_over` (metres unless noted)."""

    trigger_fraction: float = 0.6
    min_turn_deg: float = 25.0  # faces turn away only once the object has turned
    every_frames: int = 1
    min_tracks: int = 20  # frame-0 object tracks to start from; new tracks per round
    #: visible object tracks the chain's motion A_t is estimated from (RANSAC + Kabsch,
    #: 1 cm inliers): a door turning 5 deg per frame leaves 10-19 tracks for a few
    #: frames between its front face going edge-on and its inner face showing
    min_motion_tracks: int = 8
    max_rounds: int = 12
    slab_out_m: float = 0.01
    slab_in_m: float = 0.06
    hull_margin_m: float = 0.01
    seed_erode_px: int = 3
    inlier_m: float = 0.01


@dataclass(frozen=True)
class _Reg:
    n_hypotheses: int = 128
    n_score_points: int = 192
    inlier_threshold_m: float = 0.01
    refine_iterations: int = 3


def _rigid(
    X0: np.ndarray, Y: np.ndarray, ok: np.ndarray, inlier_m: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Rigid motion (R, p) with Y ~ R X0 + p over the rows ``ok``; None with too few."""
    from strep.motion.register import register_frames

    if ok.sum() < 3:
        return None
    rng = np.random.default_rng(0)
    R, p, inl, _ = register_frames(
        X0.astype(float), Y[None].astype(float), ok[None], _Reg(inlier_threshold_m=inlier_m), rng
    )
    if inl[0].sum() < 3:
        return None
    return R[0], p[0]


class _Slab:
    """The object's frame-0 footprint extruded along its normal (camera frame, metres)."""

    def __init__(self, X0: np.ndarray, s: HandoverSettings) -> None:
        import cv2

        self.c = X0.mean(axis=0)
        _, _, Vt = np.linalg.svd(X0 - self.c, full_matrices=False)
        self.e = Vt[:2]
        n = Vt[2]
        self.n = n if float(n @ -self.c) > 0 else -n  # towards the camera: "out"
        ab = (X0 - self.c) @ self.e.T
        hull = cv2.convexHull(ab.astype(np.float32)).reshape(-1, 2).astype(float)
        self.hull = hull if len(hull) >= 3 else ab[:3]
        self.s = s

    def contains(self, X: np.ndarray) -> np.ndarray:
        """(K,) whether frame-0-frame points ``X`` (K, 3) lie in the slab."""
        d = X - self.c
        h = d @ self.n
        ab = d @ self.e.T
        ok = (h <= self.s.slab_out_m) & (h >= -self.s.slab_in_m)
        v = self.hull
        e0, e1 = v[1] - v[0], v[2] - v[1]
        sign = np.sign(e0[0] * e1[1] - e0[1] * e1[0])  # the hull's orientation
        for i in range(len(v)):
            a, b = v[i], v[(i + 1) % len(v)]
            edge = b - a
            cross = edge[0] * (ab[:, 1] - a[1]) - edge[1] * (ab[:, 0] - a[0])
            ok &= sign * cross / max(float(np.linalg.norm(edge)), 1e-9) >= -self.s.hull_margin_m
        return ok


def _offset(depth: DepthSequence, t0: int) -> Callable[[int], np.ndarray]:
    return lambda i: depth.frame(t0 + i)


def _turn_deg(R: np.ndarray) -> float:
    """Rotation angle of R (3, 3) [deg]."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _seed_region(
    D: np.ndarray,
    camera: Camera,
    slab: _Slab,
    R: np.ndarray,
    p: np.ndarray,
    uv_tracked: np.ndarray,
) -> np.ndarray:
    """(H, W) uint8 region where new tracks are seeded at frame t: pixels of the depth
    ``D`` (H, W) [m] whose point, mapped back to frame 0 by A_t^-1 (A_t = (R, p), camera
    frame), lies in the ``slab``; holes closed, and ``uv_tracked`` (K, 2), the pixels of
    the object tracks still visible, cut out."""
    import cv2

    vv, uu = np.nonzero(D > 0)
    Y = camera.pixels_to_camera(np.c_[uu, vv].astype(float), D[vv, uu].astype(float))
    inside = slab.contains((Y - p) @ R)  # A_t^-1 Y = R^T (Y - p)
    region: np.ndarray = np.zeros(D.shape, np.uint8)
    region[vv[inside], uu[inside]] = 1
    # close the depth's holes; the sub-tracker erodes by its seed margin itself
    region = cv2.morphologyEx(region, cv2.MORPH_CLOSE, np.ones((7, 7), np.uint8))
    for u, v in np.rint(uv_tracked).astype(int):
        cv2.circle(region, (int(u), int(v)), 3, 0, -1)
    return region


def _chained_tracks(
    X0: np.ndarray,
    motions: list[tuple[np.ndarray, np.ndarray] | None],
    f_sub: Flow,
    good: np.ndarray,
    t: int,
    T: int,
    K: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(uv (T, k, 2), points (T, k, 3), visible (T, k)) of the ``good`` new tracks seeded
    at frame ``t`` of ``T``: before t their frame-0 points ``X0`` (k, 3) moved by each
    frame's motion (frame 0's where a frame has none), flagged visible at frame 0 only;
    from t on the sub-tracker's ``f_sub`` (camera frame, intrinsics ``K``)."""
    k_new = int(good.sum())
    new_uv = np.zeros((T, k_new, 2), np.float32)
    new_pts = np.zeros((T, k_new, 3), np.float32)
    new_vis = np.zeros((T, k_new), bool)
    for f in range(t):
        mf = motions[f] if motions[f] is not None else motions[0]
        assert mf is not None
        P = X0 @ mf[0].T + mf[1]
        new_pts[f] = P
        q = P @ K.T
        new_uv[f] = q[:, :2] / np.maximum(q[:, 2:3], 1e-9)
    new_vis[0] = True
    new_uv[t:], new_pts[t:] = f_sub.uv[:, good], f_sub.points[:, good]
    new_vis[t:] = f_sub.visible[:, good]
    return new_uv, new_pts, new_vis


def _handover_at(
    t: int,
    T: int,
    frames: np.ndarray,
    depth: DepthSequence,
    camera: Camera,
    sub_tracker: Callable[..., Tracks2D],
    slab: _Slab,
    motion: tuple[np.ndarray, np.ndarray],
    uv_tracked: np.ndarray,
    fps: float,
    s: HandoverSettings,
) -> tuple[np.ndarray, Flow, np.ndarray] | None:
    """New object tracks seeded at frame ``t`` (of ``T``) in the slab and tracked forward:
    (their frame-0 points X0 (k, 3), their lifted flow from t, which of its tracks are
    kept), or None when the region or the tracks that stay in the slab are too few."""
    from strep.track.lift import lift_tracks

    R, p = motion
    region = _seed_region(depth.frame(t), camera, slab, R, p, uv_tracked)
    if int(region.sum()) < 20:
        return None
    try:
        sub = sub_tracker(frames[t:], region.astype(bool))
    except StrepInputError:  # too few features in the region: no hand-over here
        return None
    keep = sub.on_object
    seq = DepthSequence(n_frames=T - t, load=_offset(depth, t), metric=True, origin="")
    f_sub = lift_tracks(sub.uv[:, keep], sub.visible[:, keep], seq, camera, fps)
    Yt = f_sub.points[0].astype(float)
    X0 = (Yt - p) @ R
    good = f_sub.visible[0] & slab.contains(X0)
    if good.sum() < s.min_tracks:
        return None
    return X0[good], f_sub, good


def hand_over(
    frames: np.ndarray,
    tracks: Tracks2D,
    flow: Flow,
    depth: DepthSequence,
    camera: Camera,
    *,
    tracker: object,
    settings: HandoverSettings | None = None,
) -> tuple[Flow, Tracks2D]:
    """Add handed-over object tracks to ``flow`` / ``tracks`` (see the module docstring).

    ``tracker``: the LK tracker (an ``LKTracker``) used for the new tracks. Returns the
    inputs unchanged when the depth is not metric or no frame needs a hand-over.
    """
    from strep.track.lk import LKTracker

    s = settings if settings is not None else HandoverSettings()
    if not flow.metric or not isinstance(tracker, LKTracker):
        return flow, tracks
    T = flow.n_frames
    obj0 = tracks.on_object & flow.visible[0]
    n0 = int(obj0.sum())
    if n0 < s.min_tracks:
        return flow, tracks
    slab = _Slab(flow.points[0, obj0].astype(float), s)
    sub_tracker = LKTracker(
        replace(tracker.settings, background_step_px=10**6, mask_erode_px=s.seed_erode_px)
    )
    uv, pts, vis = flow.uv.copy(), flow.points.copy(), flow.visible.copy()
    on = tracks.on_object.copy()
    motions: list[tuple[np.ndarray, np.ndarray] | None] = [(np.eye(3), np.zeros(3))]
    last, rounds, added = -(10**6), 0, 0
    for t in range(1, T):
        sel = on & vis[t]
        m = _rigid(pts[0, on], pts[t, on], vis[t, on], s.inlier_m) if sel.sum() >= 3 else None
        motions.append(m)
        if (
            m is None
            or sel.sum() >= s.trigger_fraction * n0
            or sel.sum() < s.min_motion_tracks
            or t - last < s.every_frames
            or rounds >= s.max_rounds
            or t >= T - 2
        ):
            continue
        if _turn_deg(m[0]) < s.min_turn_deg:  # tracks lost to occlusion or blur:
            continue  # re-acquisition's job
        new = _handover_at(
            t, T, frames, depth, camera, sub_tracker, slab, m, uv[t, sel], flow.fps, s
        )
        if new is None:
            continue
        X0, f_sub, good = new
        new_uv, new_pts, new_vis = _chained_tracks(X0, motions, f_sub, good, t, T, camera.K)
        uv = np.concatenate([uv, new_uv], axis=1)
        pts = np.concatenate([pts, new_pts], axis=1)
        vis = np.concatenate([vis, new_vis], axis=1)
        on = np.r_[on, np.ones(len(X0), bool)]
        last, rounds, added = t, rounds + 1, added + len(X0)
    if not added:
        return flow, tracks
    out = Flow(uv=uv, points=pts, visible=vis, fps=flow.fps, metric=flow.metric)
    info = dict(tracks.info)
    info["handed_over"] = float(added)
    info["handover_rounds"] = float(rounds)
    return out, Tracks2D(uv=uv, visible=vis, on_object=on, info=info)
