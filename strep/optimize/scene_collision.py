"""Scene-collision term of the trajectory optimizer: link spheres and the held object
against the deployment scene's occupancy from depth (:mod:`strep.grounding.occupancy`).

    E_scene = w_sc * ( sum_{t, s} max(0, m_s + rho_s - phi(c_s(q_t)))^2
                     + sum_{t, k} max(0, b_{t,k} - phi(T_world_obj(q_t) x_k))^2 )

phi(.) the occupancy's signed distance (m, negative inside; exact near the surface,
:mod:`strep.optimize.scene_distance`, with ``scene_exact_near``), c_s(q_t) the world centre of
robot element s at knot t, rho_s its radius, m_s the wanted clearance, x_k the held
object's points (object frame) and b_{t,k} their bound. Jacobians: d phi / dq =
grad phi(c)^T J_c(q) with J_c the point Jacobian of the element (or the object point,
carried by joint 7).

Robot elements: the arm links (``panda_link2``..``panda_link6``; base links exempt) are the
sphere model of :mod:`strep.optimize.collision` (rho_s its radius, m_s =
``scene_margin_m``). The links on the last joint (the Panda's ``panda_link7``, hand and
fingers), which work next to the scene, are points sampled on their exact collision
geometry (the URDF meshes' triangles and the finger boxes; every
point of that geometry within ``SURFACE_SPACING_M / 2`` of one of them; rho_s = 0, m_s =
``scene_surface_margin_m``): the spheres
covering the 20 cm wide hand reach 2-5 cm beyond it, which would forbid grasps the hand
itself clears.

Exemptions (each one a rule, not a tuning):

- Base links (``panda_link0``, ``panda_link1``) stand on the robot's mount.
- **The jaws near the grasp** (gripper links within ``FINGER_REACH_M`` of the TCP): at
  knots where the reference TCP is within ``scene_grasp_exempt_m`` of the grasp position
  they are not checked: they
  close around the grasped part, whose fixture (cabinet, hinge body) the depth shows right
  next to it.
- **Held points in contact at the grasp**: held-object points closer than
  ``scene_contact_detect_m`` to the occupancy at the start pose touch a support or their
  own fixture (a drawer in its cabinet, a door in its frame); the depth cannot tell a
  fixture from an obstacle, and the demonstration shows the part moving along it, so
  those points are not checked.
- **Resting on a support where the reference puts it**: at knots where the reference puts
  one of the object's bottom points (within ``scene_contact_detect_m`` of its lowest point
  at that knot) within ``scene_contact_detect_m`` of the scene, that point may go
  ``contact_allowance_m`` into it (a placement on a plate, a sponge pressed onto a board:
  the same allowance as the table term's). Every other held point keeps
  ``scene_object_margin_m``: an object's side never pushes into anything.

Violations: a link sphere deeper than ``scene_tol_m`` into the occupancy, or a held point
deeper than its bound by more than ``scene_tol_m``. Frames: world = ``panda_link0``, m.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from strep.optimize.collision import SphereModel, load_sphere_model, sphere_centers_world
from strep.optimize.kinematics import TrajectoryKinematics, compute_kinematics
from strep.optimize.robot import RobotModel
from strep.optimize.settings import OptimizerSettings, TermKind
from strep.optimize.terms import (
    NearRows,
    Residual,
    _ranges,
    _rowwise_point_jacobian,
    held_points,
    hinge_residual,
    near_rows,
)

if TYPE_CHECKING:
    from strep.grounding.occupancy import SceneOccupancy
    from strep.optimize.scene_distance import NearSurfaceField

#: Gripper links whose geometry lies within this of the TCP are the jaws (exempt near the
#: grasp: they close on the grasped part), m.
FINGER_REACH_M = 0.1
#: Points on the exact geometry are about this far apart: every point of the geometry lies
#: within half of it from one of them (sampled densely at a fifth of it first), m.
SURFACE_SPACING_M = 0.02
#: The surface points are grouped into balls of at most this radius; a ball provably
#: farther from the scene than its points' bounds is not evaluated point by point, m.
CLUSTER_M = 0.03
#: The balls are grouped, per frame, into balls of about this radius holding them (their
#: centres within it of a group's centre); a group provably clear is skipped whole, m.
GROUP_M = 0.06
#: Skip the balls provably far from the scene (False: evaluate every point, the same
#: result more slowly; for the ablation in ``benchmarks/scene_term_cull.py``).
CULL = True


@dataclass(frozen=True)
class SurfacePoints:
    """Points on the exact collision geometry of the links on the robot's last joint (the
    wrist, the hand, the jaws): ``link`` (P,) names, ``joint`` (P,) Pinocchio parent
    joint, ``point_joint`` (P, 3) in that joint's frame, m; ``finger`` (P,) bool: on a
    jaw (``FINGER_REACH_M``).

    ``clusters``: the points grouped in balls (for skipping those far from the scene)."""

    link: tuple[str, ...]
    joint: np.ndarray
    point_joint: np.ndarray
    finger: np.ndarray
    clusters: Clusters


@dataclass(frozen=True)
class Clusters:
    """Points grouped into balls, for skipping balls provably far from the scene
    (:meth:`SceneClearance.gaps`): cluster c's points are ``order[start[c]:start[c + 1]]``
    ((P,) point indices, (C + 1,)); ``joint`` (C,) the frame the points and ``centre``
    (C, 3) are given in (a Pinocchio joint; 0 for held-object points, object frame), m;
    ``radius`` (C,) the farthest of its points from the centre, m."""

    order: np.ndarray
    start: np.ndarray
    joint: np.ndarray
    centre: np.ndarray
    radius: np.ndarray

    def members(self, t: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (knot, point) index pairs (N,) of clusters ``c`` at knots ``t`` (M,)."""
        counts = self.start[c + 1] - self.start[c]
        t_idx = np.repeat(t, counts)
        first = np.repeat(self.start[c] - np.cumsum(counts) + counts, counts)
        return t_idx, self.order[first + np.arange(t_idx.size)]

    @functools.cached_property
    def groups(self) -> Groups:
        """The clusters grouped into balls per frame (:data:`GROUP_M`)."""
        return make_groups(self)

    @functools.cached_property
    def lever(self) -> np.ndarray:
        """(C,) per cluster, the farthest any of its points can be from its group's centre
        (its centre's distance from the group's centre plus its radius; both in the same
        frame, so fixed), m: with the field read at the group's centre, the cluster's own
        culling test needs no look-up of its own (:meth:`SceneClearance._near_sets`)."""
        gr = self.groups
        return np.linalg.norm(self.centre - gr.centre[gr.of], axis=1) + self.radius

    def upper(self, values: np.ndarray) -> np.ndarray:
        """Per cluster, the largest of ``values`` (..., P) over its points: (..., C)."""
        if values.shape[-1] == 0:
            return np.zeros((*values.shape[:-1], 0))
        return np.maximum.reduceat(values[..., self.order], self.start[:-1], axis=-1)


