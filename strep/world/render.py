"""RGB-D rendering of the synthetic world with open3d's RaycastingScene.

One ray per pixel centre from a pinhole :class:`~strep.scene.Camera` (SPEC section 3:
camera x right, y down, z forward). Ray directions are ``R_world_camera @ [(u-cx)/fx,
(v-cy)/fy, 1]`` so the hit parameter is the depth along the optical axis. Colour is
Lambertian shading of each part's solid-texture albedo under a key light plus ambient;
:func:`sensor_depth` turns the exact depth into a D435-like measurement (noise growing
with distance squared, dropouts at depth edges, grazing angles and dark surfaces).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from strep.scene import Camera
from strep.world.bodies import Body

#: Key light direction (world, towards the light) and ambient share of the shading.
LIGHT_DIR = np.array([0.35, -0.25, 1.0]) / np.linalg.norm([0.35, -0.25, 1.0])
AMBIENT = 0.38


def look_at_camera(
    eye: tuple[float, float, float],
    target: tuple[float, float, float],
    *,
    width: int = 640,
    height: int = 480,
    fx: float = 605.2,
    fy: float = 604.8,
    cx: float = 320.6,
    cy: float = 241.3,
    depth_scale: float = 0.001,
) -> Camera:
    """A D435-like camera at ``eye`` looking at ``target`` (world, metres), image x level."""
    return Camera.looking_at(
        eye,
        target,
        width=width,
        height=height,
        fx=fx,
        fy=fy,
        cx=cx,
        cy=cy,
        depth_scale=depth_scale,
        decimals=12,
    )


def default_camera() -> Camera:
    """The world's fixed camera: at (1.05, -0.38, 0.66), across the table from the robot and
    to its right, looking at the workspace centre (fixture fronts face -y, towards it)."""
    return look_at_camera((1.05, -0.38, 0.66), (0.50, 0.04, 0.06))


@dataclass(frozen=True)
class Frame:
    """One rendered frame. ``depth`` exact depth along the optical axis [m], 0 = miss;
    ``label`` index into the rendered body list (-1 = miss); ``points`` world hit points
    (H, W, 3) (NaN where missed); ``normal`` world unit normals; ``albedo`` and ``rgb``
    float in [0, 1]; ``cos_incidence`` |n . ray| (0 where missed);
    ``geometry`` the ray caster's geometry id per pixel (-1 = miss)."""

    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    points: np.ndarray
    normal: np.ndarray
    albedo: np.ndarray
    cos_incidence: np.ndarray
    geometry: np.ndarray

    def mask(self, index: int) -> np.ndarray:
        return self.label == index


def camera_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and world ray directions (H, W, 3) with unit optical-axis component."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(float)
    d_cam = np.stack(
        [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1
    )
    T = camera.T_wc
    return T[:3, 3].copy(), d_cam @ T[:3, :3].T


def build_raycaster(
    bodies: list[Body], poses: list[np.ndarray]
) -> tuple[Any, list[tuple[int, int]]]:
    """A RaycastingScene of the bodies at ``poses`` (T_world_body); geometry id -> (body, part)."""
    from strep._open3d import o3d

    scene = o3d.t.geometry.RaycastingScene()
    ids: list[tuple[int, int]] = []
    for bi, (body, T) in enumerate(zip(bodies, poses, strict=True)):
        for pi, (v, f) in enumerate(body.meshes):
            vw = v @ T[:3, :3].T + T[:3, 3]
            gid = scene.add_triangles(
                o3d.core.Tensor(vw.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32))
            )
            assert gid == len(ids)
            ids.append((bi, pi))
    return scene, ids


_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_CACHE_SIZE = 12


