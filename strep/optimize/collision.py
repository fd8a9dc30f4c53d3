"""Sphere model of the arm's links for self-collision and table terms.

Exact meshes are too slow inside a sequential QP, so each link's collision geometry
(the URDF collision meshes and boxes, plus the description's gripper pad boxes, read
through Pinocchio/coal) is covered by a few spheres: the link's points are split into
slabs along their principal axis and each slab gets the smallest axis-box-centred sphere
containing it, so the union of the spheres contains the whole collision geometry
(conservative). How many spheres each link gets, and which links are base links, is the
robot description's ``collision`` section.

Sphere centres are stored in the frame of the link's parent *joint* (Pinocchio
``oMi``), metres. Pairs checked for self-collision are all sphere pairs of two different
links whose link pair is not disabled (the SRDF's ``disable_collisions``, or adjacent
links when there is no SRDF, plus the description's ``disabled_pairs``); fingers and pads
count as links of their own. Built once per process and robot (cached).
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from strep.optimize.robot import RobotModel

if TYPE_CHECKING:
    from strep.robots.description import RobotDescription

#: The Panda's base links (exempt from the table term); other robots: their description.
BASE_LINKS = frozenset({"panda_link0", "panda_link1"})
#: The Panda's gripper links (may touch the table); other robots: their description.
GRIPPER_LINKS = frozenset({"panda_hand", "panda_leftfinger", "panda_rightfinger"})


@dataclass(frozen=True)
class SphereModel:
    """Spheres covering the links.

    ``link`` (S,) link name per sphere; ``joint`` (S,) int Pinocchio parent joint (1..nj,
    0 = fixed to the base); ``center_joint`` (S, 3) centre in the parent joint frame, m;
    ``radius`` (S,) m; ``pairs`` (P, 2) int sphere indices checked for self-collision;
    ``base_links`` exempt from the table term, ``gripper_links`` allowed to touch it.
    """

    link: tuple[str, ...]
    joint: np.ndarray
    center_joint: np.ndarray
    radius: np.ndarray
    pairs: np.ndarray
    base_links: frozenset[str] = field(default=BASE_LINKS)
    gripper_links: frozenset[str] = field(default=GRIPPER_LINKS)

    @property
    def n_spheres(self) -> int:
        return int(self.radius.shape[0])

    def link_pair_name(self, pair_index: int) -> str:
        a, b = self.pairs[pair_index]
        return f"{self.link[a]}/{self.link[b]}"

    @functools.cached_property
    def link_balls(self) -> LinkBalls:
        """One ball per link holding all its spheres (:class:`LinkBalls`)."""
        names = sorted(set(self.link))
        of = np.array([names.index(name) for name in self.link], int)
        joint = np.zeros(len(names), int)
        centre = np.zeros((len(names), 3))
        radius = np.zeros(len(names))
        for i in range(len(names)):
            k = np.nonzero(of == i)[0]
            joint[i] = self.joint[k[0]]
            if np.any(self.joint[k] != joint[i]):  # not rigid: no ball, never culled
                radius[i] = np.inf
                continue
            c = self.center_joint[k]
            centre[i] = 0.5 * (c.min(axis=0) + c.max(axis=0))
            radius[i] = np.max(np.linalg.norm(c - centre[i], axis=1) + self.radius[k])
        pair_links = np.stack([of[self.pairs[:, 0]], of[self.pairs[:, 1]]], axis=1)
        links, pair_of = np.unique(pair_links.reshape(-1, 2), axis=0, return_inverse=True)
        return LinkBalls(joint, centre, radius, links.reshape(-1, 2), pair_of.reshape(-1))


@dataclass(frozen=True)
class LinkBalls:
    """Per link a ball holding its spheres: ``joint`` (L,) the Pinocchio joint carrying
    it, ``centre`` (L, 3) in that joint's frame and ``radius`` (L,), m (inf: the link's
    spheres are on several joints); ``links`` (LP, 2) the link pairs the sphere pairs
    join, ``pair_of`` (P,) each sphere pair's link pair."""

    joint: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    links: np.ndarray
    pair_of: np.ndarray

    @functools.cached_property
    def _homogeneous(self) -> np.ndarray:
        """(L, 4) the ball centres in homogeneous coordinates (joint frames, m)."""
        return np.concatenate([self.centre, np.ones((self.centre.shape[0], 1))], axis=1)

    def open_pairs(self, oMi: np.ndarray, d_safe: float) -> np.ndarray:
        """(T, P) bool: the sphere pairs that may be closer than ``d_safe`` at each knot
        of joint poses ``oMi`` (T, nj + 1, 4, 4). A pair is left out where its links'
        balls are more than ``d_safe`` apart: |c_a - c_b| - r_a - r_b >= |o_A - o_B| -
        R_A - R_B for spheres a, b in balls A, B (1e-9 m slack for rounding: the ball
        centres are one einsum, not a matrix product per link and knot)."""
        # (3, T, L) ball centres: sum_j M[i, j] c_j + M[i, 3], c the homogeneous centre
        o = np.einsum("tlij,lj->itl", oMi[:, self.joint, :3], self._homogeneous)
        a, b = self.links[:, 0], self.links[:, 1]
        dx, dy, dz = o[:, :, a] - o[:, :, b]
        gap = np.sqrt(dx * dx + dy * dy + dz * dz) - (self.radius[a] + self.radius[b])
        return ~(gap > d_safe + 1e-9)[:, self.pair_of]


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


