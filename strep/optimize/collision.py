"""Sphere model of the Panda links for self-collision and table terms.

Exact meshes are too slow inside a sequential QP, so each link's collision geometry
(the URDF collision meshes and finger boxes, read through Pinocchio/coal) is covered by
a few spheres: the link's points are split into slabs along their principal axis and
each slab gets the smallest axis-box-centred sphere containing it, so the union of the
spheres contains the whole collision geometry (conservative).

Sphere centres are stored in the frame of the link's parent *joint* (Pinocchio
``oMi``), metres. Pairs checked for self-collision are all sphere pairs of two different
links whose link pair is not disabled in the SRDF (``disable_collisions``); the two
fingers count as links of their own. Built once per process (cached).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from strep.optimize.robot import PandaModel

#: Spheres per link (more for long links).
SPHERES_PER_LINK = {
    "panda_link0": 3,
    "panda_link1": 3,
    "panda_link2": 3,
    "panda_link3": 3,
    "panda_link4": 3,
    "panda_link5": 4,
    "panda_link6": 3,
    "panda_link7": 2,
    "panda_hand": 3,
    "panda_leftfinger": 1,
    "panda_rightfinger": 1,
}
#: Links that never leave the base and are exempt from the table term.
BASE_LINKS = frozenset({"panda_link0", "panda_link1"})
#: Links that approach the table when grasping an object lying on it.
GRIPPER_LINKS = frozenset({"panda_hand", "panda_leftfinger", "panda_rightfinger"})


@dataclass(frozen=True)
class SphereModel:
    """Spheres covering the links.

    ``link`` (S,) link name per sphere; ``joint`` (S,) int Pinocchio parent joint (1..7,
    0 = fixed to the base); ``center_joint`` (S, 3) centre in the parent joint frame, m;
    ``radius`` (S,) m; ``pairs`` (P, 2) int sphere indices checked for self-collision.
    """

    link: tuple[str, ...]
    joint: np.ndarray
    center_joint: np.ndarray
    radius: np.ndarray
    pairs: np.ndarray

    @property
    def n_spheres(self) -> int:
        return int(self.radius.shape[0])

    def link_pair_name(self, pair_index: int) -> str:
        a, b = self.pairs[pair_index]
        return f"{self.link[a]}/{self.link[b]}"


def _cover_with_spheres(points: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n spheres whose union contains every point (S,3 centres, S radii)."""
    mean = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - mean, full_matrices=False)
    axis = vt[0]
    s = (points - mean) @ axis
    edges = np.linspace(s.min(), s.max(), n + 1)
    centres, radii = [], []
    for i in range(n):
        sel = (s >= edges[i]) & (s <= edges[i + 1])
        slab = points[sel]
        if slab.shape[0] == 0:
            continue
        c = 0.5 * (slab.min(axis=0) + slab.max(axis=0))
        centres.append(c)
        radii.append(float(np.max(np.linalg.norm(slab - c, axis=1))))
    return np.array(centres), np.array(radii)


def disabled_pairs(srdf_path: str) -> set[frozenset[str]]:
    """Link pairs the SRDF excludes from collision checking."""
    root = ET.parse(srdf_path).getroot()
    return {
        frozenset((e.attrib["link1"], e.attrib["link2"])) for e in root.iter("disable_collisions")
    }


@lru_cache(maxsize=1)
def _sphere_model_cached(urdf: str, srdf: str, package_root: str) -> SphereModel:
    import pinocchio as pin

    from strep.optimize.robot import load_panda

    panda = load_panda()
    model = panda.model
    geom = pin.buildGeomFromUrdf(model, urdf, pin.COLLISION, package_dirs=[package_root])
    points_by_link: dict[str, list[np.ndarray]] = {}
    joint_by_link: dict[str, int] = {}
    for obj in geom.geometryObjects:
        link = model.frames[obj.parentFrame].name
        g = obj.geometry
        if hasattr(g, "halfSide"):
            h = np.asarray(g.halfSide)
            grid = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T
            local = grid * h
        else:
            local = np.asarray(g.vertices(), dtype=float)
        R, t = np.asarray(obj.placement.rotation), np.asarray(obj.placement.translation)
        points_by_link.setdefault(link, []).append(local @ R.T + t)
        joint_by_link[link] = int(obj.parentJoint)
    links, joints, centres, radii = [], [], [], []
    for link, n in SPHERES_PER_LINK.items():
        if link not in points_by_link:
            continue
        c, r = _cover_with_spheres(np.vstack(points_by_link[link]), n)
        links += [link] * len(r)
        joints += [joint_by_link[link]] * len(r)
        centres.append(c)
        radii.append(r)
    off = disabled_pairs(srdf)
    pairs = [
        (i, j)
        for i in range(len(links))
        for j in range(i + 1, len(links))
        if links[i] != links[j] and frozenset((links[i], links[j])) not in off
    ]
    return SphereModel(
        link=tuple(links),
        joint=np.array(joints, dtype=int),
        center_joint=np.vstack(centres),
        radius=np.concatenate(radii),
        pairs=np.array(pairs, dtype=int).reshape(-1, 2),
    )


def load_sphere_model(panda: PandaModel) -> SphereModel:
    """The (cached) sphere model of ``panda``'s links and its self-collision pairs."""
    return _sphere_model_cached(
        str(panda.urdf_path), str(panda.srdf_path), str(panda.package_dir.parent.parent)
    )


def sphere_centers_world(model: SphereModel, oMi: np.ndarray) -> np.ndarray:
    """(T, S, 3) sphere centres in the world from joint poses ``oMi`` (T, 8, 4, 4)."""
    M = oMi[:, model.joint]  # (T, S, 4, 4)
    R, p = M[..., :3, :3], M[..., :3, 3]
    return (R @ model.center_joint[:, :, None])[..., 0] + p