def _part_cache(
    camera: Camera, body: Body, index: int, T: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Albedo (without drawn marks) and normal (H, W, 3) of one static part rendered alone.

    Wherever that part is the first hit of a pixel in any render with the same camera
    and pose, the hit point is the same, so its shading inputs can be looked up.
    """
    part = body.parts[index]
    part = replace(part, texture=replace(part.texture, marks=()))  # marks are painted after
    key = (camera.model_dump_json(), body.name, index, part.texture, np.asarray(T).tobytes())
    if key in _CACHE:
        return _CACHE[key]
    alone = Body(body.name, body.label, (part,))
    f = render(camera, [alone], [T])
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (f.albedo, f.normal)
    return _CACHE[key]


def _shade_inputs(
    camera: Camera,
    bodies: list[Body],
    poses: list[np.ndarray],
    ids: list[tuple[int, int]],
    gid_flat: np.ndarray,
    points: np.ndarray,
    fn: np.ndarray,
    reuse: Frame | None,
    static: tuple[int, ...],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Label (H, W), world normal and albedo (H, W, 3) of every hit pixel, part by part.

    ``gid_flat`` (H, W) the geometry id hit (-1 = miss), ``points`` (H, W, 3) the world
    hit points, ``fn`` (H, W, 3) the hit triangles' world normals; cacheable bodies are
    looked up in their part cache, the ``static`` ones copied from ``reuse`` where the
    same part is hit, the rest evaluated in each part's body frame.
    """
    H, W = camera.height, camera.width
    label = np.full((H, W), -1, dtype=np.int64)
    normal = np.zeros((H, W, 3))
    albedo = np.zeros((H, W, 3))
    for g, (bi, pi) in enumerate(ids):
        sel = gid_flat == g
        if not sel.any():
            continue
        if bodies[bi].cacheable:
            c_albedo, c_normal = _part_cache(camera, bodies[bi], pi, poses[bi])
            normal[sel] = c_normal[sel]
            part = bodies[bi].parts[pi]
            if part.texture.marks:
                T = poses[bi]
                pb = (points[sel] - T[:3, 3]) @ T[:3, :3]
                albedo[sel] = part.texture.apply_marks(pb, c_albedo[sel].copy())
            else:
                albedo[sel] = c_albedo[sel]
            label[sel] = bi
            continue
        if reuse is not None and bi in static:
            same = sel & (reuse.geometry == g)
            normal[same] = reuse.normal[same]
            albedo[same] = reuse.albedo[same]
            label[same] = bi
            sel = sel & ~same
            if not sel.any():
                continue
        T = poses[bi]
        part = bodies[bi].parts[pi]
        pw = points[sel]
        pb = (pw - T[:3, 3]) @ T[:3, :3]
        fb = fn[sel] @ T[:3, :3]
        nb = part.normals_body(pb, fb)
        normal[sel] = nb @ T[:3, :3].T
        albedo[sel] = part.texture.albedo(pb)
        label[sel] = bi
    return label, normal, albedo


def render(
    camera: Camera,
    bodies: list[Body],
    poses: list[np.ndarray],
    *,
    reuse: Frame | None = None,
    static: tuple[int, ...] = (),
) -> Frame:
    """Render the bodies at ``poses`` (T_world_body each) into an exact RGB-D frame.

    ``reuse``: an earlier frame of the same camera in which the bodies ``static`` had the
    same poses and geometry ids; their shading inputs are copied where the same part is
    hit again (video keyframes re-texture only what moved).
    """
    from strep._open3d import o3d

    scene, ids = build_raycaster(bodies, poses)
    origin, dirs = camera_rays(camera)
    rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], -1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))  # type: ignore[attr-defined]
    t = hit["t_hit"].numpy().astype(float)
    gid = hit["geometry_ids"].numpy().astype(np.int64)
    fn = hit["primitive_normals"].numpy().astype(float)
    ok = np.isfinite(t) & (gid != o3d.t.geometry.RaycastingScene.INVALID_ID)
    depth = np.where(ok, t, 0.0)
    points = np.where(ok[..., None], origin + dirs * np.where(ok, t, 0.0)[..., None], np.nan)
    gid_flat = np.where(ok, gid, -1)
    label, normal, albedo = _shade_inputs(
        camera, bodies, poses, ids, gid_flat, points, fn, reuse, static
    )
    ray_unit = dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
    # make normals face the camera (thin parts are hit from either side)
    facing = np.sum(normal * ray_unit, -1)
    normal = np.where((facing > 0)[..., None], -normal, normal)
    cos_inc = np.where(ok, np.abs(facing), 0.0)
    lambert = np.clip(normal @ LIGHT_DIR, 0.0, 1.0)
    shade = AMBIENT + (1.0 - AMBIENT) * lambert
    background = np.array([0.16, 0.17, 0.19])
    rgb = np.where(ok[..., None], albedo * shade[..., None], background)
    return Frame(
        rgb=np.clip(rgb, 0.0, 1.0),
        depth=depth,
        label=label,
        points=points,
        normal=normal,
        albedo=albedo,
        cos_incidence=cos_inc,
        geometry=gid_flat,
    )