def adjacent_link_pairs(model: Any) -> set[frozenset[str]]:
    """Pairs of links joined by one joint (parent body, child body) of a Pinocchio model,
    and links fixed to the same joint: the pairs an SRDF would disable first."""
    import pinocchio as pin

    body = pin.FrameType.BODY
    links_of: dict[int, list[str]] = {}
    for f in model.frames:
        if f.type == body:
            links_of.setdefault(int(f.parentJoint), []).append(f.name)
    out: set[frozenset[str]] = set()
    for j in range(model.njoints):
        own = links_of.get(j, [])
        parent = links_of.get(int(model.parents[j]), []) if j > 0 else []
        out |= {frozenset((a, b)) for a in own for b in own + parent if a != b}
    return out


def robot_disabled_pairs(robot: RobotModel) -> set[frozenset[str]]:
    """All link pairs never checked for self-collision on ``robot`` (see the module doc)."""
    off = (
        disabled_pairs(str(robot.srdf_path))
        if robot.srdf_path is not None
        else adjacent_link_pairs(robot.model)
    )
    desc = robot.description
    if desc is not None:
        off |= {frozenset(p) for p in desc.collision.disabled_pairs}
        for pad in desc.gripper.pads:  # a pad never collides with what it is mounted on
            off |= {frozenset((pad.name, pad.parent))}
    return off


def add_pads(model: Any, geom: Any, desc: RobotDescription | None) -> None:
    """Add the description's gripper pad boxes to ``geom`` (named after the pad)."""
    import coal
    import pinocchio as pin

    from strep.optimize.robot import frame_placement

    for pad in desc.gripper.pads if desc is not None else []:
        fid = model.getFrameId(pad.parent)
        frame = model.frames[fid]
        placement = frame.placement * frame_placement(pad.xyz, pad.rpy)
        obj = pin.GeometryObject(
            pad.name, int(frame.parentJoint), fid, placement, coal.Box(*pad.size)
        )
        geom.addGeometryObject(obj)


def collision_geometry(robot: RobotModel) -> Any:
    """The Pinocchio collision GeometryModel of ``robot``: the URDF's collision
    geometry plus the description's gripper pad boxes (named after the pad)."""
    import pinocchio as pin

    geom = pin.buildGeomFromUrdf(
        robot.model,
        str(robot.urdf_path),
        pin.COLLISION,
        package_dirs=[str(robot.package_dir.parent.parent)],
    )
    add_pads(robot.model, geom, robot.description)
    return geom


def box_surface(half: np.ndarray, step: float) -> np.ndarray:
    """Points on the faces of a box of half sides ``half`` (m), every ``step`` or finer."""
    axes = [np.linspace(-h, h, max(2, int(np.ceil(2 * h / step)) + 1)) for h in half]
    g = np.array(np.meshgrid(*axes, indexing="ij")).reshape(3, -1).T
    on_face = np.any(np.isclose(np.abs(g), half[None], rtol=0.0, atol=1e-12), axis=1)
    return g[on_face]


