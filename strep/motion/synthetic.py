"""Synthetic 3D flows with known ground truth, for testing and benchmarking recovery.

Not part of the compile pipeline: it stands in for a point tracker over a generated
video so ``recover_object_motion`` can be measured against a known trajectory. A
textured box (or cylinder) rests on the table z = 0, is lifted, taps quickly and is
carried away; the flow holds the object's surface tracks, a non-rigid "hand" whose
tracks start on the object surface inside the mask, static table tracks, gross
outliers, Gaussian noise, burst occlusions and a tracker depth that is an affine
distortion of the true depth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import make_pose, transform_points
from strep.motion.flow import Flow
from strep.scene.camera import Camera
from strep.transfer.transition import min_jerk


@dataclass(frozen=True)
class SyntheticFlow:
    """A synthetic flow and everything recovery needs, plus the truth.

    ``T_world_obj_true`` (N, 4, 4) true object poses; ``points_obj`` (K, 3) the dense
    object surface in the object frame (for contact offsets, figures).
    """

    flow: Flow
    object_mask: np.ndarray
    depth_m: np.ndarray
    camera: Camera
    T_world_obj0: np.ndarray
    T_world_obj_true: np.ndarray
    points_obj: np.ndarray
    is_object_track: np.ndarray
    is_hand_track: np.ndarray
    depth_gain_true: np.ndarray | None = None


def look_at_camera(
    eye: np.ndarray | list[float],
    target: np.ndarray | list[float],
    *,
    width: int = 640,
    height: int = 480,
    f: float = 600.0,
) -> Camera:
    """A pinhole camera at ``eye`` looking at ``target`` (world z up; camera x right, y down)."""
    return Camera.looking_at(eye, target, width=width, height=height, fx=f)


def _box_surface(
    size: np.ndarray, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """n points uniformly on a box surface centred at 0, with outward normals."""
    sx, sy, sz = size
    areas = np.array([sy * sz, sy * sz, sx * sz, sx * sz, sx * sy, sx * sy])
    face = rng.choice(6, size=n, p=areas / areas.sum())
    u = rng.random((n, 3)) - 0.5
    pts = u * size
    axis = face // 2
    sign = np.where(face % 2 == 0, 1.0, -1.0)
    pts[np.arange(n), axis] = sign * size[axis] / 2
    normals = np.zeros((n, 3))
    normals[np.arange(n), axis] = sign
    return pts, normals


def _cylinder_surface(
    radius: float, height: float, n: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    side = 2 * np.pi * radius * height
    cap = np.pi * radius**2
    kind = rng.choice(3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap))
    phi = rng.random(n) * 2 * np.pi
    r = np.where(kind == 0, radius, radius * np.sqrt(rng.random(n)))
    z = np.where(
        kind == 0, (rng.random(n) - 0.5) * height, np.where(kind == 1, height / 2, -height / 2)
    )
    pts = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    normals = np.where(
        (kind == 0)[:, None],
        np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1),
        np.stack([np.zeros(n), np.zeros(n), np.where(kind == 1, 1.0, -1.0)], axis=1),
    )
    return pts, normals


def scripted_motion(n_frames: int, fps: float, *, tap_hz: float = 2.5) -> np.ndarray:
    """Object motion A(t) (N, 4, 4) in the object frame, A(0) = I: T(t) = T(0) A(t).

    With T(0) world-parallel, A's rotation turns the object about its centroid and
    A's translation moves the centroid in world axes.

    Rest, a lift and tilt (min-jerk), taps of 2 cm at ``tap_hz`` with a 6 deg wobble,
    then a carry with a 40 deg turn about z.
    """
    t = np.arange(n_frames) / fps
    dur = t[-1] if n_frames > 1 else 1.0
    t1, t2, t3 = 0.08 * dur, 0.3 * dur, 0.75 * dur
    lift = min_jerk((t - t1) / (t2 - t1))
    carry = min_jerk((t - t3) / (dur - t3))
    t_tap_end = t2 + np.floor((t3 - t2) * tap_hz) / tap_hz  # whole tap cycles only
    tapping = (t >= t2) & (t < t_tap_end)
    tap = np.where(tapping, 0.5 - 0.5 * np.cos(2 * np.pi * tap_hz * (t - t2)), 0.0)
    p = np.stack(
        [
            0.05 * lift - 0.10 * carry,
            0.02 * lift + 0.12 * carry,
            0.10 * lift - 0.02 * tap + 0.03 * carry,
        ],
        axis=1,
    )
    rv = (
        np.outer(lift, np.radians([0.0, 25.0, 0.0]))
        + np.outer(tap, np.radians([6.0, 0.0, 0.0]))
        + np.outer(carry, np.radians([0.0, 0.0, 40.0]))
    )
    return make_pose(Rotation.from_rotvec(rv).as_matrix(), p)


def _bursts(
    n_frames: int, n_tracks: int, fraction: float, rng: np.random.Generator, mean_len: float = 12.0
) -> np.ndarray:
    """(N, P) bool occlusion mask: bursts of mean length ``mean_len`` covering ~``fraction``."""
    occ = np.zeros((n_frames, n_tracks), dtype=bool)
    n_bursts = rng.poisson(fraction * n_frames / mean_len, size=n_tracks)
    for j in np.flatnonzero(n_bursts):
        starts = rng.integers(1, n_frames, size=n_bursts[j])
        lens = rng.geometric(1.0 / mean_len, size=n_bursts[j])
        for a, ln in zip(starts, lens, strict=True):
            occ[a : a + ln, j] = True
    return occ


def _object_surface(
    shape: Literal["box", "cylinder"], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, float]:
    """(points (K, 3), outward normals (K, 3), half height [m]) of the object's dense
    surface in the object frame (centroid origin, turned 20 deg about world z)."""
    yaw = Rotation.from_euler("z", 20, degrees=True).as_matrix()
    if shape == "box":
        size = np.array([0.08, 0.06, 0.12])
        body, body_n = _box_surface(size, 120_000, rng)
        half_h = size[2] / 2
    else:
        body, body_n = _cylinder_surface(0.035, 0.12, 120_000, rng)
        half_h = 0.06
    return body @ yaw.T, body_n @ yaw.T, half_h


def _frame0_view(
    cam: Camera, pts_obj: np.ndarray, nrm_obj: np.ndarray, c0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth (H, W) float32 [m], object mask (H, W), indices of the surface points seen)
    at frame 0: the table plane z = 0 and the object at centroid ``c0`` splatted with a
    z-buffer; a point is seen when it faces the camera and is within 4 mm of the
    z-buffer at its pixel."""
    H, W = cam.height, cam.width
    v, u = np.mgrid[0:H, 0:W]
    rays_c = np.stack(
        [(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, dtype=float)], -1
    )
    Twc = cam.T_wc
    rays_w = rays_c @ Twc[:3, :3].T
    lam = -Twc[2, 3] / rays_w[..., 2]  # camera z forward distance to z = 0 (z_c = lam)
    depth = np.where(lam > 0, lam, 0.0)
    obj_w0 = pts_obj + c0
    obj_c0 = cam.world_to_camera(obj_w0)
    uv0 = cam.project_camera(obj_c0)
    col, row = np.rint(uv0[:, 0]).astype(int), np.rint(uv0[:, 1]).astype(int)
    ok = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    zflat = np.full(H * W, np.inf)
    np.minimum.at(zflat, row[ok] * W + col[ok], obj_c0[ok, 2])
    zbuf = zflat.reshape(H, W)
    mask = np.isfinite(zbuf) & (zbuf < depth)
    depth = np.where(mask, zbuf, depth).astype(np.float32)

    # Candidate track points: object surface points visible at frame 0.
    cam_pos = Twc[:3, 3]
    facing = np.einsum("ki,ki->k", nrm_obj, cam_pos - obj_w0) > 0
    seen = (
        ok
        & facing
        & (
            np.abs(
                obj_c0[:, 2]
                - np.where(ok, zbuf[np.clip(row, 0, H - 1), np.clip(col, 0, W - 1)], np.inf)
            )
            < 0.004
        )
    )
    return depth, mask, np.flatnonzero(seen)


