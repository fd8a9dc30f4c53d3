"""The classical default tracker: OpenCV pyramidal Lucas-Kanade, no learned weights.

Seeds (frame 0): up to ``object_tracks`` Shi-Tomasi corners inside the object segment
(eroded by ``mask_erode_px``, so no seed sits on the silhouette where the background shows
through the window), and a background grid: in every ``background_step_px`` cell outside
the dilated segment, its best-textured pixel (minimum eigenvalue of the structure tensor)
if it has texture at all.

Per frame t, every track visible at t-1 is tracked t-1 -> t and back (pyramidal LK,
``window_px``, ``levels``); it stays visible when

1. both directions converge and the forward-backward error is below ``fb_px``, and
2. it agrees with its group's motion: the tracks of the object group (and, separately, of
   the background group) are fitted by one homography t-1 -> t with RANSAC, and a track
   farther than ``motion_px`` from it is dropped. Between consecutive frames a rigid body's
   image motion is close to a homography; a track that slid onto the hand or another
   occluder moves differently.

Tracks that fail are re-acquired ("re-seeded") every frame: the group's motion from the
track's last visible frame s to t (RANSAC homography of the tracks visible in both)
predicts where it is; LK from frame s's appearance, started at the prediction, must land
within ``reacquire_px`` of it and pass the forward-backward test back to frame s. So a
track hidden by the hand returns when its patch shows again, with its frame-0 identity.
While lost, the track's position is that prediction and it is flagged invisible.

Deterministic: OpenCV's LK and RANSAC (fixed internal seed) give the same output for the
same frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.errors import StrepInputError
from strep.track.base import Progress, Tracks2D, register_tracker


@dataclass(frozen=True)
class LKSettings:
    """Options of :class:`LKTracker` (pixels unless noted)."""

    object_tracks: int = 400
    object_min_distance_px: int = 3
    object_quality: float = 0.001
    object_grid_px: int = 3
    object_grid_texture: float = 0.01
    mask_erode_px: int = -1  # -1: half the LK window + 1, so no window straddles the silhouette
    background_step_px: int = 24
    background_clear_px: int = 12
    background_quality: float = 0.02
    window_px: int = 11
    levels: int = 3
    fb_px: float = 0.5
    motion_px: float = 1.0
    motion_model: str = "affine"  # or "homography" (the ablation in docs/track.md)
    motion_window: int = 5
    motion_window_px: float = 1.5
    reacquire_px: float = 3.0
    min_group: int = 8
    max_gap_frames: int = 120


def _lk(
    g0: np.ndarray,
    g1: np.ndarray,
    p0: np.ndarray,
    s: LKSettings,
    init: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """LK of pixels ``p0`` (K, 2) from g0 to g1; (positions (K, 2), converged (K,))."""
    import cv2 as _cv2

    if len(p0) == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    criteria = (_cv2.TERM_CRITERIA_EPS | _cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    pts = np.ascontiguousarray(p0, np.float32).reshape(-1, 1, 2)
    if init is not None:
        nxt = np.ascontiguousarray(init, np.float32).reshape(-1, 1, 2).copy()
        p1, st, _ = _cv2.calcOpticalFlowPyrLK(
            g0,
            g1,
            pts,
            nxt,
            winSize=(s.window_px, s.window_px),
            maxLevel=s.levels,
            criteria=criteria,
            flags=_cv2.OPTFLOW_USE_INITIAL_FLOW,
        )
    else:
        p1, st, _ = _cv2.calcOpticalFlowPyrLK(
            g0, g1, pts, None, winSize=(s.window_px, s.window_px), maxLevel=s.levels,
            criteria=criteria,
        )  # fmt: skip
    return p1.reshape(-1, 2), st.reshape(-1).astype(bool)


def _inside(p: np.ndarray, w: int, h: int, margin: float = 1.0) -> np.ndarray:
    return (
        np.isfinite(p).all(axis=1)
        & (p[:, 0] >= margin)
        & (p[:, 0] <= w - 1 - margin)
        & (p[:, 1] >= margin)
        & (p[:, 1] <= h - 1 - margin)
    )


def _homography(p0: np.ndarray, p1: np.ndarray, px: float) -> tuple[np.ndarray | None, np.ndarray]:
    """RANSAC homography p0 -> p1 and its inlier mask (all True when it cannot be fitted)."""
    import cv2

    n = len(p0)
    if n < 4:
        return None, np.ones(n, bool)
    H, inl = cv2.findHomography(
        p0.astype(np.float32), p1.astype(np.float32), cv2.RANSAC, px, maxIters=500
    )
    if H is None or inl is None:
        return None, np.ones(n, bool)
    return H, inl.reshape(-1).astype(bool)


def _affine_inliers(p0: np.ndarray, p1: np.ndarray, px: float) -> np.ndarray:
    """Inlier mask of a RANSAC affine map p0 -> p1 (all True when it cannot be fitted).

    The motion checks use an affine map, not a homography: with 8 degrees of freedom a
    homography bends to absorb a cluster of tracks that drift together.
    """
    import cv2

    n = len(p0)
    if n < 3:
        return np.ones(n, bool)
    A, inl = cv2.estimateAffine2D(
        p0.astype(np.float32),
        p1.astype(np.float32),
        method=cv2.RANSAC,
        ransacReprojThreshold=px,
        maxIters=500,
        refineIters=10,
    )
    if A is None or inl is None:
        return np.ones(n, bool)
    return inl.reshape(-1).astype(bool)


def _apply(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    q = np.c_[p, np.ones(len(p))] @ H.T
    return (q[:, :2] / q[:, 2:3]).astype(np.float32)


def seed_points(
    gray0: np.ndarray, object_mask: np.ndarray, s: LKSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Frame-0 seeds: pixels (P, 2) float32 [u, v] and on_object (P,) bool."""
    import cv2

    h, w = gray0.shape
    mask = object_mask.astype(np.uint8)
    erode = s.mask_erode_px if s.mask_erode_px >= 0 else s.window_px // 2 + 1
    k = 2 * erode + 1
    inner = cv2.erode(mask, np.ones((k, k), np.uint8)) if erode > 0 else mask
    obj = cv2.goodFeaturesToTrack(
        gray0,
        maxCorners=s.object_tracks,
        qualityLevel=s.object_quality,
        minDistance=s.object_min_distance_px,
        mask=inner * 255,
        blockSize=5,
    )
    obj_uv = np.zeros((0, 2), np.float32) if obj is None else obj.reshape(-1, 2)
    eig = cv2.cornerMinEigenVal(gray0, blockSize=5, ksize=3)
    # top up with a grid inside the segment where there is some texture (small objects
    # with smooth texture have few corners)
    inside = inner.astype(bool)
    if inside.any() and len(obj_uv) < s.object_tracks:
        floor = s.object_grid_texture * float(eig[inside].max())
        vv, uu = np.mgrid[0 : h : s.object_grid_px, 0 : w : s.object_grid_px]
        grid = np.c_[uu.ravel(), vv.ravel()]
        keep = inside[grid[:, 1], grid[:, 0]] & (eig[grid[:, 1], grid[:, 0]] > floor)
        grid = grid[keep].astype(np.float32)
        if len(obj_uv):
            d = np.linalg.norm(grid[:, None] - obj_uv[None], axis=-1).min(axis=1)
            grid = grid[d >= s.object_min_distance_px]
        obj_uv = np.concatenate([obj_uv, grid[: s.object_tracks - len(obj_uv)]])
    kc = 2 * s.background_clear_px + 1
    near = cv2.dilate(mask, np.ones((kc, kc), np.uint8)).astype(bool)
    eig = eig.copy()
    eig[near] = 0.0
    margin = s.window_px // 2 + 1
    eig[:margin], eig[-margin:], eig[:, :margin], eig[:, -margin:] = 0, 0, 0, 0
    floor = s.background_quality * float(eig.max()) if eig.size else 0.0
    bg: list[tuple[float, float]] = []
    step = s.background_step_px
    for v0 in range(0, h, step):
        for u0 in range(0, w, step):
            cell = eig[v0 : v0 + step, u0 : u0 + step]
            i = int(np.argmax(cell))
            dv, du = divmod(i, cell.shape[1])
            if cell.flat[i] > floor and cell.flat[i] > 0:
                bg.append((u0 + du, v0 + dv))
    bg_uv = np.asarray(bg, np.float32).reshape(-1, 2)
    uv = np.concatenate([obj_uv, bg_uv]).astype(np.float32)
    on_object = np.r_[np.ones(len(obj_uv), bool), np.zeros(len(bg_uv), bool)]
    return uv, on_object


