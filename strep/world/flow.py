"""Generated-video motion as a point tracker would report it (SPEC section 4, flow.npz).

From the scripted demonstration this synthesises what CoTracker3 + a video depth model
would output over the generated video: tracks on the manipulated object's visible
surface at frame 0 (moved rigidly), background tracks, tracks on the moving non-rigid
hand, and tracker failures (object tracks that stick to the background or get dragged
onto the hand). Visibility comes from ray casting every frame (self-occlusion, the
hand, other bodies), plus bursts of lost tracking and a few wrong flags. 2D tracks get
pixel noise and slow drift; depth is non-metric (a scale error of 5-10 %, a shift, a
slow drift over the video and per-frame jitter), so ``metric`` is false. ``points``
are in the SOURCE CAMERA frame at the tracker's depth.

Two axes of the generator (``FlowNoise.profile`` / ``FlowNoise.depth_model``, see
:func:`tracker_noise`):

- tracker profiles: ``dense`` (object, background and hand tracks), ``object-only``
  (queries seeded in the object mask only: no background or hand tracks, the same
  failure modes: stuck and dragged tracks, bursts, wrong flags), ``metric`` (dense
  tracks, metric depth aligned to the sensor, small noise);
- depth error models, each with a randomised magnitude (:func:`draw_depth_error`):
  ``scale`` z_trk = k z; ``affine`` z_trk = k z + c; ``inverse-affine`` (what
  monocular video-depth models output: affine in disparity) 1/z_trk = a/z + c;
  ``drift``: affine times a slow per-frame gain g_t. ``None`` keeps the original draw
  (5-10 % scale, shift, drift, jitter: byte-identical cases).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from scipy.ndimage import binary_erosion, gaussian_filter1d

from strep.scene import Camera
from strep.world.bodies import Body
from strep.world.render import Frame, build_raycaster

ROLE_OBJECT, ROLE_STUCK, ROLE_DRAGGED, ROLE_BACKGROUND, ROLE_HAND = "o", "s", "d", "b", "h"

TrackerProfile = Literal["dense", "object-only", "metric"]
DepthModel = Literal["scale", "affine", "inverse-affine", "drift"]
TRACKER_PROFILES: tuple[str, ...] = ("dense", "object-only", "metric")
DEPTH_MODELS: tuple[str, ...] = ("scale", "affine", "inverse-affine", "drift")


@dataclass(frozen=True)
class FlowNoise:
    """Tracker error model. Pixel values in px, depth errors relative unless noted."""

    object_tracks: int = 320
    background_tracks: int = 160
    hand_tracks: int = 50
    uv_sigma: float = 0.4
    uv_drift: float = 0.04
    depth_sigma: float = 0.004
    scale_error: tuple[float, float] = (0.05, 0.10)
    shift: float = 0.04
    depth_drift: float = 0.02
    frame_jitter: float = 0.003
    burst_fraction: float = 0.15
    stuck_fraction: float = 0.04
    dragged_fraction: float = 0.04
    flag_errors: float = 0.01
    hand_wiggle: float = 0.008
    metric: bool = False
    profile: TrackerProfile = "dense"
    depth_model: DepthModel | None = None

    @classmethod
    def clean(cls) -> FlowNoise:
        """Exact, metric tracks of the object and background only (for tests)."""
        return cls(
            hand_tracks=0,
            uv_sigma=0.0,
            uv_drift=0.0,
            depth_sigma=0.0,
            scale_error=(0.0, 0.0),
            shift=0.0,
            depth_drift=0.0,
            frame_jitter=0.0,
            burst_fraction=0.0,
            stuck_fraction=0.0,
            dragged_fraction=0.0,
            flag_errors=0.0,
            hand_wiggle=0.0,
            metric=True,
        )


def tracker_noise(profile: str = "dense", depth_model: str | None = None) -> FlowNoise:
    """The tracker error model of a profile and depth error model (see the module docstring).

    Raises ``ValueError`` for an unknown name or a depth model on the ``metric`` profile.
    """
    if profile not in TRACKER_PROFILES:
        raise ValueError(
            f"unknown tracker profile {profile!r}; choose {', '.join(TRACKER_PROFILES)}"
        )
    if depth_model is not None and depth_model not in DEPTH_MODELS:
        raise ValueError(f"unknown depth model {depth_model!r}; choose {', '.join(DEPTH_MODELS)}")
    base = FlowNoise()
    if profile == "metric":
        if depth_model is not None:
            raise ValueError("the metric tracker profile has metric depth: no depth model")
        return replace(
            base,
            profile="metric",
            metric=True,
            depth_sigma=0.001,
            uv_sigma=0.3,
            scale_error=(0.0, 0.0),
            shift=0.0,
            depth_drift=0.0,
            frame_jitter=0.0,
        )
    noise = replace(base, depth_model=depth_model)  # type: ignore[arg-type]
    if profile == "object-only":
        noise = replace(
            noise, profile="object-only", object_tracks=400, background_tracks=0, hand_tracks=0
        )
    return noise


@dataclass(frozen=True)
class DepthError:
    """A drawn depth error: z_trk(t) = g_t h(z), h by ``model`` (metres, camera z axis).

    ``scale`` k, ``shift`` c (m, affine) or disparity shift (1/m, inverse-affine), ``gain``
    (N,) the per-frame gain g_t (drift and jitter).
    """

    model: str
    scale: float
    shift: float
    gain: np.ndarray

    def apply(self, z: np.ndarray) -> np.ndarray:
        """Tracker depth (N, P) of true camera-frame depths z (N, P)."""
        if self.model == "inverse-affine":
            h = 1.0 / (self.scale / z + self.shift)
        else:
            h = self.scale * z + self.shift
        return h * self.gain[:, None]


def draw_depth_error(noise: FlowNoise, n_frames: int, rng: np.random.Generator) -> DepthError:
    """Draw the depth error of ``noise`` (randomised magnitudes; the legacy draw for None)."""
    N = n_frames
    if noise.depth_model is None:  # the original draw, in its original order
        sign = 1.0 if rng.random() < 0.5 else -1.0
        scale = 1.0 + sign * rng.uniform(*noise.scale_error) if noise.scale_error[1] > 0 else 1.0
        shift = rng.uniform(-noise.shift, noise.shift) if noise.shift > 0 else 0.0
        drift_end = (
            rng.uniform(-noise.depth_drift, noise.depth_drift) if noise.depth_drift > 0 else 0.0
        )
        g = 1.0 + drift_end * np.linspace(0, 1, N)[:, None]
        if noise.frame_jitter > 0:
            g = g * (1.0 + rng.normal(0, noise.frame_jitter, (N, 1)))
        return DepthError("affine", float(scale), float(shift), np.asarray(g)[:, 0])

    def signed(lo: float, hi: float) -> float:
        return float((1.0 if rng.random() < 0.5 else -1.0) * rng.uniform(lo, hi))

    m = noise.depth_model
    scale = 1.0 + signed(0.05, 0.20)
    g = np.ones(N)
    if m == "scale":
        shift = 0.0
    elif m == "inverse-affine":
        shift = signed(0.05, 0.25)  # 1/m, positive disparity kept for z up to 2.5 m
        scale = max(scale, 0.75)
    else:
        shift = signed(0.03, 0.30)
    if m == "drift":
        s = np.linspace(0.0, 1.0, N)
        g = (
            1.0
            + signed(0.01, 0.05) * s
            + rng.uniform(0.0, 0.01)
            * np.sin(np.pi * rng.uniform(0.5, 1.5) * s + rng.uniform(0, 2 * np.pi))
        )
        g = g / g[0]
        g = g * (1.0 + rng.normal(0, 0.001, N))
        g[0] = 1.0
        m = "affine"
    return DepthError(m, float(scale), float(shift), g)


def _visible(
    camera: Camera,
    bodies: list[Body],
    poses: list[np.ndarray],
    points_world: np.ndarray,
    tol: float = 0.004,
) -> np.ndarray:
    """Which world points (P, 3) are the first surface hit from the camera centre."""
    from strep._open3d import o3d

    scene, _ = build_raycaster(bodies, poses)
    o = camera.T_wc[:3, 3]
    d = points_world - o
    dist = np.linalg.norm(d, axis=1)
    rays = np.concatenate([np.broadcast_to(o, d.shape), d], 1).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(float)
    uv = camera.project_world(points_world)
    in_front = camera.world_to_camera(points_world)[:, 2] > 0.05
    return (t >= 1.0 - tol / np.maximum(dist, 1e-9)) & camera.in_image(uv) & in_front


@dataclass(frozen=True)
class _Queries:
    """Where the tracker's queries sit at frame 0.

    ``p_obj_w0`` (n_obj, 3) object surface points, world frame; ``p_obj_b`` the same in
    the manipulated body's frame; ``p_bg_w`` (n_bg, 3) background points, world frame;
    ``p_hand_h`` (n_hand, 3) hand surface points, hand frame (metres).
    """

    p_obj_w0: np.ndarray
    p_obj_b: np.ndarray
    p_bg_w: np.ndarray
    p_hand_h: np.ndarray

    @property
    def n_obj(self) -> int:
        return len(self.p_obj_w0)

    @property
    def n_bg(self) -> int:
        return len(self.p_bg_w)

    @property
    def n_hand(self) -> int:
        return len(self.p_hand_h)


def _query_points(
    frame0: Frame,
    manipulated: int,
    T_world_body0: np.ndarray,
    hand: Body,
    rng: np.random.Generator,
    noise: FlowNoise,
) -> _Queries:
    """Sample the queries: on the eroded object mask, on the background (half of them
    within 140 px of the object's pixel centroid) and on the hand's surface."""
    obj_mask = binary_erosion(frame0.label == manipulated, iterations=1)
    vs, us = np.nonzero(obj_mask)
    n_obj = min(noise.object_tracks, len(vs))
    pick = rng.choice(len(vs), n_obj, replace=False)
    p_obj_w0 = frame0.points[vs[pick], us[pick]]
    T0inv = np.linalg.inv(T_world_body0)
    p_obj_b = p_obj_w0 @ T0inv[:3, :3].T + T0inv[:3, 3]

    bg_mask = (frame0.label >= 0) & (frame0.label != manipulated)
    bv, bu = np.nonzero(bg_mask)
    cu, cv = us.mean(), vs.mean()
    near = np.hypot(bu - cu, bv - cv) < 140
    n_bg = noise.background_tracks
    n_near = min(n_bg // 2, int(near.sum()))
    pick_bg = np.concatenate(
        [
            rng.choice(np.nonzero(near)[0], n_near, replace=False) if n_near else np.zeros(0, int),
            rng.choice(len(bv), n_bg - n_near, replace=False),
        ]
    ).astype(int)
    p_bg_w = frame0.points[bv[pick_bg], bu[pick_bg]]

    n_hand = noise.hand_tracks
    p_hand_h = (
        hand.surface_samples(max(n_hand * 3, 1), rng)[:n_hand] if n_hand else np.zeros((0, 3))
    )
    return _Queries(p_obj_w0, p_obj_b, p_bg_w, p_hand_h)


@dataclass(frozen=True)
class _Failures:
    """Object tracks the tracker gets wrong: ``stuck`` (indices) stop at frames
    ``stuck_at`` and stay on the background; ``dragged`` follow the hand from frame
    ``drag_at`` (``n_drag`` of them asked for). ``roles`` (P,) the role code of every
    track."""

    roles: np.ndarray
    stuck: np.ndarray
    stuck_at: Any
    dragged: np.ndarray
    drag_at: int
    n_drag: int


def _track_failures(
    q: _Queries,
    T_world_body: np.ndarray,
    T_world_hand: np.ndarray,
    grasp_frame: int,
    rng: np.random.Generator,
    noise: FlowNoise,
) -> _Failures:
    """Pick the stuck object tracks (at random, stopping while the object moves) and the
    dragged ones (those nearest the hand at the grasp)."""
    N = T_world_body.shape[0]
    n_obj, n_bg, n_hand = q.n_obj, q.n_bg, q.n_hand
    roles = np.array([ROLE_OBJECT] * n_obj + [ROLE_BACKGROUND] * n_bg + [ROLE_HAND] * n_hand)
    moving = np.nonzero(np.linalg.norm(np.diff(T_world_body[:, :3, 3], axis=0), axis=1) > 1e-4)[0]
    first_move = int(moving[0]) if len(moving) else N // 2
    last_move = int(moving[-1]) if len(moving) else N - 1
    n_stuck = round(noise.stuck_fraction * n_obj)
    n_drag = round(noise.dragged_fraction * n_obj)
    idx = rng.permutation(n_obj)
    stuck = idx[:n_stuck]
    g_world = T_world_hand[min(grasp_frame, N - 1), :3, 3]
    by_dist = np.argsort(np.linalg.norm(q.p_obj_w0 - g_world, axis=1))
    dragged = np.array([i for i in by_dist if i not in set(stuck.tolist())][:n_drag], dtype=int)
    roles[stuck] = ROLE_STUCK
    roles[dragged] = ROLE_DRAGGED
    stuck_at: Any = (
        rng.integers(first_move, max(first_move + 1, last_move), size=n_stuck) if n_stuck else []
    )
    return _Failures(roles, stuck, stuck_at, dragged, max(grasp_frame - 2, 1), n_drag)


def _world_tracks(
    q: _Queries,
    fail: _Failures,
    T_world_body: np.ndarray,
    T_world_hand: np.ndarray,
    fps: float,
    rng: np.random.Generator,
    noise: FlowNoise,
) -> np.ndarray:
    """Where every track truly is (N, P, 3), world frame: the object's rigidly with the
    body, the background's static, the hand's with the hand plus a wiggle; stuck tracks
    stop, dragged ones follow the hand (with a larger wiggle)."""
    N = T_world_body.shape[0]
    n_obj, n_bg, n_hand = q.n_obj, q.n_bg, q.n_hand
    n_drag = fail.n_drag
    world = np.zeros((N, n_obj + n_bg + n_hand, 3))
    phase = rng.uniform(0, 2 * np.pi, (n_hand + n_drag, 3))
    wig_freq = rng.uniform(0.5, 1.5, (n_hand + n_drag, 1))
    t_s = np.arange(N) / fps
    for t in range(N):
        Tb, Th = T_world_body[t], T_world_hand[t]
        world[t, :n_obj] = q.p_obj_b @ Tb[:3, :3].T + Tb[:3, 3]
        world[t, n_obj : n_obj + n_bg] = q.p_bg_w
        wig = noise.hand_wiggle * np.sin(2 * np.pi * wig_freq * t_s[t] + phase)
        world[t, n_obj + n_bg :] = q.p_hand_h @ Th[:3, :3].T + Th[:3, 3] + wig[:n_hand]
    for k, i in enumerate(fail.stuck):
        world[fail.stuck_at[k] :, i] = world[fail.stuck_at[k], i]
    if n_drag:
        drag_at, dragged = fail.drag_at, fail.dragged
        Th0 = T_world_hand[drag_at]
        p_h = (world[drag_at, dragged] - Th0[:3, 3]) @ Th0[:3, :3]
        for t in range(drag_at, N):
            Th = T_world_hand[t]
            wig = (
                noise.hand_wiggle
                * 1.5
                * np.sin(2 * np.pi * wig_freq[n_hand:] * t_s[t] + phase[n_hand:])
            )
            world[t, dragged] = p_h @ Th[:3, :3].T + Th[:3, 3] + wig
    return world


def _ray_cast_visibility(
    camera: Camera,
    bodies: list[Body],
    body_poses: list[np.ndarray],
    manipulated: int,
    T_world_body: np.ndarray,
    T_world_hand: np.ndarray,
    hand_present: np.ndarray,
    hand: Body,
    world: np.ndarray,
) -> np.ndarray:
    """(N, P) whether each track's true point is the first surface its camera ray hits."""
    N, P = world.shape[:2]
    visible = np.zeros((N, P), bool)
    all_bodies = [*bodies, hand]
    for t in range(N):
        poses = list(body_poses)
        poses[manipulated] = T_world_body[t]
        if hand_present[t]:
            visible[t] = _visible(camera, all_bodies, [*poses, T_world_hand[t]], world[t])
        else:
            visible[t] = _visible(camera, bodies, poses, world[t])
    return visible


def _tracker_visibility(
    visible: np.ndarray,
    world: np.ndarray,
    q: _Queries,
    rng: np.random.Generator,
    noise: FlowNoise,
) -> np.ndarray:
    """The tracker's visibility flags (N, P) from the true ``visible`` (changed in place):
    bursts of lost object tracks and a few wrong flags. Hand tracks (the last ``q.n_hand``
    columns) are queried where the hand first shows: ``world`` holds them there before."""
    N, P = visible.shape
    n_obj = q.n_obj
    n_burst = round(noise.burst_fraction * n_obj)
    for i in rng.choice(n_obj, n_burst, replace=False) if n_burst else []:
        start = int(rng.integers(0, N))
        visible[start : start + int(rng.integers(3, 13)), i] = False
    if noise.flag_errors > 0:
        flip = rng.random((N, P)) < noise.flag_errors
        flip[0] = False
        visible ^= flip
    if q.n_hand:  # hand tracks are queried where the hand first shows; invisible before
        hand_cols = np.arange(n_obj + q.n_bg, P)
        for c in hand_cols:
            seen = np.nonzero(visible[:, c])[0]
            if len(seen):
                world[: seen[0], c] = world[seen[0], c]
    return visible


def _tracker_measurements(
    camera: Camera,
    world: np.ndarray,
    visible: np.ndarray,
    rng: np.random.Generator,
    noise: FlowNoise,
) -> tuple[np.ndarray, np.ndarray, DepthError]:
    """The tracker's pixels (N, P, 2) (noise and drift, larger where it cannot see), its
    points (N, P, 3) in the source camera frame at its depth, and the depth error drawn."""
    N, P = visible.shape
    cam = np.stack([camera.world_to_camera(world[t]) for t in range(N)])
    uv = np.stack([camera.project_camera(cam[t]) for t in range(N)])
    if noise.uv_sigma > 0 or noise.uv_drift > 0:
        drift = np.cumsum(rng.normal(0, noise.uv_drift, (N, P, 2)), axis=0)
        jitter = rng.normal(0, noise.uv_sigma, (N, P, 2))
        lost = ~visible
        jitter[lost] *= 4.0  # the tracker guesses where it cannot see
        uv = uv + drift + jitter
    z = cam[..., 2]
    err = draw_depth_error(noise, N, rng)
    zn = (
        gaussian_filter1d(rng.normal(0, 1, (N, P)), 1.0, axis=0) * noise.depth_sigma
        if noise.depth_sigma > 0
        else 0.0
    )
    z_est = err.apply(z) * (1.0 + zn)
    return uv, camera.pixels_to_camera(uv, z_est), err


def _flow_info(roles: np.ndarray, err: DepthError, noise: FlowNoise, n_tracks: int) -> dict:
    """How the flow was made (truth.json ``flow``): every track's role and the depth error."""
    return {
        "roles": "".join(roles.tolist()),
        "role_codes": {
            ROLE_OBJECT: "object",
            ROLE_STUCK: "object track stuck to the background",
            ROLE_DRAGGED: "object track dragged onto the hand",
            ROLE_BACKGROUND: "background",
            ROLE_HAND: "hand",
        },
        "depth_scale": err.scale,
        "depth_shift": err.shift,
        "depth_drift": float(err.gain[-1] - 1.0),
        "depth_model": noise.depth_model or "default",
        "depth_error": err.model,
        "depth_gain_range": [float(err.gain.min()), float(err.gain.max())],
        "tracker": noise.profile,
        "metric": bool(noise.metric),
        "n_tracks": int(n_tracks),
    }


def synthesize_flow(
    camera: Camera,
    bodies: list[Body],
    body_poses: list[np.ndarray],
    frame0: Frame,
    manipulated: int,
    T_world_body: np.ndarray,
    T_world_hand: np.ndarray,
    hand_present: np.ndarray,
    hand: Body,
    grasp_frame: int,
    fps: float,
    rng: np.random.Generator,
    noise: FlowNoise,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The arrays of flow.npz and a description of how they were made (for truth.json).

    ``body_poses`` are the frame-0 poses; body ``manipulated`` follows ``T_world_body``
    (N, 4, 4); the hand follows ``T_world_hand`` where ``hand_present``. ``rng`` is drawn
    in a fixed order (queries, failures, wiggle, lost tracks, pixel noise, depth error,
    depth noise, the track order), so a seed gives the same flow.
    """
    q = _query_points(frame0, manipulated, T_world_body[0], hand, rng, noise)
    fail = _track_failures(q, T_world_body, T_world_hand, grasp_frame, rng, noise)
    world = _world_tracks(q, fail, T_world_body, T_world_hand, fps, rng, noise)
    visible = _ray_cast_visibility(
        camera,
        bodies,
        body_poses,
        manipulated,
        T_world_body,
        T_world_hand,
        hand_present,
        hand,
        world,
    )
    visible = _tracker_visibility(visible, world, q, rng, noise)
    uv, points, err = _tracker_measurements(camera, world, visible, rng, noise)
    P = world.shape[1]
    perm = rng.permutation(P)
    arrays = {
        "uv": uv[:, perm].astype(np.float32),
        "points": points[:, perm].astype(np.float32),
        "visible": visible[:, perm],
        "fps": np.float64(fps),
        "metric": np.bool_(noise.metric),
    }
    return arrays, _flow_info(fail.roles[perm], err, noise, P)
