"""Does the open gripper fit at a grasp pose? The hand and the open jaws against the
grasped object's own cloud and the scene's occupancy, from grounded data only.

A grasp is approached with the gripper open: the fingers arrive at the grasp pose at the
open jaw width, on both sides of the part they will close on. Everything else of the
grasped body — a drawer's front beside its handle, a door's panel and the handle's
posts — and of the scene must stay out of the hand and the open fingers on the way in.
The optimizer's scene-collision term cannot see the first (the grasped object is cut
out of the occupancy, it moves with the hand) and exempts the fingers near the grasp, so
this check is the only one that looks there.

**The gripper** (frames: TCP = the robot's TCP frame, z approach, y the jaw axis; world =
robot base; metres): the collision geometry of the description's gripper links on the
last joint, each primitive as a convex polytope ``{x : A x <= b}`` in the TCP frame
(boxes exactly, meshes by their convex hull, which contains them). The jaw primitives
(on a gripper link other than the first, off the TCP's x-z plane by more than 5 mm) are
modelled locked at the jaw maximum; at an opening ``w`` each moves along TCP y by
``side (w - jaw_max) / 2`` (``side`` the sign of its centre's y).

**Penetration** of a point set into the gripper: for each point inside a polytope, its
distance to the polytope's nearest face (how far it would have to move to be out); the
deepest such point. The object's own cloud is checked at the grasp and at
``APPROACH_STEPS`` poses back along the approach (TCP -z) up to the pre-grasp offset: a
finger that passes through a thin visible surface is inside its points somewhere on the
way, even when at the grasp it lies wholly behind them. The part between the jaws lies
between the fingers' inner faces and so never inside a finger while the opening exceeds
its width: no segmentation of "the gripped part" is needed. The jaws are grown by
``JAW_MARGIN_M`` for this check (a clearance, not just no contact). The scene's
occupancy is checked at the grasp: its signed distance (conservative by a voxel
diagonal) at points every ``SURFACE_STEP_M`` on the exact hand and jaw geometry.

**Openings tried** (:func:`openings`), widest first: the jaw maximum, then narrower down
to the gripped part's worst-case width across the jaws (over its opening direction's
uncertainty) plus ``MIN_CLEARANCE_M`` and twice the anchor's position sigma on each
side. A narrower opening is as good a grasp when the fingers still pass the part with
that clearance; a real user opens a gripper just wider than what it will close on.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from strep.grounding.occupancy import SceneOccupancy
    from strep.optimize.robot import RobotModel
    from strep.optimize.scene_collision import Clusters
    from strep.skill.models import GraspUncertainty

#: Clearance kept on each side of the gripped part at the narrowest opening, m.
MIN_CLEARANCE_M = 0.008
#: Intermediate openings between the jaw maximum and the narrowest one.
OPENING_STEPS = 3
#: Poses checked along the approach, the grasp included.
APPROACH_STEPS = 6
#: The jaws keep this clearance from the object's own cloud beside the gripped part, m.
JAW_MARGIN_M = 0.003
#: A point this deep (past the margin) counts, m; at least 2x the scene's depth noise.
OWN_TOL_M = 0.001
#: A jaw primitive lies at least this far off the TCP x-z plane, m.
JAW_OFFSET_M = 0.005
#: Spacing of the points on the gripper's exact geometry checked against the scene, m.
SURFACE_STEP_M = 0.004
#: Points farther than this from the TCP cannot touch the gripper, m.
REACH_M = 0.3
#: A bound decides a fit check's verdict only when it clears the tolerance by this much,
#: m: far above the rounding by which a point transformed in a batch of another size may
#: differ (~1e-16 m); within it the check itself runs (:func:`fits_any`).
DECIDE_MARGIN_M = 1e-9


@dataclass(frozen=True)
class GripperHulls:
    """The gripper's collision primitives as polytopes in the TCP frame.

    ``A[k]`` (F_k, 3) unit outward face normals and ``b[k]`` (F_k,) offsets, m (inside:
    ``A x <= b``); ``side`` (K,) 0 for the hand, +1 / -1 for a jaw on TCP +y / -y;
    ``link`` (K,) the link each belongs to; ``jaw_max_m`` the opening they are given at;
    ``surface[k]`` (P_k, 3) points on the exact primitive (its mesh or box), TCP frame;
    ``clusters`` those points (in :meth:`surface_at`'s order) grouped into balls per
    primitive (:func:`strep.optimize.scene_collision.make_clusters`, ``joint`` = the
    primitive), for skipping the balls provably clear of the scene in :func:`check_fit`.
    """

    A: tuple[np.ndarray, ...]
    b: tuple[np.ndarray, ...]
    side: np.ndarray
    link: tuple[str, ...]
    jaw_max_m: float
    surface: tuple[np.ndarray, ...] = ()
    clusters: Clusters | None = None

    def jaw_shift(self, k: int, width_m: float) -> np.ndarray:
        """Translation (3,) of primitive k from the jaw maximum to opening ``width_m``."""
        return np.array([0.0, self.side[k] * 0.5 * (width_m - self.jaw_max_m), 0.0])

    @functools.cached_property
    def surface_all(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(every primitive's surface points at the jaw maximum (P, 3), primitive (P,),
        the largest distance of a point of any primitive from the TCP, m: the vertices
        of every hull and box are among the points)."""
        pts = np.vstack(self.surface) if self.surface else np.zeros((0, 3))
        idx = np.concatenate([np.full(len(p), k) for k, p in enumerate(self.surface)])
        radius = float(np.max(np.linalg.norm(pts, axis=1), initial=0.0))
        return pts, idx.astype(int), radius

    def surface_at(self, width_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(points (P, 3) on every primitive at opening ``width_m``, primitive index (P,))."""
        pts = [p + self.jaw_shift(k, width_m) for k, p in enumerate(self.surface)]
        idx = [np.full(len(p), k) for k, p in enumerate(self.surface)]
        return np.vstack(pts), np.concatenate(idx)

    def at_opening(self, width_m: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """(A, b) of every primitive with the jaws at opening ``width_m`` (m)."""
        out = []
        for k, (A, b) in enumerate(zip(self.A, self.b, strict=True)):
            out.append((A, b + A @ self.jaw_shift(k, width_m)))  # A (x - d) <= b
        return out


def box_polytope(T: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of a box with half sides ``half`` (3,) placed by ``T`` (4, 4)."""
    R, t = np.asarray(T[:3, :3], float), np.asarray(T[:3, 3], float)
    A = np.vstack([R.T, -R.T])  # rows: +-(box axes)
    h = np.asarray(half, float)
    b = np.concatenate([R.T @ t + h, -(R.T @ t) + h])
    return A, b


def hull_polytope(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of the convex hull of ``points`` (N, 3), duplicate faces merged."""
    from scipy.spatial import ConvexHull

    eq = ConvexHull(np.asarray(points, float)).equations  # n x + c <= 0 inside
    eq = np.unique(np.round(eq, 9), axis=0)
    return eq[:, :3], -eq[:, 3]


def inside_depth(A: np.ndarray, b: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Depth of each point (N, 3) inside the polytope ``A x <= b``: the distance to its
    nearest face, 0 outside (N,), m."""
    if points.shape[0] == 0:
        return np.zeros(0)
    slack = b[None, :] - points @ A.T  # (N, F) distance inside each face
    return np.maximum(slack.min(axis=1), 0.0)


#: Directions of the faces :func:`screen_faces` picks (the box around a polytope).
_SCREEN_DIRS = np.vstack([np.eye(3), -np.eye(3)])


def screen_faces(A: np.ndarray) -> np.ndarray:
    """Indices of the faces of ``A x <= b`` whose normals are closest to +-x, +-y, +-z:
    a point outside any of them is outside the polytope (for :func:`penetration`)."""
    return np.unique(np.argmax(A @ _SCREEN_DIRS.T, axis=0))


def _candidates(A: np.ndarray, b: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The points (M, 3) of ``pts`` that may lie inside ``A x <= b``: those inside the
    faces of :func:`screen_faces` (the others are outside, at depth 0). Only worth it
    for a polytope with many faces (a mesh hull); a box is returned whole."""
    if A.shape[0] <= 2 * _SCREEN_DIRS.shape[0] or pts.shape[0] == 0:
        return pts
    f = screen_faces(A)
    return pts[np.all(pts @ A[f].T <= b[f], axis=1)]


def penetration(
    polytopes: list[tuple[np.ndarray, np.ndarray]],
    points_tcp: np.ndarray,
    side: np.ndarray | None = None,
    open_m: float | None = None,
) -> tuple[float, int | None]:
    """(deepest point inside any polytope, m; that polytope's index or None).

    With ``side`` (K,) and ``open_m``: a jaw polytope (side +-1) counts only the points
    on its own side beyond the jaw's inner face (``side * y >= open_m / 2``); the points
    between the jaws are the gripped part. Points outside a few of a polytope's faces
    (:func:`screen_faces`) are left out before its depths are computed: they are at
    depth 0, which never raises the deepest, so the result is the same."""
    jaws = side is not None and open_m is not None
    depths = [
        _deepest(A, b, points_tcp, int(side[k]) if jaws else 0, open_m)  # type: ignore[index]
        for k, (A, b) in enumerate(polytopes)
    ]
    return _first_deepest(depths)


def _deepest(
    A: np.ndarray, b: np.ndarray, points_tcp: np.ndarray, side: int, open_m: float | None
) -> float | None:
    """The deepest of ``points_tcp`` (N, 3) in ``A x <= b``, m (None: no point left), a
    jaw (``side`` +-1) counting only the points beyond its inner face at ``open_m``."""
    pts = points_tcp
    if side != 0 and open_m is not None:
        pts = pts[side * pts[:, 1] >= 0.5 * open_m]
    d = inside_depth(A, b, _candidates(A, b, pts))
    return float(d.max()) if d.size else None


def _first_deepest(depths: list[float | None]) -> tuple[float, int | None]:
    """(the largest of ``depths`` above 0, the first index holding it; 0 and None when
    none is above 0): :func:`penetration`'s answer from each polytope's deepest point."""
    best, where = 0.0, None
    for k, d in enumerate(depths):
        if d is not None and d > best:
            best, where = d, k
    return best, where


def to_tcp(T_world_tcp: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """World points (N, 3) in the TCP frame, those within ``REACH_M`` of the TCP only."""
    T = np.asarray(T_world_tcp, float)
    p = np.asarray(points_world, float).reshape(-1, 3)
    p = p[np.linalg.norm(p - T[:3, 3], axis=1) < REACH_M]
    return (p - T[:3, 3]) @ T[:3, :3]


def openings(unc: GraspUncertainty | None, jaw_max_m: float) -> list[float]:
    """Openings to try, widest first (module docstring); only the jaw maximum when the
    part's width across the jaws was not measured."""
    if unc is None or unc.width_worst_m is None:
        return [float(jaw_max_m)]
    side = MIN_CLEARANCE_M + 2.0 * float(unc.position_sigma_m)
    narrow = float(unc.width_worst_m) + 2.0 * side
    if narrow >= jaw_max_m:
        return [float(jaw_max_m)]
    return [float(w) for w in np.linspace(jaw_max_m, narrow, OPENING_STEPS + 1)]


@dataclass(frozen=True)
class GripperFit:
    """The open gripper at one grasp pose: ``open_m`` the opening, ``own_m`` / ``scene_m``
    the deepest own-cloud point / occupied voxel in it (m), the links they are in."""

    open_m: float
    own_m: float
    scene_m: float
    own_link: str | None = None
    scene_link: str | None = None
    fits: bool = True

    def describe(self) -> str:
        parts = []
        if self.own_link is not None:
            parts.append(
                f"{self.own_link} {self.own_m * 1000:.1f} mm into the grasped object's own "
                "cloud beside the gripped part"
            )
        if self.scene_link is not None:
            parts.append(f"{self.scene_link} {self.scene_m * 1000:.1f} mm into the scene")
        clear = "clear" if not parts else "; ".join(parts)
        return f"open {self.open_m * 1000:.0f} mm: {clear}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "open_m": round(self.open_m, 5),
            "own_penetration_m": round(self.own_m, 5),
            "own_link": self.own_link,
            "scene_penetration_m": round(self.scene_m, 5),
            "scene_link": self.scene_link,
            "fits": self.fits,
        }


def check_fit(
    hulls: GripperHulls,
    T_world_tcp: np.ndarray,
    open_m: float,
    own_points_world: np.ndarray,
    occupancy: SceneOccupancy | None,
    *,
    approach_m: float = 0.1,
    own_tol_m: float = OWN_TOL_M,
    scene_tol_m: float = 0.005,
    jaw_margin_m: float = JAW_MARGIN_M,
) -> GripperFit:
    """The open gripper at ``T_world_tcp`` (4, 4): own cloud along the approach (the jaws
    grown by ``jaw_margin_m``), scene occupancy at the grasp (module docstring)."""
    T = np.asarray(T_world_tcp, float)
    way = _Approach(hulls, T, approach_m, own_points_world, jaw_margin_m)
    return _check_at(way, open_m, occupancy, own_tol_m, scene_tol_m)


def _check_at(
    way: _Approach,
    open_m: float,
    occupancy: SceneOccupancy | None,
    own_tol_m: float,
    scene_tol_m: float,
) -> GripperFit:
    """:func:`check_fit` at opening ``open_m`` (m) along the approach ``way``."""
    hulls = way.hulls
    own, own_k = 0.0, None
    for i in range(len(way.offsets)):
        d, k = way.penetration(i, open_m)
        if d > own:
            own, own_k = d, k
    scene, scene_k = 0.0, None
    if occupancy is not None and hulls.surface:
        scene, scene_k = _scene_penetration(hulls, way.T, open_m, occupancy)
    own_bad = own > own_tol_m
    scene_bad = scene > scene_tol_m
    return GripperFit(
        open_m=float(open_m),
        own_m=own,
        scene_m=scene,
        own_link=hulls.link[own_k] if own_bad and own_k is not None else None,
        scene_link=hulls.link[scene_k] if scene_bad and scene_k is not None else None,
        fits=not (own_bad or scene_bad),
    )


class _Approach:
    """The grasped object's own cloud along one approach: the TCP at ``T`` (4, 4, world)
    moved back along its z by each of :func:`_approach_offsets` (m). Holds what does not
    depend on the opening, each computed once when first asked for: the points near the
    approach (:func:`_near_approach`), their TCP-frame coordinates at each pose and the
    deepest of them in each hand primitive (not a jaw: it does not move with the opening
    and is not grown, ``A x <= b + 0``: the same depths at every opening)."""

    def __init__(
        self,
        hulls: GripperHulls,
        T: np.ndarray,
        approach_m: float,
        own_points_world: np.ndarray,
        jaw_margin_m: float,
    ) -> None:
        self.hulls = hulls
        self.T = T
        self.jaw_margin_m = jaw_margin_m
        self.points = _near_approach(hulls, T, approach_m, own_points_world, jaw_margin_m)
        self.offsets = _approach_offsets(approach_m)
        self._tcp: dict[int, np.ndarray] = {}
        self._hand: dict[tuple[int, int], float | None] = {}

    def tcp(self, i: int) -> np.ndarray:
        """The near points (M, 3) in the TCP frame at approach pose ``i``."""
        x = self._tcp.get(i)
        if x is None:
            Ts = self.T.copy()
            Ts[:3, 3] = self.T[:3, 3] - self.offsets[i] * self.T[:3, 2]
            x = self._tcp[i] = to_tcp(Ts, self.points)
        return x

    def deepest(self, i: int, k: int, open_m: float) -> float | None:
        """The deepest near point in primitive ``k`` at approach pose ``i`` and opening
        ``open_m`` (a jaw grown by the margin), m; None when no point is left to test."""
        h = self.hulls
        if h.side[k] == 0:
            key = (i, k)
            if key not in self._hand:
                self._hand[key] = _deepest(h.A[k], h.b[k], self.tcp(i), 0, open_m)
            return self._hand[key]
        A = h.A[k]
        b = h.b[k] + A @ h.jaw_shift(k, open_m) + self.jaw_margin_m  # at_opening, grown
        return _deepest(A, b, self.tcp(i), int(h.side[k]), open_m)

    def penetration(self, i: int, open_m: float) -> tuple[float, int | None]:
        """:func:`penetration` of the grown primitives at opening ``open_m`` and pose ``i``."""
        return _first_deepest([self.deepest(i, k, open_m) for k in range(len(self.hulls.A))])

    def exceeds(self, tol_m: float, open_m: float | None) -> bool:
        """Is some near point deeper than ``tol_m`` at some pose: in a hand primitive
        (``open_m`` None) or in a jaw at ``open_m``? The same depths as :meth:`penetration`,
        stopping at the first one over."""
        if tol_m < 0.0:  # the deepest is 0 with no point inside, as in check_fit
            return True
        ks = [k for k in range(len(self.hulls.A)) if (self.hulls.side[k] == 0) == (open_m is None)]
        for i in range(len(self.offsets)):
            for k in ks:
                d = self.deepest(i, k, 0.0 if open_m is None else open_m)
                if d is not None and d > tol_m:
                    return True
        return False


def _approach_offsets(approach_m: float) -> list[float]:
    """The TCP's offsets back along its z checked on the approach, m: ``APPROACH_STEPS``
    from 0 to ``approach_m``, each once (one when ``approach_m`` is 0: the same pose six
    times has the same deepest point)."""
    return list(dict.fromkeys(np.linspace(0.0, approach_m, APPROACH_STEPS).tolist()))


def _near_approach(
    hulls: GripperHulls,
    T: np.ndarray,
    approach_m: float,
    points_world: np.ndarray,
    jaw_margin_m: float,
) -> np.ndarray:
    """The points (M, 3) of ``points_world`` that may lie inside the gripper at some pose
    of the approach (the TCP at ``T`` moved back along its z by up to ``approach_m``): those
    within the gripper's radius of that segment. The radius bounds every primitive at
    every opening (the surface points' largest distance from the TCP, plus half the jaw
    range the jaws move by and a grown box's corner, sqrt(3) times the margin); a point
    farther is outside at every pose (depth 0), so leaving it out changes no depth."""
    p = np.asarray(points_world, float).reshape(-1, 3)
    radius = hulls.surface_all[2] + 0.5 * hulls.jaw_max_m + np.sqrt(3.0) * jaw_margin_m + 1e-6
    a, z = T[:3, 3], -T[:3, 2]
    rel = p - a
    along = np.clip(rel @ z, 0.0, max(approach_m, 0.0))
    gap = rel - along[:, None] * z[None]
    return p[np.einsum("ij,ij->i", gap, gap) <= radius * radius]


def _near_clusters(
    hulls: GripperHulls, T: np.ndarray, open_m: float, occupancy: SceneOccupancy
) -> tuple[np.ndarray, np.ndarray] | None:
    """(per ball of ``hulls.clusters`` at ``T`` and opening ``open_m``: may it hold a point
    inside the scene (C,) bool, the signed distance at its centre (C,) m), or None when
    there is no bound (no balls, or a field without a finite Lipschitz constant).

    A ball whose centre is farther from the scene than the field's Lipschitz constant
    times its radius (:attr:`SceneOccupancy.lipschitz`) holds no point inside it."""
    cl = hulls.clusters
    L = occupancy.lipschitz
    if cl is None or not cl.radius.size or not np.isfinite(L):
        return None
    shift = np.zeros((cl.joint.size, 3))
    shift[:, 1] = hulls.side[cl.joint] * 0.5 * (open_m - hulls.jaw_max_m)  # jaw_shift
    centres = (cl.centre + shift) @ T[:3, :3].T + T[:3, 3]
    dc, _ = occupancy.distance(centres, gradient=False)
    return ~(dc - L * cl.radius > 1e-9), dc


def _surface_sdf(
    hulls: GripperHulls,
    T: np.ndarray,
    open_m: float,
    occupancy: SceneOccupancy,
    keep: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(the signed distance (N,) m at the surface points ``keep`` (N,) of the gripper at
    ``T`` and opening ``open_m``, their primitives (N,))."""
    surf, idx, _ = hulls.surface_all
    idx = idx[keep]
    pts = surf[keep]  # = surface_at(open_m)[0][keep]: the jaws moved along TCP y
    pts[:, 1] += hulls.side[idx] * 0.5 * (open_m - hulls.jaw_max_m)
    sdf, _ = occupancy.distance(pts @ T[:3, :3].T + T[:3, 3], gradient=False)
    return sdf, idx


def _members(hulls: GripperHulls, picked: np.ndarray) -> np.ndarray:
    """The surface point indices (sorted) of the balls ``picked`` of ``hulls.clusters``."""
    assert hulls.clusters is not None
    _, members = hulls.clusters.members(np.zeros(picked.size, int), picked)
    return np.sort(members)


def _scene_penetration(
    hulls: GripperHulls,
    T: np.ndarray,
    open_m: float,
    occupancy: SceneOccupancy,
    *,
    hand_only: bool = False,
) -> tuple[float, int | None]:
    """(deepest point of the gripper's surface in the occupancy at ``T``, m; its
    primitive or None): -min of the signed distance at the surface points, when negative.
    ``hand_only``: the primitives that are not jaws (their points do not depend on
    ``open_m``).

    The balls of points that hold no point inside the scene (:func:`_near_clusters`) are
    not looked up; the distance is per point, so the deepest point and its index are
    those of the look-up of every point."""
    near = _near_clusters(hulls, T, open_m, occupancy)
    if near is not None:
        assert hulls.clusters is not None
        mask = near[0]
        if hand_only:
            mask &= hulls.side[hulls.clusters.joint] == 0
        picked = np.nonzero(mask)[0]
        if picked.size == 0:
            return 0.0, None
        keep = _members(hulls, picked)
    else:
        idx = hulls.surface_all[1]
        keep = np.nonzero(hulls.side[idx] == 0)[0] if hand_only else np.arange(idx.size)
    if keep.size == 0:
        return 0.0, None
    sdf, idx = _surface_sdf(hulls, T, open_m, occupancy, keep)
    k = int(np.argmin(sdf))
    if float(sdf[k]) < 0.0:
        return -float(sdf[k]), int(idx[k])
    return 0.0, None


def _hand_deeper(
    hulls: GripperHulls, T: np.ndarray, open_m: float, occupancy: SceneOccupancy, tol_m: float
) -> bool:
    """Is a point of the hand (not a jaw) at ``T`` proven deeper than ``tol_m`` in the
    scene: one of the near ball whose centre is deepest (:func:`_near_clusters`) deeper
    than ``tol_m + DECIDE_MARGIN_M``? (Then the hand part of :func:`_scene_penetration`,
    which looks that point up too, is over ``tol_m``.) False: not proven."""
    near = _near_clusters(hulls, T, open_m, occupancy)
    if near is None:
        return False
    assert hulls.clusters is not None
    mask, dc = near
    hand = np.nonzero(mask & (hulls.side[hulls.clusters.joint] == 0))[0]
    if hand.size == 0:
        return False
    first = hand[np.argmin(dc[hand])]
    sdf, _ = _surface_sdf(hulls, T, open_m, occupancy, _members(hulls, np.array([first])))
    return bool(sdf.size) and float(sdf.min()) < -(tol_m + DECIDE_MARGIN_M)


def _jaws_clear(
    hulls: GripperHulls, T: np.ndarray, open_m: float, occupancy: SceneOccupancy, tol_m: float
) -> bool | None:
    """Are the jaws' surface points at ``T`` and opening ``open_m`` no deeper than ``tol_m``
    in the scene: True when all near ones (:func:`_near_clusters`) are shallower than
    ``tol_m - DECIDE_MARGIN_M``, False when one is deeper than ``tol_m + DECIDE_MARGIN_M``,
    None when undecided (within the margin of ``tol_m``, or no bound)."""
    near = _near_clusters(hulls, T, open_m, occupancy)
    if near is None:
        return None
    assert hulls.clusters is not None
    jaw = np.nonzero(near[0] & (hulls.side[hulls.clusters.joint] != 0))[0]
    if jaw.size == 0:
        return True
    sdf, _ = _surface_sdf(hulls, T, open_m, occupancy, _members(hulls, jaw))
    if sdf.size == 0:
        return True
    low = float(sdf.min())
    if low < -(tol_m + DECIDE_MARGIN_M):
        return False
    return True if low > -(tol_m - DECIDE_MARGIN_M) else None


@dataclass
class FitSearch:
    """What :func:`best_opening` tried at one pose: every opening's fit, widest first."""

    tried: list[GripperFit] = field(default_factory=list)

    @property
    def fit(self) -> GripperFit | None:
        return next((f for f in self.tried if f.fits), None)

    def worst_case(self) -> GripperFit:
        """The least bad opening (for the reason of a rejection)."""
        return min(self.tried, key=lambda f: f.own_m + f.scene_m)


def best_opening(
    hulls: GripperHulls,
    T_world_tcp: np.ndarray,
    widths: list[float],
    own_points_world: np.ndarray,
    occupancy: SceneOccupancy | None,
    *,
    approach_m: float = 0.1,
    own_tol_m: float = OWN_TOL_M,
    scene_tol_m: float = 0.005,
    jaw_margin_m: float = JAW_MARGIN_M,
) -> FitSearch:
    """:func:`check_fit` at each opening of ``widths`` in turn until one fits (the own
    cloud along the approach and the hand's depths in it computed once for all)."""
    T = np.asarray(T_world_tcp, float)
    way = _Approach(hulls, T, approach_m, own_points_world, jaw_margin_m)
    out = FitSearch()
    for w in widths:
        out.tried.append(_check_at(way, w, occupancy, own_tol_m, scene_tol_m))
        if out.tried[-1].fits:
            break
    return out


def fits_any(
    hulls: GripperHulls,
    T_world_tcp: np.ndarray,
    widths: list[float],
    own_points_world: np.ndarray,
    occupancy: SceneOccupancy | None,
    *,
    approach_m: float = 0.1,
    own_tol_m: float = OWN_TOL_M,
    scene_tol_m: float = 0.005,
) -> bool:
    """``best_opening(...).fit is not None``, the same answer decided sooner (for
    screening poses; :func:`best_opening` says why): every test below must pass for
    some opening, so their order changes no answer. The hand first: its primitives do
    not move with the opening and are not grown, so a hand in the scene or in the own
    cloud beyond the tolerance fails every opening; in the scene proven by the near ball
    whose centre is deepest (:func:`_hand_deeper`), then in the own cloud. Then per
    opening, widest first: the jaws in the own cloud (the same depths as
    :func:`check_fit`, stopping at the first over the tolerance); for the first opening
    whose jaws pass, the hand's exact scene check; then the scene at that opening, from
    the jaws' points alone when they and the hand clear the tolerance by
    ``DECIDE_MARGIN_M`` (:func:`_jaws_clear`), else by :func:`check_fit`'s scene check."""
    T = np.asarray(T_world_tcp, float)
    scene = occupancy is not None and bool(hulls.surface)
    if scene:
        assert occupancy is not None
        if _hand_deeper(hulls, T, float(widths[0]), occupancy, scene_tol_m):
            return False
    way = _Approach(hulls, T, approach_m, own_points_world, JAW_MARGIN_M)
    if way.exceeds(own_tol_m, None):
        return False
    hand_m: float | None = None
    for w in widths:
        if way.exceeds(own_tol_m, w):
            continue
        if occupancy is None or not scene:
            return True
        if hand_m is None:
            hand_m, _ = _scene_penetration(hulls, T, float(widths[0]), occupancy, hand_only=True)
            if hand_m > scene_tol_m:
                return False
        clear = None
        if hand_m <= scene_tol_m - DECIDE_MARGIN_M:
            clear = _jaws_clear(hulls, T, w, occupancy, scene_tol_m)
        if clear is None:
            clear = not _scene_penetration(hulls, T, w, occupancy)[0] > scene_tol_m
        if clear:
            return True
    return False


def gripper_hulls(robot: RobotModel) -> GripperHulls:
    """The (cached per process and robot) :class:`GripperHulls` of ``robot``."""
    desc = robot.description
    key = desc.model_dump_json() if desc is not None else str(robot.urdf_path)
    return _gripper_hulls(key, robot)


@lru_cache(maxsize=4)
def _gripper_hulls(key: str, robot: RobotModel) -> GripperHulls:
    from strep.optimize.collision import box_surface, collision_geometry, triangle_samples
    from strep.optimize.scene_collision import make_clusters

    desc = robot.description
    model = robot.model
    geom = collision_geometry(robot)
    last = int(model.njoints) - 1
    tcp = model.frames[robot.tcp_frame_id]
    if int(tcp.parentJoint) != last:
        raise ValueError(f"{robot.name}: the TCP frame is not on the last joint")
    T_joint_tcp = np.asarray(tcp.placement.homogeneous)
    T_tcp_joint = np.linalg.inv(T_joint_tcp)
    pads = {p.name for p in desc.gripper.pads} if desc is not None else set()
    links = list(desc.gripper.links) if desc is not None else []
    A: list[np.ndarray] = []
    b: list[np.ndarray] = []
    side: list[int] = []
    names: list[str] = []
    surface: list[np.ndarray] = []
    for obj in geom.geometryObjects:
        if int(obj.parentJoint) != last:
            continue
        link = str(obj.name) if obj.name in pads else str(model.frames[obj.parentFrame].name)
        if link not in links and link not in pads:
            continue
        T = T_tcp_joint @ np.asarray(obj.placement.homogeneous)
        g = obj.geometry
        if hasattr(g, "halfSide"):
            Ak, bk = box_polytope(T, np.asarray(g.halfSide, float))
            centre = T[:3, 3]
            local = box_surface(np.asarray(g.halfSide, float), SURFACE_STEP_M)
        else:
            raw = np.asarray(g.vertices(), float)
            local = np.vstack([raw, triangle_samples(g, SURFACE_STEP_M)])
            n_slabs = desc.gripper.fit_slabs.get(link, 1) if desc is not None else 1
            if n_slabs > 1:  # a concave mesh: one hull per slab of its surface samples
                for piece in slab_pieces(local @ T[:3, :3].T + T[:3, 3], n_slabs):
                    Ak, bk = hull_polytope(piece)
                    A.append(Ak)
                    b.append(bk)
                    side.append(_jaw_side(link, piece.mean(axis=0), pads, links))
                    names.append(link)
                    surface.append(piece)
                continue
            v = raw @ T[:3, :3].T + T[:3, 3]
            Ak, bk = hull_polytope(v)
            centre = v.mean(axis=0)
        surface.append(local @ T[:3, :3].T + T[:3, 3])
        A.append(Ak)
        b.append(bk)
        side.append(_jaw_side(link, centre, pads, links))
        names.append(link)
    if not A:
        raise ValueError(f"{robot.name}: no gripper collision geometry on the last joint")
    primitive = np.concatenate([np.full(len(p), k) for k, p in enumerate(surface)])
    return GripperHulls(
        tuple(A),
        tuple(b),
        np.array(side),
        tuple(names),
        float(robot.gripper_max_opening),
        tuple(surface),
        make_clusters(primitive, np.vstack(surface)),
    )


def _jaw_side(link: str, centre: np.ndarray, pads: set[str], links: list[str]) -> int:
    """+1 / -1 for a jaw primitive on TCP +y / -y (a pad, or on a gripper link other than
    the first, its centre off the TCP's x-z plane by > JAW_OFFSET_M), 0 for the hand."""
    jaw = (link in pads or (links and link != links[0])) and abs(centre[1]) > JAW_OFFSET_M
    return int(np.sign(centre[1])) if jaw else 0


def slab_pieces(points: np.ndarray, n: int) -> list[np.ndarray]:
    """``points`` (P, 3) in ``n`` slabs of equal length along their principal axis, each
    slab extended by ``SURFACE_STEP_M`` on both sides (so that the hulls of neighbouring
    slabs overlap where the surface crosses from one to the other)."""
    c = points - points.mean(axis=0)
    axis = np.linalg.svd(c, full_matrices=False)[2][0]
    t = c @ axis
    edges = np.linspace(t.min(), t.max(), n + 1)
    out = []
    for lo, hi in itertools.pairwise(edges):
        m = (t >= lo - SURFACE_STEP_M) & (t <= hi + SURFACE_STEP_M)
        if m.sum() >= 4:
            out.append(points[m])
    return out