class LKTracker:
    """Pyramidal Lucas-Kanade with forward-backward and motion checks and re-acquisition."""

    def __init__(self, settings: LKSettings | None = None) -> None:
        self.settings = settings if settings is not None else LKSettings()

    def __call__(
        self,
        frames: np.ndarray,
        object_mask: np.ndarray,
        *,
        progress: Progress | None = None,
    ) -> Tracks2D:
        import cv2

        s = self.settings
        frames = np.asarray(frames)
        if frames.ndim != 4 or frames.shape[3] != 3 or frames.dtype != np.uint8:
            raise StrepInputError(
                f"video frames must be (T, H, W, 3) uint8 RGB, got {frames.shape} {frames.dtype}"
            )
        T, h, w = frames.shape[:3]
        mask = np.asarray(object_mask, bool)
        if mask.shape != (h, w):
            raise StrepInputError(
                f"object mask has shape {mask.shape}, the video frames are (H, W) = {(h, w)}"
            )
        gray = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
        seeds, on_object = seed_points(gray[0], mask, s)
        if int(on_object.sum()) < s.min_group:
            raise StrepInputError(
                f"only {int(on_object.sum())} trackable features in the object segment at "
                f"frame 0 (need {s.min_group}); the object is too small or has no texture"
            )
        P = len(seeds)
        uv = np.zeros((T, P, 2), np.float32)
        vis = np.zeros((T, P), bool)
        uv[0], vis[0] = seeds, True
        last = np.zeros(P, np.int64)
        groups = (on_object, ~on_object)
        revived = 0
        for t in range(1, T):
            alive = np.nonzero(vis[t - 1])[0]
            uv[t] = uv[t - 1]
            p0 = uv[t - 1, alive]
            p1, ok1 = _lk(gray[t - 1], gray[t], p0, s)
            pb, ok2 = _lk(gray[t], gray[t - 1], p1, s)
            ok = ok1 & ok2 & _inside(p1, w, h) & (np.linalg.norm(pb - p0, axis=1) < s.fb_px)
            for g in groups:
                sel = np.nonzero(ok & g[alive])[0]
                if len(sel) >= s.min_group:
                    inl = self._inliers(p0[sel], p1[sel], s.motion_px)
                    ok[sel[~inl]] = False
            uv[t, alive] = np.where(ok[:, None], p1, p0)
            vis[t, alive] = ok
            self._window_check(uv, vis, t, groups)
            revived += self._reacquire(gray, uv, vis, last, t, groups, w, h)
            last[vis[t]] = t
            if progress is not None:
                progress(t, T)
        info = {
            "object_seeds": float(on_object.sum()),
            "background_seeds": float((~on_object).sum()),
            "reacquired": float(revived),
        }
        return Tracks2D(uv=uv, visible=vis, on_object=on_object, info=info)

    def _inliers(self, p0: np.ndarray, p1: np.ndarray, px: float) -> np.ndarray:
        if self.settings.motion_model == "homography":
            return _homography(p0, p1, px)[1]
        return _affine_inliers(p0, p1, px)

    def _window_check(
        self, uv: np.ndarray, vis: np.ndarray, t: int, groups: tuple[np.ndarray, np.ndarray]
    ) -> None:
        """Drop tracks that drifted from their group's motion over the last frames.

        Slow drift (a window straddling the silhouette follows the background a little)
        passes every frame-to-frame test; over ``motion_window`` frames it shows as a
        residual to the group's homography t-k -> t above ``motion_window_px``.
        """
        s = self.settings
        k = t - s.motion_window
        if k < 0:
            return
        steady = vis[k : t + 1].all(axis=0)
        for g in groups:
            sel = np.nonzero(steady & g)[0]
            if len(sel) < s.min_group:
                continue
            inl = self._inliers(uv[k, sel], uv[t, sel], s.motion_window_px)
            vis[t, sel[~inl]] = False

    def _reacquire(
        self,
        gray: list[np.ndarray],
        uv: np.ndarray,
        vis: np.ndarray,
        last: np.ndarray,
        t: int,
        groups: tuple[np.ndarray, np.ndarray],
        w: int,
        h: int,
    ) -> int:
        """Re-find lost tracks at frame t from their last visible frame; count revived."""
        s = self.settings
        revived = 0
        for g in groups:
            lost = g & ~vis[t] & (t - last <= s.max_gap_frames)
            for src in np.unique(last[lost]):
                members = np.nonzero(lost & (last == src))[0]
                common = np.nonzero(g & vis[src] & vis[t])[0]
                if len(common) < s.min_group:
                    continue
                H, _ = _homography(uv[src, common], uv[t, common], 2 * s.motion_px)
                if H is None:
                    continue
                start = uv[src, members]
                pred = _apply(H, start)
                p1, ok1 = _lk(gray[src], gray[t], start, s, init=pred)
                pb, ok2 = _lk(gray[t], gray[src], p1, s, init=start)
                ok = (
                    ok1
                    & ok2
                    & _inside(p1, w, h)
                    & (np.linalg.norm(pb - start, axis=1) < s.fb_px)
                    & (np.linalg.norm(p1 - pred, axis=1) < s.reacquire_px)
                )
                uv[t, members] = np.where(ok[:, None], p1, pred)
                vis[t, members] = ok
                if src < t - 1:
                    revived += int(ok.sum())
        return revived


register_tracker("lk", LKTracker)
