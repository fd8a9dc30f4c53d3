"""Grasp selection jointly with trajectory optimization (paper Sec. III.E).

For each grasp candidate i (a TCP pose at the initial object pose) the complete joint
trajectory Q_i* is optimized under a rigid no-slip grasp; infeasible candidates are
rejected with reasons; among the feasible ones the lowest *selection cost* wins. The
selection cost is the optimized objective itself,
``lambda_p E_pos + lambda_o E_ori + E_robot`` (penalties included), so a candidate that
tracks the task equally well but needs a smoother, collision-free motion wins.

Shared across candidates: the Panda and sphere models, the knot schedule, the QP
sparsity pattern and one OSQP instance (set up once, then only updated). A candidate
whose grasp pose is unreachable by IK is rejected before any QP is built.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from strep.optimize.parallel import candidate_workers, optimize_parallel
from strep.optimize.result import CandidateResult, Selection
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.transfer.reference import ObjectReference

#: The paper proposes three grasps per object; more than six is almost surely a mistake.
MAX_CANDIDATES = 6


def select_grasp(
    reference: ObjectReference,
    grasp_poses: Sequence[np.ndarray],
    T_world_obj0: np.ndarray,
    *,
    object_points_obj: np.ndarray | None = None,
    table_z: float = 0.0,
    settings: OptimizerSettings | None = None,
    progress: Callable[[int, int, CandidateResult], None] | None = None,
    on_iteration: Callable[[int, int, float, bool], None] | None = None,
) -> Selection:
    """Optimize one trajectory per grasp candidate and choose the feasible cheapest.

    ``grasp_poses``: (4, 4) world-from-TCP poses at grasp (up to 6); ``T_world_obj0``
    (4, 4) the object at the start; ``object_points_obj`` (K, 3) the object's points in
    its frame (table clearance); ``table_z`` the table plane height, m. ``progress`` is
    called as ``progress(i, n, result)`` after each candidate; ``on_iteration`` as
    ``on_iteration(i, iteration, merit, accepted)`` after each SQP iteration of candidate i.
    """
    settings = settings if settings is not None else OptimizerSettings()
    poses = [np.asarray(p, dtype=float) for p in grasp_poses]
    if not poses:
        raise ValueError("select_grasp: no grasp candidates")
    if len(poses) > MAX_CANDIDATES:
        raise ValueError(f"select_grasp: {len(poses)} grasp candidates, at most {MAX_CANDIDATES}")
    for i, p in enumerate(poses):
        if p.shape != (4, 4) or not np.all(np.isfinite(p)):
            raise ValueError(f"select_grasp: grasp candidate {i} is not a finite (4, 4) pose")
    T0 = np.asarray(T_world_obj0, dtype=float)
    if T0.shape != (4, 4) or not np.all(np.isfinite(T0)):
        raise ValueError("select_grasp: T_world_obj0 is not a finite (4, 4) pose")
    ctx = OptimizerContext.create(
        reference, settings=settings, object_points_obj=object_points_obj, table_z=table_z
    )
    workers = candidate_workers(settings, len(poses))
    if workers > 1:
        return _select(optimize_parallel(ctx, poses, T0, workers, progress))
    results: list[CandidateResult] = []
    for i, pose in enumerate(poses):
        step = None
        if on_iteration is not None:

            def step(k: int, merit: float, accepted: bool, i: int = i) -> None:
                on_iteration(i, k, merit, accepted)

        res = optimize_candidate(ctx, pose, T0, grasp_index=i, on_iteration=step)
        results.append(res)
        if progress is not None:
            progress(i, len(poses), res)
    return _select(results)


def _select(results: list[CandidateResult]) -> Selection:
    feasible = [r for r in results if r.feasible]
    chosen = min(feasible, key=lambda r: r.selection_cost).grasp_index if feasible else None
    return Selection(candidates=results, chosen=chosen)