def _hand_drift(n_hand: int, n_frames: int, fps: float, rng: np.random.Generator) -> np.ndarray:
    """The hand tracks' smooth non-rigid drift d(t) (N, n_hand, 3) [m], d(0) = 0: a sine
    per track and axis of amplitude 2-5 cm and 0.2-1.5 Hz."""
    t = np.arange(n_frames) / fps
    amp = rng.uniform(0.02, 0.05, size=(n_hand, 3)) * rng.choice([-1, 1], size=(n_hand, 3))
    freq = rng.uniform(0.2, 1.5, size=(n_hand, 1))
    phase = rng.uniform(0, 2 * np.pi, size=(n_hand, 1))
    drift = np.sin(2 * np.pi * freq * t[None, :] + phase) - np.sin(phase)  # (n_hand, N)
    return np.einsum("kn,kj->nkj", drift, amp)


def _table_points(cam: Camera, mask: np.ndarray, n_bg: int, rng: np.random.Generator) -> np.ndarray:
    """Up to ``n_bg`` static table points (world, z = 0) in the image and not behind the
    object (``mask``) at frame 0."""
    H, W = cam.height, cam.width
    bg = np.stack(
        [rng.uniform(0.3, 0.75, 4 * n_bg), rng.uniform(-0.25, 0.35, 4 * n_bg), np.zeros(4 * n_bg)],
        axis=1,
    )
    bg_px = cam.project_world(bg)
    bc, br = np.rint(bg_px[:, 0]).astype(int), np.rint(bg_px[:, 1]).astype(int)
    inside = (bc >= 0) & (bc < W) & (br >= 0) & (br < H)
    shown = inside & ~mask[np.clip(br, 0, H - 1), np.clip(bc, 0, W - 1)]
    return bg[shown][:n_bg]