@dataclass(frozen=True)
class Groups:
    """Clusters grouped into balls that hold them: group g has frame ``joint[g]``,
    centre ``centre[g]`` (3,) in it and ``radius[g]``, m (every point of its clusters
    lies within it); ``of`` (C,) each cluster's group."""

    joint: np.ndarray
    centre: np.ndarray
    radius: np.ndarray
    of: np.ndarray

    @functools.cached_property
    def _order(self) -> tuple[np.ndarray, np.ndarray]:
        """The clusters ordered by group (C,) and where each group starts in it (G,)."""
        order = np.argsort(self.of, kind="stable")
        return order, np.searchsorted(self.of[order], np.arange(self.joint.size))

    def upper(self, values: np.ndarray) -> np.ndarray:
        """Per group, the largest of ``values`` (T, C) over its clusters: (T, G)."""
        order, start = self._order
        return np.maximum.reduceat(values[:, order], start, axis=1)


def make_groups(cl: Clusters, radius: float = GROUP_M) -> Groups:
    """The clusters of ``cl`` grouped per frame: group centres a farthest-point subsample
    of the cluster centres (:func:`_thin`), each cluster to its nearest; a group's radius
    is the largest centre distance plus cluster radius of its clusters."""
    joint: list[int] = []
    centres: list[np.ndarray] = []
    radii: list[float] = []
    of = np.zeros(cl.joint.size, int)
    for j in np.unique(cl.joint):
        idx = np.nonzero(cl.joint == j)[0]
        cen = _thin(cl.centre[idx], radius)
        near = np.argmin(np.linalg.norm(cl.centre[idx][:, None] - cen[None], axis=2), axis=1)
        for g in range(cen.shape[0]):
            members = idx[near == g]
            if members.size == 0:
                continue
            of[members] = len(joint)
            joint.append(int(j))
            centres.append(cen[g])
            dist = np.linalg.norm(cl.centre[members] - cen[g], axis=1) + cl.radius[members]
            radii.append(float(np.max(dist)))
    return Groups(
        np.array(joint, int), np.array(centres, float).reshape(-1, 3), np.array(radii), of
    )


