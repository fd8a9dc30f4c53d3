"""Rigid bodies of the synthetic world: primitive parts, their meshes and normals.

A :class:`Body` is a named rigid object (bottle, plate, drawer, door, hand, table)
made of primitive :class:`Part` s (box, cylinder, sphere, ellipsoid) placed in the
body frame. Poses are ``T_world_body`` (4, 4). The same primitive description is
written to ``truth.json`` so the benchmark can rebuild collision geometry (e.g. MuJoCo
geoms) without meshes. Box ``size`` is the full extent (x, y, z); cylinder ``size`` is
(radius, height) with its axis along the part z; sphere (radius,); ellipsoid radii
(x, y, z). Every primitive is centred at its part frame origin. Metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

from strep.world.texture import Texture

Shape = Literal["box", "cylinder", "sphere", "ellipsoid"]


def make_T(
    position: tuple[float, float, float] | np.ndarray = (0, 0, 0),
    *,
    yaw: float = 0.0,
    R: np.ndarray | None = None,
) -> np.ndarray:
    """(4, 4) transform from a position [m] and a rotation (yaw about z [rad] or matrix)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    else:
        c, s = np.cos(yaw), np.sin(yaw)
        T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = position
    return T


@dataclass(frozen=True)
class Part:
    """A primitive in its body's frame, with a solid texture evaluated in the body frame."""

    name: str
    shape: Shape
    size: tuple[float, ...]
    texture: Texture
    T_body_part: np.ndarray = field(default_factory=lambda: np.eye(4))

    def mesh_vertices_triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (V, 3) in the BODY frame and triangles (F, 3) of the part's mesh."""
        from strep._open3d import o3d

        g = o3d.geometry.TriangleMesh
        if self.shape == "box":
            sx, sy, sz = self.size
            mesh = g.create_box(sx, sy, sz)
            mesh.translate((-sx / 2, -sy / 2, -sz / 2))
        elif self.shape == "cylinder":
            r, h = self.size
            mesh = g.create_cylinder(r, h, resolution=max(24, int(r * 1200)), split=2)
        elif self.shape == "sphere":
            mesh = g.create_sphere(self.size[0], resolution=30)
        elif self.shape == "ellipsoid":
            mesh = g.create_sphere(1.0, resolution=30)
            mesh.scale(1.0, center=(0, 0, 0))
            v = np.asarray(mesh.vertices) * np.asarray(self.size)
            mesh.vertices = o3d.utility.Vector3dVector(v)
        else:  # pragma: no cover - Literal guards this
            raise ValueError(f"unknown shape {self.shape}")
        v = np.asarray(mesh.vertices)
        v = v @ self.T_body_part[:3, :3].T + self.T_body_part[:3, 3]
        return v, np.asarray(mesh.triangles)

    def normals_body(self, points_body: np.ndarray, face_normals_body: np.ndarray) -> np.ndarray:
        """Analytic outward normals (M, 3) in the body frame at points on the part surface."""
        R, t = self.T_body_part[:3, :3], self.T_body_part[:3, 3]
        p = (points_body - t) @ R
        if self.shape == "box":
            return face_normals_body
        if self.shape == "sphere":
            n = p
        elif self.shape == "ellipsoid":
            n = p / np.asarray(self.size) ** 2
        else:  # cylinder: caps keep the face normal, the side is radial
            n = np.concatenate([p[:, :2], np.zeros((p.shape[0], 1))], axis=1)
            cap = np.abs(face_normals_body @ R[:, 2]) > 0.9
            n_body = n @ R.T
            n_body /= np.maximum(np.linalg.norm(n_body, axis=1, keepdims=True), 1e-12)
            n_body[cap] = face_normals_body[cap]
            return n_body
        n_body = n @ R.T
        return n_body / np.maximum(np.linalg.norm(n_body, axis=1, keepdims=True), 1e-12)


@dataclass(frozen=True)
class Body:
    """A named rigid body: ``label`` is what a person (or VLM) would call it."""

    name: str
    label: str
    parts: tuple[Part, ...]
    #: static scenery whose per-pixel shading inputs may be cached across renders
    cacheable: bool = False

    @cached_property
    def meshes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per part: vertices (V, 3) in the body frame and triangles (F, 3)."""
        return [p.mesh_vertices_triangles() for p in self.parts]

    def surface_samples(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points (n, 3) sampled uniformly on the body's mesh surface, body frame."""
        tris = []
        for v, f in self.meshes:
            tris.append(v[f])
        allt = np.concatenate(tris)
        area = 0.5 * np.linalg.norm(
            np.cross(allt[:, 1] - allt[:, 0], allt[:, 2] - allt[:, 0]), axis=1
        )
        idx = rng.choice(len(allt), size=n, p=area / area.sum())
        a, b = rng.random(n), rng.random(n)
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        t = allt[idx]
        return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