def _add_gross_outliers(X: np.ndarray, n_mask: int, n_gross: int, rng: np.random.Generator) -> None:
    """``n_gross`` of the first ``n_mask`` tracks of X (N, P, 3) jump 5 cm (sigma) on a
    fifth of the frames after the first (in place)."""
    N = X.shape[0]
    g_tr = rng.choice(n_mask, size=n_gross, replace=False)
    for j in g_tr:
        frames = rng.choice(np.arange(1, N), size=max(N // 5, 1), replace=False)
        X[frames, j] += rng.normal(0, 0.05, size=(frames.size, 3))


def _tracker_guess(
    X: np.ndarray,
    visible: np.ndarray,
    noise_m: float,
    occluded_noise_m: float,
    rng: np.random.Generator,
) -> None:
    """Noise ``noise_m`` on every point of X (N, P, 3), and where a track is not visible
    the tracker's guess: noisier (``occluded_noise_m``) and drifting (in place)."""
    X += rng.normal(0, noise_m, size=X.shape)
    guess = rng.normal(0, occluded_noise_m, size=X.shape)
    guess += np.cumsum(rng.normal(0, occluded_noise_m / 4, size=X.shape), axis=0)
    X += np.where(visible[..., None], 0.0, guess)


def _true_tracks(
    cam: Camera,
    T_true: np.ndarray,
    pts_obj: np.ndarray,
    cand: np.ndarray,
    mask: np.ndarray,
    counts: tuple[int, int, int],
    fps: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """True track points X (N, P, 3), world frame, for ``counts`` = (object, hand,
    background) tracks in that order: the object's on surface points ``pts_obj[cand]``
    moving with ``T_true`` (N, 4, 4), the hand's rigid with the object plus a smooth
    non-rigid drift, the background's static table points."""
    n_obj, n_hand, n_bg = counts
    pick = rng.choice(cand, size=n_obj + n_hand, replace=False)
    obj_idx, hand_idx = pick[:n_obj], pick[n_obj:]
    X = np.zeros((T_true.shape[0], n_obj + n_hand + n_bg, 3))
    X[:, :n_obj] = transform_points(T_true, pts_obj[obj_idx])
    # Hand: rigid with the object plus a smooth non-rigid drift d(t), d(0) = 0.
    X[:, n_obj : n_obj + n_hand] = transform_points(T_true, pts_obj[hand_idx]) + _hand_drift(
        n_hand, T_true.shape[0], fps, rng
    )
    # Background: static table points visible at frame 0 (not behind the object).
    X[:, n_obj + n_hand :] = _table_points(cam, mask, n_bg, rng)
    return X


def _tracker_depth(
    Pc: np.ndarray,
    depth_scale: float,
    depth_shift_m: float,
    depth_drift: float,
    depth_jitter: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, P, 3) moved along their rays to the tracker depth
    z_trk = g_t (``depth_scale`` z + ``depth_shift_m``), the gain g_t (N,), g_0 = 1)."""
    N = Pc.shape[0]
    z = Pc[..., 2]
    gain = 1.0 + depth_drift * np.linspace(0.0, 1.0, N) + rng.normal(0, depth_jitter, N)
    gain[0] = 1.0
    return Pc * ((depth_scale * z + depth_shift_m) * gain[:, None] / z)[..., None], gain


def make_synthetic_flow(
    *,
    n_frames: int = 200,
    n_tracks: int = 1000,
    fps: float = 30.0,
    shape: Literal["box", "cylinder"] = "box",
    hand_fraction: float = 0.3,
    background_fraction: float = 0.15,
    gross_outlier_fraction: float = 0.03,
    noise_m: float = 0.002,
    occlusion_fraction: float = 0.2,
    full_occlusion: tuple[int, int] | None = (120, 123),
    depth_scale: float = 1.07,
    depth_shift_m: float = 0.03,
    depth_drift: float = 0.0,
    depth_jitter: float = 0.0,
    occluded_noise_m: float = 0.01,
    metric: bool = False,
    seed: int = 0,
) -> SyntheticFlow:
    """A flow of a rigid object moving on ``scripted_motion`` with the stated corruptions.

    Of the object-mask tracks, ``hand_fraction`` belong to the hand (they start on the
    object surface, then drift non-rigidly by up to ~5 cm). Tracker depth is
    z_trk = g_t (``depth_scale`` z_true + ``depth_shift_m``) (unless ``metric``), points
    moved along their rays, with a per-frame gain g_t = 1 + ``depth_drift`` t/T + jitter
    (sigma ``depth_jitter``), g_0 = 1. ``full_occlusion`` hides every object track over
    those frames (inclusive) to exercise bridging. Occluded tracks carry the tracker's
    guess: the truth plus noise ``occluded_noise_m`` and a random-walk drift.
    """
    rng = np.random.default_rng(seed)
    cam = look_at_camera([1.25, -0.35, 0.55], [0.5, 0.05, 0.05])
    pts_obj, nrm_obj, half_h = _object_surface(shape, rng)
    # Object at rest on the table, centroid at c0; object frame world-parallel at frame 0.
    c0 = np.array([0.5, 0.05, half_h])
    T0 = make_pose(np.eye(3), c0)
    A = scripted_motion(n_frames, fps)
    T_true = T0 @ A  # A is the motion of the object frame, about its centroid
    depth, mask, cand = _frame0_view(cam, pts_obj, nrm_obj, c0)
    n_bg = round(background_fraction * n_tracks)
    n_mask = n_tracks - n_bg
    n_hand = round(hand_fraction * n_mask)
    n_obj = n_mask - n_hand
    X = _true_tracks(cam, T_true, pts_obj, cand, mask, (n_obj, n_hand, n_bg), fps, rng)
    # Gross outliers: random tracks jump to random positions on random frames.
    _add_gross_outliers(X, n_mask, round(gross_outlier_fraction * n_tracks), rng)

    visible = ~_bursts(n_frames, n_tracks, occlusion_fraction, rng)
    visible[0] = True
    if full_occlusion is not None:
        visible[full_occlusion[0] : full_occlusion[1] + 1, :n_mask] = False
    # The tracker still reports a guess for occluded tracks: noisier, and drifting.
    _tracker_guess(X, visible, noise_m, occluded_noise_m, rng)
    Pc = cam.world_to_camera(X)
    uv = cam.project_camera(Pc)
    gain = None
    if not metric:
        Pc, gain = _tracker_depth(Pc, depth_scale, depth_shift_m, depth_drift, depth_jitter, rng)

    track = np.arange(n_tracks)  # object tracks first, then the hand's, then the table's
    is_obj, is_hand = track < n_obj, (track >= n_obj) & (track < n_mask)
    flow = Flow(
        uv=uv.astype(np.float32),
        points=Pc.astype(np.float32),
        visible=visible,
        fps=float(fps),
        metric=metric,
    )
    return SyntheticFlow(
        flow=flow,
        object_mask=mask,
        depth_m=depth,
        camera=cam,
        T_world_obj0=T0,
        T_world_obj_true=T_true,
        points_obj=pts_obj,
        is_object_track=is_obj,
        is_hand_track=is_hand,
        depth_gain_true=gain,
    )
