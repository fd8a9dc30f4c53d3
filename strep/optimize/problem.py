"""From an ObjectReference and a grasp to the optimizer's knots and terms.

Knots sub-sample the reference (at most ``max_knots``, spread evenly, every phase's
first sample included); each knot tracks one reference sample. For a grasp with TCP pose
``T_world_tcp_grasp`` and initial object pose ``T_world_obj0`` the rigid no-slip grasp
is ``T_tcp_obj = inv(T_world_tcp_grasp) @ T_world_obj0``; the TCP target of a knot is
``T_hat_obj @ inv(T_tcp_obj)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from strep.geometry.se3 import rotation_angle
from strep.optimize.collision import SphereModel
from strep.optimize.linear_terms import JerkBuilder, JointCentringBuilder, SmoothnessBuilder
from strep.optimize.protocol import Term, TermBuilder, TermInputs
from strep.optimize.scene_term import SceneBuilder
from strep.optimize.settings import OptimizerSettings
from strep.optimize.terms import GraspBuilder, SelfCollisionBuilder, TableBuilder, TrackingBuilder
from strep.transfer.reference import ObjectReference
from strep.vocab import Relation

if TYPE_CHECKING:
    from strep.grounding.occupancy import SceneOccupancy
    from strep.optimize.robot import RobotModel


@dataclass(frozen=True)
class KnotSchedule:
    """``sample_index`` (T,) reference sample per knot; ``time_s`` (T,) at the reference
    fps; ``dt`` (T-1,) knot spacing, s; ``phase`` (T,) phase index per knot."""

    sample_index: np.ndarray
    time_s: np.ndarray
    dt: np.ndarray
    phase: np.ndarray

    @property
    def n_knots(self) -> int:
        return int(self.sample_index.shape[0])


def knot_schedule(reference: ObjectReference, max_knots: int) -> KnotSchedule:
    """At most ``max_knots`` knots spread over the samples, phase starts included."""
    n = reference.n_samples
    if n < 2:
        raise ValueError("the object reference needs at least 2 samples")
    if n <= max_knots:
        idx = np.arange(n)
    else:
        starts = np.concatenate([[0], np.nonzero(np.diff(reference.phase))[0] + 1])

        def pick(budget: int) -> np.ndarray:
            even = np.round(np.linspace(0, n - 1, budget)).astype(int)
            return np.unique(np.concatenate([even, starts]))

        budget = max(max_knots - starts.size, 2)
        idx = pick(budget)
        while idx.size < max_knots and budget < max_knots:  # starts that coincide
            budget += 1
            trial = pick(budget)
            if trial.size > max_knots:
                break
            idx = trial
        while idx.size > max_knots and budget > 2:
            budget -= 1
            idx = pick(budget)
    t = idx / float(reference.fps)
    return KnotSchedule(sample_index=idx, time_s=t, dt=np.diff(t), phase=reference.phase[idx])


def grasp_transform(T_world_tcp_grasp: np.ndarray, T_world_obj0: np.ndarray) -> np.ndarray:
    """T_tcp_obj = inv(T_world_tcp_grasp) @ T_world_obj0 (rigid no-slip grasp)."""
    return np.linalg.inv(T_world_tcp_grasp) @ T_world_obj0


def object_lowest_z(T_world_obj: np.ndarray, points_obj: np.ndarray) -> np.ndarray:
    """(N,) lowest world z of the object points for poses (N, 4, 4)."""
    if points_obj.shape[0] == 0:
        return T_world_obj[:, 2, 3].copy()
    z = np.einsum("nj,kj->nk", T_world_obj[:, 2, :3], points_obj) + T_world_obj[:, 2, 3][:, None]
    return z.min(axis=1)


#: The terms of the paper's problem, in report order (a new term: one builder more).
DEFAULT_BUILDERS: tuple[TermBuilder, ...] = (
    TrackingBuilder(),
    GraspBuilder(),
    SelfCollisionBuilder(),
    TableBuilder(),
    SceneBuilder(),
    SmoothnessBuilder(),
    JerkBuilder(),
    JointCentringBuilder(),
)


def build_terms(
    reference: ObjectReference,
    schedule: KnotSchedule,
    *,
    T_tcp_obj: np.ndarray,
    T_world_tcp_grasp: np.ndarray,
    settings: OptimizerSettings,
    spheres: SphereModel,
    object_points_obj: np.ndarray,
    table_z: float,
    occupancy: SceneOccupancy | None = None,
    robot: RobotModel | None = None,
    dt: np.ndarray | None = None,
    builders: Sequence[TermBuilder] = DEFAULT_BUILDERS,
) -> list[Term]:
    """The cost/constraint terms of one grasp candidate from ``builders`` (order = report
    order); with an ``occupancy`` of the deployment scene also the scene-collision term
    (for ``robot``, default the Panda). ``dt`` (T-1,) the knot spacing after time
    scaling (default the schedule's)."""
    if robot is None:
        from strep.optimize.robot import load_panda

        robot = load_panda()
    inputs = TermInputs(
        reference=reference,
        schedule=schedule,
        settings=settings,
        T_tcp_obj=T_tcp_obj,
        T_world_tcp_grasp=T_world_tcp_grasp,
        dt=schedule.dt if dt is None else np.asarray(dt, dtype=float),
        robot=robot,
        spheres=spheres,
        object_points_obj=object_points_obj,
        table_z=float(table_z),
        occupancy=occupancy,
    )
    return [term for b in builders for term in b.build(inputs)]


def subsample_points(points: np.ndarray | None, k: int) -> np.ndarray:
    """Farthest-point subsample of object points (K, 3) to at most k (deterministic)."""
    if points is None or k == 0:
        return np.zeros((0, 3))
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if pts.shape[0] <= k:
        return pts
    chosen = [int(np.argmin(pts[:, 2]))]  # start from the lowest point (contact)
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pts - pts[i], axis=1))
    return pts[chosen]


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """(n,) geodesic angles of R_a^T R_b for rotations (n, 3, 3), degrees."""
    return rotation_angle(R_a, R_b, degrees=True)


def axis_error_deg(a: np.ndarray, v: np.ndarray, relation: Relation) -> np.ndarray:
    """(n,) angle of the controlled axis a (n, 3) from its required relation to v (3,)."""
    c = np.clip(a @ v, -1.0, 1.0)
    ang = np.degrees(np.arccos(c))
    if relation == Relation.aligned:
        return np.asarray(ang)
    if relation == Relation.anti_aligned:
        return np.asarray(180.0 - ang)
    return np.asarray(np.abs(90.0 - ang))
