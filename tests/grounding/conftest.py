"""Synthetic RGB-D scenes for the grounding tests, raycast with open3d.

A textured table (top at z = 0) with textured bodies on it, seen by a pinhole
``Camera``; depth gets realistic damage: noise growing with range, random dropout,
small hole blobs, dropped and flying pixels at depth edges, 1 mm quantisation (the
scene is written with ``write_scene`` and read back with ``load_scene``). The truth
(body id and exact world point per pixel) is kept beside each scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

from strep._open3d import o3d
from strep.scene import Camera, Scene, load_scene, write_scene


@dataclass(frozen=True)
class Noise:
    """Depth damage: sigma(z) = sigma0 + k z^2 [m], dropout fraction, hole blobs, edge damage."""

    sigma0: float = 0.0008
    k: float = 0.0012
    dropout: float = 0.02
    blobs: int = 8
    edge_drop: float = 0.5
    edge_flying: float = 0.2
    rgb_sigma: float = 2.0


DEFAULT_NOISE = Noise()
NO_NOISE = Noise(0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0)


@dataclass
class Body:
    """A rigid body: mesh in its own frame (centred), pose, texture seed and cell size [m]."""

    name: str
    mesh: object
    T_world_body: np.ndarray
    seed: int
    cell: float = 0.012


@dataclass
class Rendered:
    """A scene with its truth: ``body`` (H, W) int index into ``bodies`` (-1 = none)."""

    scene: Scene
    bodies: list[Body]
    body: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    extra: dict = field(default_factory=dict)

    def mask(self, name: str) -> np.ndarray:
        idx = [b.name for b in self.bodies].index(name)
        return self.body == idx

    def body_by_name(self, name: str) -> Body:
        return next(b for b in self.bodies if b.name == name)

    def box_of(self, name: str, pad: int = 8) -> list[int]:
        vv, uu = np.nonzero(self.mask(name))
        return [int(uu.min()) - pad, int(vv.min()) - pad, int(uu.max()) + pad, int(vv.max()) + pad]

    def pixel_of(self, p_world: np.ndarray) -> list[int]:
        uv = self.scene.camera.project_world(np.asarray(p_world, float))
        return [round(float(uv[0])), round(float(uv[1]))]


def pose(xyz, rpy_deg=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return T


def box_mesh(sx: float, sy: float, sz: float):
    m = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
    m.translate((-sx / 2, -sy / 2, -sz / 2))
    return m


def cylinder_mesh(r: float, h: float):
    return o3d.geometry.TriangleMesh.create_cylinder(r, h, resolution=64)


def look_at(eye, target, *, width=640, height=480, f=560.0) -> Camera:
    return Camera.looking_at(eye, target, width=width, height=height, fx=f)


def table_body() -> Body:
    return Body("table", box_mesh(1.6, 1.6, 0.04), pose((0.5, 0.0, -0.02)), seed=1, cell=0.03)


def _texture(body: Body, local: np.ndarray) -> np.ndarray:
    """Value-noise colours (N, 3) in [0, 1] at body-local points, two octaves."""
    rng = np.random.default_rng(body.seed)
    lo = np.asarray(body.mesh.get_min_bound()) - 2 * body.cell
    hi = np.asarray(body.mesh.get_max_bound()) + 2 * body.cell
    out = np.zeros((len(local), 3))
    base = rng.uniform(0.25, 0.75, 3)
    for octave, weight in ((1.0, 0.7), (0.4, 0.3)):
        cell = body.cell * octave
        dims = np.ceil((hi - lo) / cell).astype(int) + 2
        grid = rng.uniform(-1.0, 1.0, (3, *dims))
        coords = ((local - lo) / cell).T
        for c in range(3):
            out[:, c] += weight * map_coordinates(grid[c], coords, order=1, mode="nearest")
    return np.clip(base + 0.45 * out, 0.0, 1.0)


def render(
    bodies: list[Body], camera: Camera, path: Path, *, noise: Noise = DEFAULT_NOISE, seed: int = 0
) -> Rendered:
    rc = o3d.t.geometry.RaycastingScene()
    for b in bodies:
        m = o3d.geometry.TriangleMesh(b.mesh)
        m.transform(b.T_world_body)
        rc.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m))
    h, w = camera.height, camera.width
    v, u = np.mgrid[0:h, 0:w].astype(float)
    d_cam = np.stack(
        [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1
    )
    T = camera.T_wc
    d_world = d_cam @ T[:3, :3].T
    origins = np.broadcast_to(T[:3, 3], d_world.shape)
    rays = np.concatenate([origins, d_world], -1).astype(np.float32)
    hit = rc.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy().astype(float)
    gid = hit["geometry_ids"].numpy().astype(np.int64)
    nrm = hit["primitive_normals"].numpy().astype(float)
    ok = np.isfinite(t)
    body = np.where(ok, gid, -1)
    depth = np.where(ok, t, 0.0)  # ray z-component is 1 in the camera, so t = depth
    points = np.where(ok[..., None], origins + t[..., None] * d_world, np.nan)
    rgb = np.zeros((h, w, 3))
    light = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])
    for i, b in enumerate(bodies):
        sel = body == i
        if not sel.any():
            continue
        Tb = b.T_world_body
        local = (points[sel] - Tb[:3, 3]) @ Tb[:3, :3]
        shade = 0.45 + 0.55 * np.abs(nrm[sel] @ light)
        rgb[sel] = _texture(b, local) * shade[:, None]
    rng = np.random.default_rng(seed)
    z = depth.copy()
    valid = z > 0
    sigma = noise.sigma0 + noise.k * z**2
    z = np.where(valid, z + rng.normal(0.0, 1.0, z.shape) * sigma, 0.0)
    # edge damage: pixels next to a jump of > 2 cm
    edge = np.zeros_like(valid)
    for axis in (0, 1):
        diff = np.abs(np.diff(depth, axis=axis)) > 0.02
        if axis == 0:
            edge[1:] |= diff
            edge[:-1] |= diff
        else:
            edge[:, 1:] |= diff
            edge[:, :-1] |= diff
    r = rng.uniform(size=z.shape)
    flying = edge & (r < noise.edge_flying)
    far = np.maximum.reduce([np.roll(depth, s, a) for s in (1, -1) for a in (0, 1)])
    z = np.where(flying, z + rng.uniform(0.2, 0.8, z.shape) * (far - depth), z)
    z = np.where(
        edge & (r >= noise.edge_flying) & (r < noise.edge_flying + noise.edge_drop), 0.0, z
    )
    z = np.where(rng.uniform(size=z.shape) < noise.dropout, 0.0, z)
    for _ in range(noise.blobs):
        cu, cv, rad = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(2, 5)
        z[(u - cu) ** 2 + (v - cv) ** 2 < rad**2] = 0.0
    rgb8 = np.clip(rgb * 255 + rng.normal(0, noise.rgb_sigma, rgb.shape), 0, 255).astype(np.uint8)
    write_scene(path, rgb8, z, camera)
    return Rendered(load_scene(path), bodies, body, points, nrm)


# --------------------------------------------------------------------------- fixtures

SRC_EYE, DEP_EYE = (1.25, 0.0, 0.70), (1.2, 0.18, 0.75)
LOOK = (0.5, 0.0, 0.05)


def tabletop_bodies(box_pose: np.ndarray, bottle_pose: np.ndarray) -> list[Body]:
    return [
        table_body(),
        Body("box", box_mesh(0.07, 0.05, 0.10), box_pose, seed=11),
        Body("bottle", cylinder_mesh(0.032, 0.18), bottle_pose, seed=12),
        Body("ramp", box_mesh(0.16, 0.14, 0.03), pose((0.42, -0.22, 0.04), (25.0, 10.0, 0.0)), 13),
        Body("cabinet", box_mesh(0.14, 0.22, 0.16), pose((0.35, 0.26, 0.08), (0, 0, -20.0)), 14),
        Body("wide", box_mesh(0.12, 0.12, 0.05), pose((0.68, 0.22, 0.025), (0, 0, 10.0)), 15),
    ]


SRC_BOX = pose((0.55, 0.06, 0.05), (0, 0, 20.0))
DEP_BOX = pose((0.50, -0.04, 0.05), (0, 0, 55.0))
SRC_BOTTLE = pose((0.62, -0.12, 0.09))
DEP_BOTTLE = pose((0.66, -0.02, 0.09))


@pytest.fixture(scope="session")
def tabletop(tmp_path_factory) -> dict[str, Rendered]:
    """Source and deployment renderings of the same table top, the box and bottle moved."""
    root = tmp_path_factory.mktemp("grounding_scenes")
    src = render(
        tabletop_bodies(SRC_BOX, SRC_BOTTLE), look_at(SRC_EYE, LOOK), root / "source", seed=1
    )
    dep = render(
        tabletop_bodies(DEP_BOX, DEP_BOTTLE), look_at(DEP_EYE, LOOK), root / "deploy", seed=2
    )
    return {"source": src, "deploy": dep}


@pytest.fixture(scope="session")
def cabinet_door(tmp_path_factory) -> Rendered:
    """A cabinet with a door slab standing 2 cm proud of its front and a handle on it."""
    root = tmp_path_factory.mktemp("grounding_door")
    T_cab = pose((0.45, 0.0, 0.12), (0, 0, 15.0))
    R = T_cab[:3, :3]
    front = T_cab[:3, 3] + R @ [0.13, 0.0, 0.0]  # cabinet front face centre (x = +0.13)
    door = pose(front + R @ [0.01, 0.0, 0.0], (0, 0, 15.0))
    handle = pose(front + R @ [0.035, 0.06, 0.0], (0, 0, 15.0))
    bodies = [
        table_body(),
        Body("cabinet", box_mesh(0.26, 0.34, 0.24), T_cab, seed=21),
        Body("door", box_mesh(0.02, 0.24, 0.18), door, seed=22),
        Body("handle", box_mesh(0.03, 0.015, 0.10), handle, seed=23),
    ]
    return render(bodies, look_at(SRC_EYE, LOOK), root / "scene", seed=5)
