"""2D tracks + a depth sequence -> ``flow.npz`` 3D tracks (SPEC section 4).

Each track is lifted through the depth map of its own frame: z = the median of the valid
readings of D_t in the 3 x 3 window at its pixel (gated to the centre's surface), and
the point is the camera ray through (u, v) at depth z, in the camera frame:
p = z K^-1 [u, v, 1]. The camera is assumed static over the video (as for a generated
video or a tripod recording), so that frame is the SOURCE camera frame of SPEC section 4.
A visible track without a depth reading becomes invisible (its 3D position is unknown);
invisible entries hold the tracker's predicted pixel at the track's last known depth, so
they stay finite. ``metric`` is the depth sequence's.
"""

from __future__ import annotations

import numpy as np

from strep.motion.flow import Flow
from strep.scene import Camera
from strep.track.io import DepthSequence


def sample_depth(depth: np.ndarray, uv: np.ndarray, *, radius: int = 1) -> np.ndarray:
    """Depth (K,) at pixels ``uv`` (K, 2) [u, v]: the median of the valid readings in the
    (2 radius + 1)^2 window at the nearest pixel that lie within 2 cm of the centre's reading
    (all valid ones where the centre has none), 0 with fewer than 3 (or outside the image).

    The median over a window cuts the sensor's per-pixel noise; the 2 cm gate keeps a
    window on the silhouette from mixing in the background behind the object.
    """
    H, W = depth.shape
    u = np.rint(uv[:, 0]).astype(np.int64)
    v = np.rint(uv[:, 1]).astype(np.int64)
    inside = np.isfinite(uv).all(axis=1) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    uc, vc = np.clip(u, 0, W - 1), np.clip(v, 0, H - 1)
    r = radius
    pad = np.pad(depth, r)
    nb = np.stack(
        [pad[vc + r + dv, uc + r + du] for dv in range(-r, r + 1) for du in range(-r, r + 1)],
        axis=1,
    ).astype(np.float64)
    centre = depth[vc, uc].astype(np.float64)
    nb[nb <= 0] = np.nan
    gate = ~(centre[:, None] > 0) | (np.abs(nb - centre[:, None]) <= 0.02)
    nb = np.where(gate, nb, np.nan)
    count = np.isfinite(nb).sum(axis=1)
    with np.errstate(all="ignore"):
        med = np.nanmedian(np.where(count[:, None] > 0, nb, 0.0), axis=1)
    return np.where(inside & (count >= 3), med, 0.0)


def lift_tracks(
    uv: np.ndarray,
    visible: np.ndarray,
    depth: DepthSequence,
    camera: Camera,
    fps: float,
) -> Flow:
    """The ``Flow`` of 2D tracks ``uv`` (T, P, 2) / ``visible`` (T, P) lifted through
    ``depth`` (T maps), with the source ``camera``'s intrinsics."""
    T, P = visible.shape
    points = np.zeros((T, P, 3), np.float32)
    vis = visible.copy()
    z_last = np.ones(P)
    for t in range(T):
        z = sample_depth(depth.frame(t), uv[t])
        ok = z > 0
        vis[t] &= ok
        z_last = np.where(vis[t], z, z_last)
        zt = np.where(vis[t], z, z_last)
        points[t] = camera.pixels_to_camera(uv[t].astype(np.float64), zt).astype(np.float32)
    uv32 = np.where(np.isfinite(uv), uv, 0.0).astype(np.float32)
    return Flow(uv=uv32, points=points, visible=vis, fps=float(fps), metric=depth.metric)