def to_uint8(
    rgb: np.ndarray, rng: np.random.Generator | None = None, *, sigma: float = 0.0
) -> np.ndarray:
    """Float RGB [0, 1] -> uint8, with optional Gaussian sensor noise (std in [0, 1] units)."""
    img = np.asarray(rgb, float)
    if rng is not None and sigma > 0:
        img = img + rng.normal(0.0, sigma, img.shape)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


#: |cos| of the incidence below which the sensor sees a surface at a grazing angle (and
#: drops most of its readings there, :func:`sensor_depth`).
GRAZING_COS = 0.2


def sensor_depth(
    frame: Frame,
    rng: np.random.Generator,
    *,
    sigma_at_1m: float = 0.0015,
    edge_jump: float = 0.015,
    edge_dropout: float = 0.55,
    grazing_cos: float = GRAZING_COS,
    grazing_dropout: float = 0.85,
    dark_luminance: float = 0.12,
    dark_dropout: float = 0.6,
    speckle: float = 0.003,
    max_range: float = 3.0,
    enabled: bool = True,
) -> np.ndarray:
    """A D435-like measured depth [m] (H, W), 0 = no reading, from an exact frame.

    Noise std ``sigma_at_1m * z^2`` (stereo depth error grows with distance squared)
    plus a smooth low-frequency offset; readings drop out at depth discontinuities
    (neighbour jump > ``edge_jump``), at grazing incidence (|cos| < ``grazing_cos``), on
    dark surfaces (albedo luminance < ``dark_luminance``) and at random speckles.
    Quantisation to ``depth_scale`` happens when the scene is written.
    """
    z = frame.depth.copy()
    ok = z > 0
    if not enabled:
        return np.where(ok, z, 0.0)
    H, W = z.shape
    noise = rng.normal(0.0, 1.0, z.shape) * sigma_at_1m * z**2
    # smooth offset: coarse grid noise upsampled (about 0.3 sigma)
    coarse = rng.normal(0.0, 0.3 * sigma_at_1m, (H // 40 + 2, W // 40 + 2))
    import cv2

    low = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC)
    zm = z + noise + low * z**2
    drop = np.zeros_like(ok)
    zp = np.pad(np.where(ok, z, 10.0), 1, mode="edge")
    jump = np.zeros_like(z)
    for dv, du in ((0, 1), (1, 0), (2, 1), (1, 2)):
        jump = np.maximum(jump, np.abs(zp[dv : dv + H, du : du + W] - np.where(ok, z, 10.0)))
    drop |= (jump > edge_jump) & (rng.random(z.shape) < edge_dropout)
    drop |= (frame.cos_incidence < grazing_cos) & (rng.random(z.shape) < grazing_dropout)
    lum = frame.albedo @ np.array([0.299, 0.587, 0.114])
    drop |= (lum < dark_luminance) & (rng.random(z.shape) < dark_dropout)
    drop |= rng.random(z.shape) < speckle
    keep = ok & ~drop & (zm > 0.1) & (zm < max_range)
    return np.where(keep, zm, 0.0)