def frame_points(pose: np.ndarray, frame: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(T, C, 3) world positions of points ``local`` (C, 3) given in frames ``frame``
    (C,) of ``pose`` (T, F, 4, 4): one matrix product per frame for all knots. For the
    culling tests only (rounded differently from the per-point products of the terms'
    own positions, by ~1e-16 m: within the tests' 1e-9 m slack)."""
    T, C = pose.shape[0], frame.size
    if C and frame.min() == frame.max():  # one frame
        f = int(frame[0])
        R = pose[:, f, :3, :3].reshape(3 * T, 3)
        out = (R @ local.T).reshape(T, 3, C).transpose(0, 2, 1)
        return out + pose[:, f, None, :3, 3]
    out = np.empty((T, C, 3))
    for f in np.unique(frame):
        k = np.nonzero(frame == f)[0]
        out[:, k] = frame_points(pose, np.full(k.size, f), local[k])
    return out


def frame_points_at(
    pose: np.ndarray, frame: np.ndarray, local: np.ndarray, t: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """(N, 3) the rows (t, c) of ``frame_points(pose, frame, local)``, bit for bit: points
    ``local[c]`` in frames ``frame[c]`` at knots ``t`` (N,), m; the translation added
    only at those rows (for the culling tests only)."""
    if not t.size:
        return np.zeros((0, 3))
    if frame.min() != frame.max():  # several frames
        return frame_points(pose, frame, local)[t, c]
    f = int(frame[0])
    T, C = pose.shape[0], frame.size
    W = (pose[:, f, :3, :3].reshape(3 * T, 3) @ local.T).reshape(T, 3, C)
    return W[t, :, c] + pose[t, f, :3, 3]


def _thin(points: np.ndarray, radius: float) -> np.ndarray:
    """Farthest-point subsample of ``points`` (N, 3) until every point lies within
    ``radius`` of a kept one (deterministic: starts from the first point)."""
    x, y, z = (np.ascontiguousarray(points[:, k], dtype=float) for k in range(3))

    def dist(i: int) -> np.ndarray:
        # = np.linalg.norm(points - points[i], axis=1), bit for bit, on contiguous columns
        dx, dy, dz = x - x[i], y - y[i], z - z[i]
        return np.sqrt(dx * dx + dy * dy + dz * dz)

    chosen = [0]
    d = dist(0)
    i = int(np.argmax(d))
    while d[i] > radius:
        chosen.append(i)
        np.minimum(d, dist(i), out=d)
        i = int(np.argmax(d))
    return points[chosen]


def make_clusters(joint: np.ndarray, points: np.ndarray, radius: float = CLUSTER_M) -> Clusters:
    """Points (P, 3) on joints (P,) grouped into balls of at most ``radius`` per joint
    (centres: a farthest-point subsample; each point to its nearest centre)."""
    order: list[np.ndarray] = []
    c_joint: list[int] = []
    centres: list[np.ndarray] = []
    radii: list[float] = []
    for j in np.unique(joint):
        idx = np.nonzero(joint == j)[0]
        p = points[idx]
        cen = _thin(p, radius)
        near = np.argmin(np.linalg.norm(p[:, None, :] - cen[None], axis=2), axis=1)
        for c in range(cen.shape[0]):
            members = idx[near == c]
            if members.size == 0:
                continue
            order.append(members)
            c_joint.append(int(j))
            centres.append(cen[c])
            radii.append(float(np.max(np.linalg.norm(points[members] - cen[c], axis=1))))
    sizes = np.array([m.size for m in order], int)
    return Clusters(
        np.concatenate(order).astype(int) if order else np.zeros(0, int),
        np.concatenate([[0], np.cumsum(sizes)]).astype(int),
        np.array(c_joint, int),
        np.array(centres, float).reshape(-1, 3),
        np.array(radii, float),
    )


def build_surface_points(robot: RobotModel, spacing: float = SURFACE_SPACING_M) -> SurfacePoints:
    """:class:`SurfacePoints` of ``robot`` (its URDF collision geometry and gripper pads)."""
    from strep.optimize.collision import box_surface, collision_geometry, triangle_samples

    model = robot.model
    geom = collision_geometry(robot)
    pads = {p.name for p in robot.description.gripper.pads} if robot.description else set()
    last = int(model.njoints) - 1
    tcp = model.frames[robot.tcp_frame_id]
    p_tcp = np.asarray(tcp.placement.translation) if int(tcp.parentJoint) == last else None
    gripper = load_sphere_model(robot).gripper_links
    by_link: dict[str, list[np.ndarray]] = {}
    for obj in geom.geometryObjects:
        if int(obj.parentJoint) != last:
            continue
        link = str(obj.name) if obj.name in pads else model.frames[obj.parentFrame].name
        g = obj.geometry
        if hasattr(g, "halfSide"):
            h = np.asarray(g.halfSide, dtype=float)
            local = box_surface(h, 0.2 * spacing)
        else:
            local = np.vstack(
                [np.asarray(g.vertices(), dtype=float), triangle_samples(g, 0.2 * spacing)]
            )
        R, t = np.asarray(obj.placement.rotation), np.asarray(obj.placement.translation)
        by_link.setdefault(link, []).append(local @ R.T + t)
    links: list[str] = []
    pts: list[np.ndarray] = []
    fingers: list[np.ndarray] = []
    for link, parts in by_link.items():
        p = _thin(np.vstack(parts), 0.5 * spacing)
        jaw = (
            link in gripper
            and p_tcp is not None
            and float(np.max(np.linalg.norm(p - p_tcp, axis=1))) < FINGER_REACH_M
        )
        links += [link] * p.shape[0]
        pts.append(p)
        fingers.append(np.full(p.shape[0], jaw))
    joint = np.full(len(links), last, int)
    point_joint = np.vstack(pts)
    return SurfacePoints(
        tuple(links),
        joint,
        point_joint,
        np.concatenate(fingers),
        make_clusters(joint, point_joint),
    )


_SURFACE: dict[str, SurfacePoints] = {}


def surface_points(robot: RobotModel) -> SurfacePoints:
    """The (cached per process and robot) :class:`SurfacePoints` of ``robot``."""
    desc = robot.description
    key = desc.model_dump_json() if desc is not None else str(robot.urdf_path)
    if key not in _SURFACE:
        _SURFACE[key] = build_surface_points(robot)
    return _SURFACE[key]


class _Gaps(NamedTuple):
    """The term's distances at one trajectory: ``elem`` (T, E) element gaps (-inf where
    exempt or not evaluated), ``slot`` (T, E) the row of each evaluated (t, e) in
    ``elem_grad`` (N, 3) and ``elem_pos`` (N, 3) (-1: not evaluated), ``point`` (T, K)
    held-point gaps, ``point_grad`` (T, K, 3), ``held`` (T, K, 3) the held points in the
    world, m."""

    elem: np.ndarray
    slot: np.ndarray
    elem_grad: np.ndarray
    elem_pos: np.ndarray
    point: np.ndarray
    point_grad: np.ndarray
    held: np.ndarray


class _Rows(NamedTuple):
    """The term's rows evaluated at one trajectory: robot elements ``e`` (N,) at knots
    ``t`` (N,) at world positions ``pos`` (N, 3); held points ``kk`` (N',) at knots
    ``tk`` (N',); ``held`` (T, K, 3) every held point in the world, m."""

    t: np.ndarray
    e: np.ndarray
    pos: np.ndarray
    tk: np.ndarray
    kk: np.ndarray
    held: np.ndarray


class _CullSet(NamedTuple):
    """Points in balls to cull (:meth:`SceneClearance._near`): the clusters ``cl``, their
    frames ``pose`` (T, F, 4, 4), the largest bound of each cluster's points ``bound``
    (T, C) or (C,) and of each group's ``group_bound`` (T, G) or (1, G), m."""

    cl: Clusters
    pose: np.ndarray
    bound: np.ndarray
    group_bound: np.ndarray


class _Pending(NamedTuple):
    """Clusters still to be looked up (:func:`_open_clusters`): cluster ``c`` (N,) at
    knot ``t`` (N,), the largest bound of its points there ``bound`` (N,) and its world
    centre ``centre`` (N, 3), m."""

    t: np.ndarray
    c: np.ndarray
    bound: np.ndarray
    centre: np.ndarray


def _open_clusters(s: _CullSet, d: np.ndarray, L: float) -> _Pending:
    """The clusters of ``s`` neither their group's test nor the lever test leaves out,
    from the voxel field ``d`` (T, G) at the group centres, m, and its Lipschitz constant
    L: a group (radius R_g) is out where d - L R_g exceeds its bound, a cluster of a
    group not out where d - L lever exceeds the cluster's bound (1e-9 m slack for the
    centres' rounding)."""
    gr = s.cl.groups
    open_g = ~(d - L * gr.radius > s.group_bound + 1e-9)  # (T, G)
    if not open_g.any():  # every group clear: no cluster to test
        none = np.zeros(0, int)
        return _Pending(none, none, np.zeros(0), np.zeros((0, 3)))
    tn, cn = np.nonzero(open_g[:, gr.of])
    bound = s.bound[tn, cn] if s.bound.ndim == 2 else s.bound[cn]
    keep = np.nonzero(~(d[tn, gr.of[cn]] - L * s.cl.lever[cn] > bound + 1e-9))[0]
    tn, cn = tn[keep], cn[keep]
    return _Pending(tn, cn, bound[keep], frame_points_at(s.pose, s.cl.joint, s.cl.centre, tn, cn))


class _Active(NamedTuple):
    """The hinge's active rows (gap > 0): elements ``elem`` (R,) at knots ``t_elem`` with
    gaps ``elem_gap`` and world positions ``elem_pos`` (R, 3); held points ``point`` (R',)
    at knots ``t_point`` with gaps ``point_gap``; ``held`` (T, K, 3) every held point in
    the world, m."""

    t_elem: np.ndarray
    elem: np.ndarray
    elem_gap: np.ndarray
    elem_pos: np.ndarray
    t_point: np.ndarray
    point: np.ndarray
    point_gap: np.ndarray
    held: np.ndarray


@dataclass(frozen=True)
class SceneClearance:
    """The scene-collision hinge (module docstring), weight [cost]/[m^2].

    Robot elements (E of them): ``sphere_idx`` (S,) arm spheres of ``spheres``, then the
    points of ``surface``; ``bound`` (E,) m_s + rho_s, m; ``radius`` (E,) rho_s;
    ``exempt`` (T, E) bool. ``points_obj`` (K, 3) held points checked (object frame);
    ``point_bound`` (T, K) b_{t,k}, m; ``held_clusters`` those points in balls (object
    frame); ``T_tcp_obj`` the rigid grasp. ``field`` phi (the voxel field of ``occupancy``
    made exact near the surface, :mod:`strep.optimize.scene_distance`; None: the voxel
    field itself). ``near``: elements and points within ``near.within`` m of their bounds
    give near-contact rows (:func:`~strep.optimize.terms.hinge_residual`).

    Only what can be active is evaluated point by point: a ball of surface or held points
    whose centre is farther from the scene than the field's Lipschitz constant times its
    radius plus its points' largest bound is skipped at that knot (no point of it can be
    active or inside), so the residuals, Jacobians and penetrations are the same, bit for
    bit, as evaluating every point (``gaps(..., cull=False)``). The test uses the voxel
    field: phi is never below it, so what it proves clear is clear under phi.
    """

    occupancy: SceneOccupancy
    spheres: SphereModel
    sphere_idx: np.ndarray
    surface: SurfacePoints
    bound: np.ndarray
    radius: np.ndarray
    exempt: np.ndarray
    points_obj: np.ndarray
    point_bound: np.ndarray
    held_clusters: Clusters
    T_tcp_obj: np.ndarray
    weight: float
    tol: float
    field: NearSurfaceField | None = None
    near: NearRows | None = None
    name: str = "scene"
    kind: TermKind = "cost"

    def phi(
        self, p: np.ndarray, bound: np.ndarray, *, gradient: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """phi (N,) m and its gradient (N, 3) at world points ``p`` (N, 3) whose bounds are
        ``bound`` (N,) m; where the voxel field already reads the bound or more, the voxel
        field (phi is never below it: inactive either way, and no k-d tree look-up)."""
        if self.field is not None:
            return self.field.distance(p, gradient=gradient, upto=bound)
        return self.occupancy.distance(p, gradient=gradient)

    @property
    def link(self) -> tuple[str, ...]:
        """(E,) link name per robot element."""
        return tuple(self.spheres.link[int(i)] for i in self.sphere_idx) + self.surface.link

    @property
    def _within(self) -> float:
        """How far from their bounds rows are taken (near-contact rows), m; 0: off."""
        return 0.0 if self.near is None else self.near.within

    @property
    def joint(self) -> np.ndarray:
        """(E,) Pinocchio parent joint per robot element."""
        return np.concatenate([self.spheres.joint[self.sphere_idx], self.surface.joint])

    def centres(self, kin: TrajectoryKinematics) -> np.ndarray:
        """(T, E, 3) world positions of the robot elements."""
        c = kin.cached(id(self.spheres), lambda: sphere_centers_world(self.spheres, kin.oMi))
        M = kin.oMi[:, self.surface.joint]  # (T, P, 4, 4)
        sp = (M[..., :3, :3] @ self.surface.point_joint[:, :, None])[..., 0] + M[..., :3, 3]
        return np.concatenate([c[:, self.sphere_idx], sp], axis=1)

    @functools.cached_property
    def _surface_bound(self) -> np.ndarray:
        """(C,) per surface cluster, the largest of its points' bound and radius, m."""
        S = self.sphere_idx.size
        return self.surface.clusters.upper(np.maximum(self.bound, self.radius)[S:])

    @functools.cached_property
    def _surface_group_bound(self) -> np.ndarray:
        """(1, G) per group of surface clusters, the largest of its clusters' bounds, m."""
        return self.surface.clusters.groups.upper(self._surface_bound[None])

    @functools.cached_property
    def _cull_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The culling's bounds, each raised by the near rows' reach (computed once per
        term): per surface cluster (C,) and group (1, G), per held cluster (T, C') and
        group (T, G'), m."""
        w = self._within
        none = np.zeros((self.point_bound.shape[0], 0))
        held, held_group = self._held_bound if self.points_obj.shape[0] else (none, none)
        return (
            self._surface_bound + w,
            self._surface_group_bound + w,
            held + w,
            held_group + w,
        )

    @functools.cached_property
    def _held_bound(self) -> tuple[np.ndarray, np.ndarray]:
        """Per knot, the largest bound of each held cluster's points (T, C) and of each
        group's (T, G), m (``point_bound`` is fixed for the term's life)."""
        cl = self.held_clusters
        bound = cl.upper(self.point_bound)
        return bound, cl.groups.upper(bound)

    @staticmethod
    @functools.lru_cache(maxsize=64)
    def _all_rows(T: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Knot and point indices (T n,) of every point at every knot, by knot (read-only,
        shared by the terms of one shape)."""
        t, p = np.repeat(np.arange(T), n), np.tile(np.arange(n), T)
        t.flags.writeable = False
        p.flags.writeable = False
        return t, p

    def _near(
        self, cl: Clusters, pose: np.ndarray, bound: np.ndarray, group_bound: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Knot and point indices (N,) of the points in clusters that may be within their
        bound of the scene, ordered by knot. The clusters' frames at the knots are
        ``pose`` (T, F, 4, 4) (indexed by :attr:`Clusters.joint`); ``bound`` (T, C) or
        (C,) the largest bound of each cluster's points there, ``group_bound`` (T, G) or
        (1, G) the largest of its groups' (:meth:`Groups.upper` of ``bound``). A ball
        (world centre c, radius R) is left out at a knot when phi(c) - L R exceeds the
        largest bound of its points (L the field's Lipschitz constant,
        :attr:`SceneOccupancy.lipschitz`): none of its points can then be active. The
        groups of clusters (:attr:`Clusters.groups`) are tested first, then the clusters
        of the groups not left out."""
        return self._near_sets([_CullSet(cl, pose, bound, group_bound)])[0]

    def _near_sets(self, sets: list[_CullSet]) -> list[tuple[np.ndarray, np.ndarray]]:
        """:meth:`_near` of each set, with one look-up of the voxel field per level (the
        groups of all sets, then their clusters not left out): the field is evaluated
        point by point, so each set's answer is the same as its own :meth:`_near`.

        A cluster of a group not left out is tested first with the field already read at
        its group's centre c_g: ``v(c_g) - L lever > bound`` (``lever`` = |c - c_g| + R,
        the farthest its points can be from c_g, :attr:`Clusters.lever`) leaves it out
        without a look-up of its own. That test implies the cluster's own (v(c) >= v(c_g)
        - L |c - c_g|), so the clusters left out are the same as with a look-up of each."""
        L = self.occupancy.lipschitz
        if not np.isfinite(L) or any(s.cl.joint.size == 0 for s in sets) or not sets:
            return [
                s.cl.members(*np.nonzero(np.ones((s.pose.shape[0], s.cl.joint.size), bool)))
                for s in sets
            ]
        T = sets[0].pose.shape[0]
        centres = [frame_points(s.pose, s.cl.groups.joint, s.cl.groups.centre) for s in sets]
        dg = self._split_distance([c.reshape(-1, 3) for c in centres])
        pending = [_open_clusters(s, d.reshape(T, -1), L) for s, d in zip(sets, dg, strict=True)]
        dc = self._split_distance([p.centre for p in pending])
        out = []
        for s, p, d in zip(sets, pending, dc, strict=True):
            near = ~(d - L * s.cl.radius[p.c] > p.bound + 1e-9)
            out.append(s.cl.members(p.t[near], p.c[near]))
        return out

    def _split_distance(self, points: list[np.ndarray]) -> list[np.ndarray]:
        """The voxel field (no gradient) at each of several point sets (N_i, 3), m, in one
        call over all of them (the field is evaluated point by point)."""
        ends = list(itertools.accumulate(p.shape[0] for p in points))
        if ends[-1] == 0:
            return [np.zeros(0) for _ in points]
        d, _ = self.occupancy.distance(np.concatenate(points), gradient=False)
        return [d[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]

    def _rows(self, kin: TrajectoryKinematics, *, cull: bool) -> _Rows:
        """The rows evaluated and their world positions (:class:`_Rows`): every sphere at
        every knot, then the surface points not culled, by knot; the held points not
        culled (:meth:`_near`, both cullings in one pass, :meth:`_near_sets`)."""
        sf = self.surface
        T, S, P = kin.n_knots, self.sphere_idx.size, sf.joint.size
        c = kin.cached(id(self.spheres), lambda: sphere_centers_world(self.spheres, kin.oMi))
        cs = c[:, self.sphere_idx].reshape(-1, 3)
        pts, T_obj = self._held_points(kin)
        K = pts.shape[1]
        sets = []
        surface_bound, surface_group_bound, held_bound, held_group_bound = self._cull_bounds
        if cull and P:
            sets.append(_CullSet(sf.clusters, kin.oMi, surface_bound, surface_group_bound))
        if cull and K:
            sets.append(_CullSet(self.held_clusters, T_obj[:, None], held_bound, held_group_bound))
        near = iter(self._near_sets(sets))
        t_idx, p_idx = next(near) if cull and P else self._all_rows(T, P)
        tk, kk = next(near) if cull and K else self._all_rows(T, K)
        if t_idx.size:
            M = kin.oMi[t_idx, sf.joint[p_idx]]  # (N, 4, 4)
            sp = (M[:, :3, :3] @ sf.point_joint[p_idx][:, :, None])[..., 0] + M[:, :3, 3]
            pos = np.concatenate([cs, sp])
        else:  # no surface point near the scene (the usual case far from contact)
            pos = cs
        t_s, e_s = self._all_rows(T, S)
        t = np.concatenate([t_s, t_idx])
        e = np.concatenate([e_s, S + p_idx])
        return _Rows(t, e, pos, tk, kk, pts)

    def _held_points(self, kin: TrajectoryKinematics) -> tuple[np.ndarray, np.ndarray]:
        """(T, K, 3) the held points in the world, and (T, 4, 4) the object poses
        (:func:`~strep.optimize.terms.held_points`: read-only, shared with the table term
        when it holds the same points)."""
        return held_points(kin, self.T_tcp_obj, self.points_obj)

    def _sparse_gaps(self, kin: TrajectoryKinematics, *, gradient: bool, cull: bool) -> _Gaps:
        rows = self._rows(kin, cull=cull)
        t, e, tk, kk = rows.t, rows.e, rows.tk, rows.kk
        de, ge = self.phi(rows.pos, self.bound[e], gradient=gradient)
        dk, gk = self.phi(rows.held[tk, kk], self.point_bound[tk, kk], gradient=gradient)
        T, E = kin.n_knots, self.bound.size
        slot = np.full((T, E), -1, int)
        slot[t, e] = np.arange(t.size)
        elem_gap = np.full((T, E), -np.inf)
        elem_gap[t, e] = self.bound[e] - de
        elem_gap[self.exempt] = -np.inf
        point_gap = np.full(rows.held.shape[:2], -np.inf)
        point_grad = np.zeros(rows.held.shape)
        point_gap[tk, kk] = self.point_bound[tk, kk] - dk
        point_grad[tk, kk] = gk
        return _Gaps(elem_gap, slot, ge, rows.pos, point_gap, point_grad, rows.held)

    def gaps(
        self, kin: TrajectoryKinematics, *, gradient: bool = True, cull: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Element gaps (T, E) and point gaps (T, K) (positive = closer than the bound, m;
        -inf where exempt, and with ``cull`` where the point's ball is provably farther
        from the scene than its bounds, :meth:`_near`), the field's gradients there
        (T, E, 3), (T, K, 3), the element positions (T, E, 3) and the held points
        (T, K, 3) in the world (elements left out: NaN positions and gradients; points
        left out: zero gradients)."""
        g = self._sparse_gaps(kin, gradient=gradient, cull=cull)
        seen = g.slot >= 0
        g_full = np.full((*g.slot.shape, 3), np.nan)
        c_full = np.full((*g.slot.shape, 3), np.nan)
        g_full[seen] = g.elem_grad[g.slot[seen]]
        c_full[seen] = g.elem_pos[g.slot[seen]]
        return g.elem, g.point, g_full, g.point_grad, c_full, g.held

    def _active_gradient(self, p: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """grad phi (R, 3) at the active world points ``p`` (R, 3) with bounds ``bound``
        (R,), m: the same values, bit for bit, as the gradient of a call over all evaluated
        points (phi and its gradient are computed point by point)."""
        if not p.shape[0]:
            return np.zeros((0, 3))
        return self.phi(p, bound, gradient=True)[1]

    def _active(self, kin: TrajectoryKinematics) -> _Active:
        """The hinge's active rows, knot-major as ``np.nonzero`` of the dense gaps
        (:meth:`_sparse_gaps`) orders them, from the evaluated rows only: elements
        (not exempt) and held points closer than their bounds + ``near``. phi without its
        gradient in one call for the elements and the held points (point by point: the
        values of two calls)."""
        rows = self._rows(kin, cull=CULL)
        t, e, tk, kk, pts = rows.t, rows.e, rows.tk, rows.kk, rows.held
        bound_k = self.point_bound[tk, kk]
        d, _ = self.phi(
            np.concatenate([rows.pos, pts[tk, kk]]),
            np.concatenate([self.bound[e], bound_k]) + self._within,
            gradient=False,
        )
        gap = self.bound[e] - d[: t.size]  # = _sparse_gaps' elem, row by row
        ae = np.nonzero(gap > -self._within)[0]
        ae = ae[~self.exempt[t[ae], e[ae]]]  # exempt looked up at those rows only
        ae = ae[np.argsort(t[ae] * self.bound.size + e[ae], kind="stable")]
        gap_k = bound_k - d[t.size :]
        ak = np.nonzero(gap_k > -self._within)[0]
        ak = ak[np.argsort(tk[ak] * pts.shape[1] + kk[ak], kind="stable")]
        return _Active(t[ae], e[ae], gap[ae], rows.pos[ae], tk[ak], kk[ak], gap_k[ak], pts)

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        # phi without its gradient at every evaluated point; the gradient only at the
        # active rows (most evaluated points are inactive at most iterations)
        a = self._active(kin)
        te, ee, tk, kk = a.t_elem, a.elem, a.t_point, a.point
        knots = np.concatenate([te, tk])
        gap = np.concatenate([a.elem_gap, a.point_gap])
        J = None
        if jacobian and not knots.size:
            J = np.zeros((0, 1, kin.n_joints))  # nothing within its bound
        elif jacobian:
            pk = a.held[tk, kk]
            ge = self._active_gradient(a.elem_pos, self.bound[ee] + self._within)
            gk = self._active_gradient(pk, self.point_bound[tk, kk] + self._within)
            Je = _rowwise_point_jacobian(kin, te, a.elem_pos, self.joint[ee])  # (R, 3, 7)
            Jk = _rowwise_point_jacobian(kin, tk, pk, np.full(tk.shape, 7))
            # r = bound - phi(p): dr/dq = -grad phi^T J_p
            Je_r = -np.einsum("ri,rij->rj", ge, Je)
            Jk_r = -np.einsum("ri,rij->rj", gk, Jk)
            J = np.concatenate([Je_r, Jk_r])[:, None, :]
        return hinge_residual(self.name, knots, gap, J, self.weight, self.near)

    def penetrations(
        self, kin: TrajectoryKinematics, *, cull: bool | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Element penetration (T, E) into the occupancy (rho_s - phi, positive inside, m;
        0 where exempt or provably outside) and held-point depth beyond the bound (T, K),
        m."""
        g = self._sparse_gaps(kin, gradient=False, cull=CULL if cull is None else cull)
        margin = self.bound - self.radius
        pen = np.where(np.isfinite(g.elem), np.maximum(g.elem - margin[None, :], 0.0), 0.0)
        return pen, np.maximum(g.point, 0.0)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        pen, pen_k = self.penetrations(kin)
        out: list[str] = []
        worst: dict[str, float] = {}
        knots: dict[str, list[int]] = {}
        links = self.link
        for t, e in zip(*np.nonzero(pen > self.tol), strict=True):
            link = links[int(e)]
            worst[link] = max(worst.get(link, 0.0), float(pen[t, e]))
            knots.setdefault(link, []).append(int(t))
        for link in sorted(worst):
            out.append(
                f"scene: {link} {worst[link] * 1000:.1f} mm into the scene (occupancy from "
                f"depth) at knots {_ranges(np.array(knots[link]))}"
            )
        if pen_k.shape[1]:
            deep = pen_k.max(axis=1)
            bad = np.nonzero(deep > self.tol)[0]
            if bad.size:
                out.append(
                    f"scene: held object {deep[bad].max() * 1000:.1f} mm into the scene "
                    f"(occupancy from depth) at knots {_ranges(bad)}"
                )
        return out


def scene_clearance(
    occupancy: SceneOccupancy,
    spheres: SphereModel,
    surface: SurfacePoints,
    *,
    T_ref: np.ndarray,
    T_tcp_obj: np.ndarray,
    points_obj: np.ndarray,
    settings: OptimizerSettings,
) -> SceneClearance:
    """The term for one candidate: exemptions and bounds from the reference poses
    ``T_ref`` (T, 4, 4) at the knots, the grasp ``T_tcp_obj`` and the held points (K, 3)."""
    s = settings
    field = None
    if s.scene_exact_near:
        from strep.optimize.scene_distance import near_surface_field

        field = near_surface_field(occupancy, margin_m=s.scene_exact_margin_m)
    skip = spheres.base_links | set(surface.link)
    idx = np.array([i for i, link in enumerate(spheres.link) if link not in skip], int)
    radius = np.concatenate([spheres.radius[idx], np.zeros(len(surface.link))])
    margin = np.concatenate(
        [np.full(idx.size, s.scene_margin_m), np.full(len(surface.link), s.scene_surface_margin_m)]
    )
    # the reference TCP's distance from the grasp position, per knot
    p_tcp = (T_ref @ np.linalg.inv(T_tcp_obj))[:, :3, 3]
    near_grasp = np.linalg.norm(p_tcp - p_tcp[0], axis=1) < s.scene_grasp_exempt_m
    finger = np.concatenate([np.zeros(idx.size, bool), surface.finger])
    exempt = near_grasp[:, None] & finger[None, :]
    pts = np.asarray(points_obj, dtype=float).reshape(-1, 3)
    if pts.shape[0]:
        p0 = pts @ T_ref[0, :3, :3].T + T_ref[0, :3, 3]
        d0, _ = occupancy.distance(p0, gradient=False)
        pts = pts[d0 >= s.scene_contact_detect_m]
    n, K = T_ref.shape[0], pts.shape[0]
    point_bound = np.full((n, K), s.scene_object_margin_m)
    if K:
        world = (T_ref[:, :3, :3] @ pts.T).transpose(0, 2, 1) + T_ref[:, None, :3, 3]
        d, _ = occupancy.distance(world.reshape(-1, 3), gradient=False)
        d = d.reshape(n, K)
        z = world[..., 2]
        bottom = z <= z.min(axis=1, keepdims=True) + s.scene_contact_detect_m
        point_bound[bottom & (d < s.scene_contact_detect_m)] = -s.contact_allowance_m
    return SceneClearance(
        occupancy=occupancy,
        spheres=spheres,
        sphere_idx=idx,
        surface=surface,
        bound=margin + radius,
        radius=radius,
        exempt=exempt,
        points_obj=pts,
        point_bound=point_bound,
        held_clusters=make_clusters(np.zeros(K, int), pts),
        T_tcp_obj=T_tcp_obj,
        weight=s.w_scene,
        tol=s.scene_tol_m,
        field=field,
        near=near_rows(s.terms.scene),
    )


def line_penetrations(
    robot: RobotModel,
    occupancy: SceneOccupancy,
    q: np.ndarray,
    tcp: np.ndarray,
    spans: dict[str, tuple[int, int]],
    *,
    settings: OptimizerSettings,
) -> dict[str, dict[str, Any]]:
    """The deepest robot element in the occupancy along each span of plan samples (the
    approach and retreat lines: ``spans`` name -> [start, stop) sample indices of ``q``
    (M, nj) with TCP poses ``tcp`` (M, 4, 4)), with the worst link, m. The jaws are exempt
    within ``scene_grasp_exempt_m`` of the span's end nearest the object (the grasp), as
    in the term. Reported, not optimized: the lines are straight TCP lines."""
    spheres = load_sphere_model(robot)
    surface = surface_points(robot)
    out: dict[str, dict[str, Any]] = {}
    for name, (a, b) in spans.items():
        if b <= a:
            continue
        Q = np.asarray(q[a:b], dtype=float)
        p = np.asarray(tcp[a:b, :3, 3])
        anchor = p[-1] if name == "approach" else p[0]
        T_ref = np.repeat(np.eye(4)[None], Q.shape[0], axis=0)
        T_ref[:, :3, 3] = p
        term = scene_clearance(
            occupancy,
            spheres,
            surface,
            T_ref=T_ref,
            T_tcp_obj=np.eye(4),
            points_obj=np.zeros((0, 3)),
            settings=settings,
        )
        near = np.linalg.norm(p - anchor, axis=1) < settings.scene_grasp_exempt_m
        finger = np.concatenate([np.zeros(term.sphere_idx.size, bool), surface.finger])
        term = dataclasses.replace(term, exempt=near[:, None] & finger[None, :])
        pen, _ = term.penetrations(compute_kinematics(robot, Q))
        t, e = np.unravel_index(int(np.argmax(pen)), pen.shape)
        out[name] = {
            "scene_penetration_m": round(float(pen[t, e]), 6),
            "scene_worst_link": term.link[int(e)] if pen[t, e] > 0 else None,
        }
    return out