def triangle_samples(mesh: Any, step: float) -> np.ndarray:
    """Points on every triangle of a coal mesh, on a barycentric grid no coarser than
    ``step`` (m) along the longest edge (the vertices excluded), (M, 3)."""
    verts = np.asarray(mesh.vertices(), dtype=float)
    tris = np.array(
        [[mesh.tri_indices(i)[k] for k in range(3)] for i in range(mesh.num_tris)], dtype=int
    ).reshape(-1, 3)
    P = verts[tris]  # (F, 3, 3)
    edge = np.max(np.linalg.norm(P - np.roll(P, 1, axis=1), axis=2), axis=1)
    out = []
    for k in np.unique(np.ceil(edge / step).astype(int)):
        if k < 2:
            continue
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = (i + j <= k) & ~(((i == 0) | (i == k)) & ((j == 0) | (j == k)))
        w = np.stack([i[keep], j[keep], k - i[keep] - j[keep]], axis=1) / k  # (G, 3)
        sel = P[np.ceil(edge / step).astype(int) == k]
        out.append(np.einsum("gk,fkd->fgd", w, sel).reshape(-1, 3))
    return np.vstack(out) if out else np.zeros((0, 3))


def link_points(robot: RobotModel) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Collision geometry points of each link in its parent joint frame (m): mesh
    vertices, box corners, edge midpoints and face centres; and each link's joint."""
    model = robot.model
    desc = robot.description
    geom = collision_geometry(robot)
    pads = {p.name for p in robot.description.gripper.pads} if robot.description else set()
    points_by_link: dict[str, list[np.ndarray]] = {}
    joint_by_link: dict[str, int] = {}
    for obj in geom.geometryObjects:
        link = str(obj.name) if obj.name in pads else model.frames[obj.parentFrame].name
        g = obj.geometry
        if hasattr(g, "halfSide"):
            h = np.asarray(g.halfSide)
            grid = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T
            local = grid * h
            if desc is not None and desc.collision.surface_sampling:
                local = np.vstack([local, box_surface(h, desc.collision.surface_step_m)])
        else:
            local = np.asarray(g.vertices(), dtype=float)
            if desc is not None and desc.collision.surface_sampling:
                local = np.vstack([local, triangle_samples(g, desc.collision.surface_step_m)])
        R, t = np.asarray(obj.placement.rotation), np.asarray(obj.placement.translation)
        points_by_link.setdefault(link, []).append(local @ R.T + t)
        joint_by_link[link] = int(obj.parentJoint)
    return {k: np.vstack(v) for k, v in points_by_link.items()}, joint_by_link


_SPHERES: dict[str, SphereModel] = {}


def load_sphere_model(panda: RobotModel) -> SphereModel:
    """The (cached per process and robot) sphere model of ``panda``'s links and its
    self-collision pairs."""
    desc = panda.description
    key = desc.model_dump_json() if desc is not None else str(panda.urdf_path)
    if key not in _SPHERES:
        _SPHERES[key] = build_sphere_model(panda)
    return _SPHERES[key]


def build_sphere_model(robot: RobotModel) -> SphereModel:
    """Cover each link listed in the description's ``collision.spheres_per_link`` (in that
    order) with its number of spheres; pairs from :func:`robot_disabled_pairs`."""
    desc = robot.description
    if desc is None:
        raise ValueError("build_sphere_model: the robot model has no description")
    points_by_link, joint_by_link = link_points(robot)
    links, joints, centres, radii = [], [], [], []
    for link, n in desc.collision.spheres_per_link.items():
        if link not in points_by_link:
            continue
        c, r = _cover_with_spheres(points_by_link[link], n)
        links += [link] * len(r)
        joints += [joint_by_link[link]] * len(r)
        centres.append(c)
        radii.append(r)
    off = robot_disabled_pairs(robot) | {frozenset(p) for p in desc.collision.disabled_sphere_pairs}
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
        base_links=frozenset(desc.collision.base_links) | set(desc.collision.table_term_exempt),
        gripper_links=frozenset(desc.gripper.links) | {p.name for p in desc.gripper.pads},
    )


def sphere_centers_world(model: SphereModel, oMi: np.ndarray) -> np.ndarray:
    """(T, S, 3) sphere centres in the world from joint poses ``oMi`` (T, nj + 1, 4, 4)."""
    M = oMi[:, model.joint]  # (T, S, 4, 4)
    R, p = M[..., :3, :3], M[..., :3, 3]
    return (R @ model.center_joint[:, :, None])[..., 0] + p
