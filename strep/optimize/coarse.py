"""Coarse-to-fine solve of one grasp candidate (``problem.coarse_knots``, off by default).

The candidate is first optimized on a coarse knot schedule (at most
``problem.coarse_knots`` knots, :func:`strep.optimize.problem.knot_schedule`, phase
starts kept) with the same terms, limits and SQP; its knots are interpolated in joint
space to the fine knots' times (shape-preserving cubic, PCHIP: it does not overshoot
between knots, so each joint stays within the range of its coarse neighbours and hence
within its limits); the fine SQP starts from there (``optimize_candidate(q_init=...)``)
at the coarse solve's time scale. The coarse schedule's context (QP pattern, OSQP
instance) is built once per reference (:func:`coarse_context`) and shared by the
candidates.

Fallback, so no candidate the direct solve finds feasible is lost to it: a coarse solve
that ends infeasible, or a fine solve from it that ends infeasible, is followed by the
direct solve (the per-knot IK guess), whose result is returned. The CPU of every stage
is the candidate's (``select_grasp`` times the whole call). Grasps turned about their bar
(:func:`strep.optimize.scene_variants.turn_about_bar`, when the open gripper does not fit
or is in the scene at the grasp) take the direct solve. Measured in
``docs/optimizer.md``, "Coarse-to-fine solve".
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import numpy as np
from scipy.interpolate import PchipInterpolator

from strep.optimize.ik import solve_ik, solve_ik_multistart
from strep.optimize.problem import grasp_transform
from strep.optimize.result import CandidateResult
from strep.optimize.sqp import OptimizerContext, guess_time_scale, initial_knots, optimize_candidate


def coarse_context(ctx: OptimizerContext) -> OptimizerContext | None:
    """The context of ``ctx``'s reference on at most ``problem.coarse_knots`` knots (the
    same robot, scene, object points, builders; the coarse SQP's ``sqp.tol_cost_rel``
    from ``problem.coarse_tol_cost_rel`` when set); None when the setting is 0 or the
    fine schedule has no more knots than that."""
    s = ctx.settings
    n = s.problem.coarse_knots
    if n <= 0 or ctx.schedule.n_knots <= n:
        return None
    problem = s.problem.model_copy(update={"max_knots": n, "coarse_knots": 0})
    update: dict[str, object] = {"problem": problem}
    if s.problem.coarse_tol_cost_rel > 0:
        update["sqp"] = s.sqp.model_copy(update={"tol_cost_rel": s.problem.coarse_tol_cost_rel})
    return OptimizerContext.create(
        ctx.reference,
        settings=s.model_copy(update=update),
        object_points_obj=ctx.object_points_obj,
        table_z=ctx.table_z,
        panda=ctx.panda,
        occupancy=ctx.occupancy,
        builders=ctx.builders,
    )


def interpolate_knots(
    Q_coarse: np.ndarray,
    t_coarse: np.ndarray,
    t_fine: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
) -> np.ndarray:
    """Joint knots Q_coarse (Tc, nj) [rad] at times t_coarse (Tc,) [s, increasing]
    interpolated to t_fine (T,) [s] within [t_coarse[0], t_coarse[-1]] by a PCHIP per
    joint (no overshoot), then clipped to [q_lower, q_upper] (nj,) [rad]; (T, nj)."""
    Qc = np.asarray(Q_coarse, dtype=float)
    tc = np.asarray(t_coarse, dtype=float)
    tf = np.clip(np.asarray(t_fine, dtype=float), tc[0], tc[-1])
    Q = PchipInterpolator(tc, Qc, axis=0)(tf)
    return np.asarray(np.clip(Q, q_lower, q_upper))


def optimize_coarse_to_fine(
    ctx: OptimizerContext,
    coarse: OptimizerContext,
    T_world_tcp_grasp: np.ndarray,
    T_world_obj0: np.ndarray,
    *,
    grasp_index: int = 0,
    on_iteration: Callable[[int, float, bool], None] | None = None,
    q_grasp: np.ndarray | None = None,
) -> CandidateResult:
    """The candidate solved on ``coarse``'s knots, then on ``ctx``'s from it (see the
    module docstring; arguments as :func:`strep.optimize.sqp.optimize_candidate`'s);
    the direct solve on ``ctx`` when either stage ends infeasible. The result's notes
    say which path it took and the coarse stage's iterations and CPU."""
    T_grasp = np.asarray(T_world_tcp_grasp, dtype=float)
    start = _direct_guess(ctx, T_grasp, np.asarray(T_world_obj0, dtype=float), q_grasp)
    if start is None:  # the grasp is unreachable: the direct solve says so
        return optimize_candidate(
            ctx, T_grasp, T_world_obj0, grasp_index=grasp_index, q_grasp=q_grasp
        )
    Q_guess, time_scale, guess_notes, missed = start
    if missed < ctx.settings.problem.coarse_min_missed:  # the direct solve, bit for bit
        res = optimize_candidate(
            ctx,
            T_grasp,
            T_world_obj0,
            grasp_index=grasp_index,
            q_init=Q_guess,
            time_scale=time_scale,
            on_iteration=on_iteration,
            q_grasp=q_grasp,
        )
        return dataclasses.replace(res, notes=[*guess_notes, *res.notes])
    c0 = time.process_time()
    res_c = optimize_candidate(
        coarse,
        T_grasp,
        T_world_obj0,
        grasp_index=grasp_index,
        q_init=_resample_linear(Q_guess, ctx.schedule.time_s, coarse.schedule.time_s),
        time_scale=time_scale,
        q_grasp=q_grasp,
    )
    what = (
        f"coarse-to-fine: {coarse.schedule.n_knots} coarse knots, {res_c.iterations} SQP "
        f"iterations ({res_c.status}, {1000 * (time.process_time() - c0):.0f} ms CPU)"
    )
    fine = functools.partial(
        optimize_candidate,
        ctx,
        T_grasp,
        T_world_obj0,
        grasp_index=grasp_index,
        on_iteration=on_iteration,
        q_grasp=q_grasp,
        time_scale=time_scale,
    )
    if res_c.feasible:
        Q0 = interpolate_knots(
            res_c.q,
            coarse.schedule.time_s,
            ctx.schedule.time_s,
            ctx.panda.q_lower,
            ctx.panda.q_upper,
        )
        res = fine(q_init=Q0)
        if res.feasible:
            return dataclasses.replace(
                res, notes=[f"{what}; the fine SQP from it", *guess_notes, *res.notes]
            )
        what += f"; the fine SQP from it ended infeasible after {res.iterations} iterations"
    else:
        what += "; infeasible"
    # the direct solve, bit for bit (its guess and time scale, computed above)
    res = fine(q_init=Q_guess)
    return dataclasses.replace(res, notes=[f"{what}: the direct solve", *guess_notes, *res.notes])


def _direct_guess(
    ctx: OptimizerContext,
    T_grasp: np.ndarray,
    T_world_obj0: np.ndarray,
    q_grasp: np.ndarray | None,
) -> tuple[np.ndarray, float, list[str], int] | None:
    """The direct solve's start on ``ctx``'s knots: the per-knot IK guess Q (T, nj)
    [rad] from the grasp IK (as :func:`strep.optimize.sqp.optimize_candidate` finds
    it), its time scale, their notes and the knots where the IK missed its target; None
    when the grasp IK fails."""
    ik0 = (
        solve_ik(ctx.panda, T_grasp, np.asarray(q_grasp, dtype=float), data=ctx.data)
        if q_grasp is not None
        else solve_ik_multistart(ctx.panda, T_grasp)
    )
    if not ik0.success:
        return None
    notes: list[str] = []
    T_tcp_obj = grasp_transform(T_grasp, T_world_obj0)
    Q, ik_ok = initial_knots(ctx, ik0.q, T_tcp_obj, None, notes)
    return Q, guess_time_scale(ctx, Q, ik_ok, notes), notes, int(np.sum(~ik_ok))


def _resample_linear(Q: np.ndarray, t: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Knots Q (T, nj) at times t (T,) [s], linearly interpolated per joint to t_new."""
    return np.stack([np.interp(t_new, t, Q[:, j]) for j in range(Q.shape[1])], axis=1)
