"""Sequential-QP trajectory optimization of one grasp candidate (paper Sec. III.E).

    Q_i* = argmin_Q  lambda_p E_pos + lambda_o E_ori + E_robot

over the joint knots Q (T, nj), q(0) included and tied to the grasp pose. Each iteration
linearises the nonlinear terms at Q (Gauss-Newton), builds one sparse QP
(:func:`strep.optimize.qp.build_qp`) and solves it with a persistent, warm-started OSQP
instance. Globalisation: Levenberg-Marquardt damping ``mu`` (a trust region in disguise)
plus a box ``|dq| <= max_step``, adapted from the ratio of actual to predicted decrease
of the l1 merit ``cost + rho * violation``; rejected steps raise ``mu``.

The terms come from a list of builders (:mod:`strep.optimize.protocol`; default
:data:`strep.optimize.problem.DEFAULT_BUILDERS`): the loop below evaluates, sums and
reports whatever terms they make and knows none by name. An :class:`OptimizerContext`
holds what grasp candidates share (model, sphere model, knots, term builders, QP
sparsity pattern and OSQP instance).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from strep.geometry.se3 import R_min
from strep.optimize.collision import SphereModel, load_sphere_model
from strep.optimize.ik import (
    IkResult,
    pose_errors,
    solve_ik,
    solve_ik_free_axis,
    solve_ik_multistart,
)
from strep.optimize.kinematics import TrajectoryKinematics, compute_kinematics
from strep.optimize.linear_terms import (
    joint_limit_violations,
    velocity_step_bounds,
    velocity_violations,
)
from strep.optimize.problem import (
    DEFAULT_BUILDERS,
    KnotSchedule,
    axis_error_deg,
    build_terms,
    grasp_transform,
    knot_schedule,
    rotation_angle_deg,
    subsample_points,
)
from strep.optimize.protocol import Residual, Term, TermBuilder, check_residual, combined_layout
from strep.optimize.qp import QpPattern, QpProblem, QpSolver, build_qp
from strep.optimize.result import CandidateResult, PhaseTracking, Status
from strep.optimize.robot import RobotModel, load_panda, tcp_pose
from strep.optimize.settings import OptimizerSettings
from strep.optimize.terms import _ranges
from strep.transfer.reference import ObjectReference, PhaseSpec
from strep.vocab import MotionSource, OrientationMode, Relation

if TYPE_CHECKING:
    from strep.grounding.occupancy import SceneOccupancy

#: Time scaling is capped (beyond this the reference is treated as unusable as timed).
MAX_TIME_SCALE = 20.0


@dataclass
class OptimizerContext:
    """What all grasp candidates of one reference share."""

    panda: RobotModel
    spheres: SphereModel
    reference: ObjectReference
    schedule: KnotSchedule
    settings: OptimizerSettings
    object_points_obj: np.ndarray
    table_z: float
    pattern: QpPattern
    solver: QpSolver
    data: Any
    #: the deployment scene's occupancy (scene-collision term), None without one
    occupancy: SceneOccupancy | None = None
    #: what makes each candidate's terms (their QP layout is in ``pattern``)
    builders: tuple[TermBuilder, ...] = DEFAULT_BUILDERS

    @classmethod
    def create(
        cls,
        reference: ObjectReference,
        *,
        settings: OptimizerSettings,
        object_points_obj: np.ndarray | None,
        table_z: float,
        panda: RobotModel | None = None,
        occupancy: SceneOccupancy | None = None,
        builders: Sequence[TermBuilder] = DEFAULT_BUILDERS,
    ) -> OptimizerContext:
        """``builders``: the terms' builders (default the paper's terms, in report order)."""
        panda = panda if panda is not None else load_panda()
        bad = np.nonzero(~np.all(np.isfinite(reference.T_world_obj), axis=(1, 2)))[0]
        if bad.size:
            raise ValueError(
                f"object reference: non-finite poses at samples {_ranges(bad)} "
                f"(of {reference.n_samples})"
            )
        schedule = knot_schedule(reference, settings.problem.max_knots)
        builders = tuple(builders)
        layout = combined_layout(builders, settings, schedule.n_knots)
        pattern = QpPattern(
            schedule.n_knots, layout.constraints, panda.nq, band=max(layout.width - 1, 0)
        )
        qp = settings.qp
        solver = QpSolver(
            pattern,
            eps_abs=qp.eps_abs,
            eps_rel=qp.eps_rel,
            max_iter=qp.max_iter,
            direct_first=qp.direct_first,
            active_set_rounds=qp.active_set_rounds,
            active_set_max_rows=qp.active_set_max_rows,
            dual_iterations=qp.dual_iterations,
            backend=qp.solver,
        )
        if occupancy is not None:
            # the robot's surface points (per-process cache, 0.12 s CPU for the Panda):
            # built here, once, not inside the first candidate's terms (nor in each of
            # the candidates' forked processes)
            from strep.optimize.scene_collision import surface_points

            surface_points(panda)
        return cls(
            panda=panda,
            spheres=load_sphere_model(panda),
            reference=reference,
            schedule=schedule,
            settings=settings,
            object_points_obj=subsample_points(
                object_points_obj, settings.problem.max_object_points
            ),
            table_z=float(table_z),
            pattern=pattern,
            solver=solver,
            data=panda.new_data(),
            occupancy=occupancy,
            builders=builders,
        )

    def panda_tcp(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) world-from-TCP pose at q (uses the shared Pinocchio data)."""
        return tcp_pose(self.panda, q, self.data)


@dataclass
class _Evaluation:
    kin: TrajectoryKinematics
    residuals: list[Residual]
    cost: float
    violation: float

    def merit(self, rho: float) -> float:
        """l1 exact-penalty merit: cost + rho * (sum of constraint violations)."""
        return self.cost + rho * self.violation


def _evaluate(
    ctx: OptimizerContext,
    terms: Sequence[Term],
    Q: np.ndarray,
    v_step: np.ndarray,
    *,
    jacobian: bool = True,
) -> _Evaluation:
    """All terms at Q: their residuals, the summed cost and constraint violation (the
    terms' and the velocity limits')."""
    kin = compute_kinematics(ctx.panda, Q, ctx.data)
    residuals = [t.evaluate(kin, jacobian=jacobian) for t in terms]
    for res in residuals:
        check_residual(res, kin.n_knots, kin.n_joints)
    cost = sum(r.cost() for r in residuals)
    viol = sum(r.violation() for r in residuals)
    viol += float(np.sum(np.maximum(np.abs(Q[1:] - Q[:-1]) - v_step, 0.0)))  # = np.diff
    return _Evaluation(kin, residuals, cost, viol)


def _constrained_target(R_prev: np.ndarray, spec: PhaseSpec, R_ref: np.ndarray) -> np.ndarray:
    """Object orientation target of one knot for the initial guess (uses the freedom).

    full_tracking (and axis_constrained with fixed_from_video): the reference. free: hold
    the previous orientation. axis_constrained: the smallest rotation of the previous
    orientation that satisfies the axis relation (rotation about the axis stays put).
    """
    if spec.mode == OrientationMode.full_tracking or (
        spec.mode == OrientationMode.axis_constrained and spec.fixed_residual
    ):
        return R_ref
    if spec.mode == OrientationMode.free or spec.axis_object is None or spec.axis_world is None:
        return R_prev
    e = np.asarray(spec.axis_object, float)
    v = np.asarray(spec.axis_world, float)
    a = R_prev @ (e / np.linalg.norm(e))
    v = v / np.linalg.norm(v)
    if spec.relation == Relation.anti_aligned:
        b = -v
    elif spec.relation == Relation.perpendicular:
        b = a - (a @ v) * v
        nb = np.linalg.norm(b)
        if nb < 1e-6:
            b = np.cross(v, [1.0, 0.0, 0.0] if abs(v[0]) < 0.9 else [0.0, 1.0, 0.0])
            nb = np.linalg.norm(b)
        b = b / nb
    else:
        b = v
    return np.asarray(R_min(a, b) @ R_prev)


_EYE3 = np.eye(3)


def _held_axes(spec: PhaseSpec) -> tuple[np.ndarray, list[float]] | None:
    """(the unit object axis e (3,), object frame; the unit target direction b, world) of
    a phase whose guess targets :func:`_constrained_target` turns by ``R_min(R e, b)``
    with b fixed (an aligned or anti-aligned axis_constrained phase not fixed from the
    video), else None."""
    e = _free_axis(spec)
    if e is None or spec.axis_world is None:
        return None
    v = np.asarray(spec.axis_world, float)
    v = v / np.linalg.norm(v)
    b = -v if spec.relation == Relation.anti_aligned else v
    return e / np.linalg.norm(e), b.tolist()


def _axis_held(R_prev: np.ndarray, axes: tuple[np.ndarray, list[float]] | None) -> bool:
    """Whether the orientation ``R_prev`` (3, 3) already holds the phase's axis on its
    direction (``axes`` from :func:`_held_axes`): then ``R_min(R_prev e, b)`` is the
    identity (its branch ``s < 1e-9``, ``cos > 0``) and :func:`_constrained_target`
    returns ``eye(3) @ R_prev``. Decided on an estimate of s and cos (Python floats,
    without the unit vectors' rounding) with margins far beyond its few-ulp difference
    from R_min's values: s < 1e-10 and cos > 0.5 with both vectors' norms near 1; any
    other case (also NaN) answers False, and the caller computes the target in full."""
    if axes is None:
        return False
    a1, a2, a3 = (R_prev @ axes[0]).tolist()
    b1, b2, b3 = axes[1]
    na, nb = a1 * a1 + a2 * a2 + a3 * a3, b1 * b1 + b2 * b2 + b3 * b3
    if not (0.25 < na < 4.0 and 0.25 < nb < 4.0):
        return False
    c1, c2, c3 = a2 * b3 - a3 * b2, a3 * b1 - a1 * b3, a1 * b2 - a2 * b1
    ss = (c1 * c1 + c2 * c2 + c3 * c3) / (na * nb)  # sin^2 of the angle between them
    cos = (a1 * b1 + a2 * b2 + a3 * b3) / math.sqrt(na * nb)
    return ss < 1e-20 and cos > 0.5


def _next_target(
    R_prev: np.ndarray,
    spec: PhaseSpec,
    axes: tuple[np.ndarray, list[float]] | None,
    R_ref: np.ndarray,
) -> np.ndarray:
    """:func:`_constrained_target` (3, 3) of one knot, bit for bit, without its R_min
    when ``R_prev`` already holds the phase's axis (``axes``: :func:`_held_axes` of
    ``spec``): then its value is ``eye(3) @ R_prev``."""
    if _axis_held(R_prev, axes):
        return np.asarray(_EYE3 @ R_prev)  # = R_min(a, b) @ R_prev with R_min's eye(3)
    return _constrained_target(R_prev, spec, R_ref)


def initial_guess(
    ctx: OptimizerContext, q0: np.ndarray, T_tcp_obj: np.ndarray, *, free_axis: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """IK of the TCP targets T_target_obj @ inv(T_tcp_obj) along the knots, each seeded
    from the previous solved knot; knot 0 is ``q0``.

    The object target takes the reference position and an orientation that uses the
    phase's rotational freedom (:func:`_constrained_target`, chained from the previous
    target). IK runs at every ``guess_stride``-th knot (and the last); the knots between
    are interpolated linearly in joint space — the SQP refines them anyway. With
    ``free_axis`` the knots of an aligned or anti-aligned axis_constrained phase solve
    for the held object up to its rotation about the axis (:func:`_guess_knot`).
    Returns (Q (T, nj), ik_ok (T,) bool: IK reached the target at that knot or both
    neighbouring solved knots did).
    """
    s = ctx.settings
    ref = ctx.reference.T_world_obj[ctx.schedule.sample_index]
    n = ctx.schedule.n_knots
    stride = s.problem.guess_stride if s.problem.guess_stride > 0 else max(1, int(np.ceil(n / 34)))
    solve_at = np.unique(np.concatenate([np.arange(0, n, stride), [n - 1]]))
    targets = np.array(ref)  # the reference poses; their rotations replaced below
    R_prev = (ctx.panda_tcp(q0) @ T_tcp_obj)[:3, :3]
    phases = ctx.reference.phases
    axes = [_held_axes(spec) for spec in phases]
    for t, phase in enumerate(ctx.schedule.phase.tolist()):
        R_prev = _next_target(R_prev, phases[phase], axes[phase], ref[t, :3, :3])
        targets[t, :3, :3] = R_prev
    T_obj_tcp = np.linalg.inv(T_tcp_obj)  # the same inverse at every knot, computed once
    nj = ctx.panda.nq
    Q_solved = np.empty((solve_at.size, nj))
    ok_solved = np.ones(solve_at.size, dtype=bool)
    Q_solved[0] = q0
    for i in range(1, solve_at.size):
        k = int(solve_at[i])
        res = _guess_knot(ctx, targets[k], T_tcp_obj, T_obj_tcp, Q_solved[i - 1], k, free_axis)
        Q_solved[i] = res.q
        ok_solved[i] = res.success
    knots = np.arange(n)
    Q = np.stack([np.interp(knots, solve_at, Q_solved[:, j]) for j in range(nj)], axis=1)
    seg = np.searchsorted(solve_at, knots, side="right") - 1
    seg_next = np.minimum(seg + 1, solve_at.size - 1)
    ok = ok_solved[seg] & ok_solved[seg_next]
    ok[solve_at] = ok_solved
    return Q, ok


def _free_axis(spec: PhaseSpec) -> np.ndarray | None:
    """The object axis e (3,) (object frame) about which a phase leaves the rotation free
    (an aligned or anti-aligned axis_constrained phase not fixed from the video), else
    None."""
    if (
        spec.mode != OrientationMode.axis_constrained
        or spec.fixed_residual
        or spec.axis_object is None
        or spec.relation == Relation.perpendicular
    ):
        return None
    return np.asarray(spec.axis_object, dtype=float)


def _guess_knot(
    ctx: OptimizerContext,
    target_obj: np.ndarray,
    T_tcp_obj: np.ndarray,
    T_obj_tcp: np.ndarray,
    seed: np.ndarray,
    knot: int,
    free_axis: bool,
) -> IkResult:
    """IK of one knot of the initial guess from ``seed`` (nj,) [rad]: the TCP to
    ``target_obj @ T_obj_tcp`` (world, (4, 4); ``T_obj_tcp`` = ``inv(T_tcp_obj)``, computed
    by the caller once for all knots); with ``free_axis``, at a knot of a
    phase that leaves the rotation about an object axis free, the held object to
    ``target_obj`` up to that rotation (:func:`strep.optimize.ik.solve_ik_free_axis`)."""
    spec = ctx.reference.phases[int(ctx.schedule.phase[knot])]
    axis = _free_axis(spec) if free_axis else None
    if axis is not None:
        return solve_ik_free_axis(
            ctx.panda,
            target_obj,
            seed,
            T_tcp_obj,
            axis,
            max_iters=15,
            tol_pos=5e-4,
            tol_rot=5e-3,
            data=ctx.data,
        )
    return solve_ik(
        ctx.panda,
        target_obj @ T_obj_tcp,
        seed,
        max_iters=15,
        tol_pos=5e-4,
        tol_rot=5e-3,
        data=ctx.data,
    )


@dataclass(frozen=True)
class _Box:
    """The joint bounds the SQP keeps its iterates in: ``lo``/``hi`` (nj,) [rad], the
    limits minus the margin; ``v_step`` (T-1, nj) [rad], the largest joint change
    between consecutive knots the velocity limits allow at the scaled knot spacing."""

    lo: np.ndarray
    hi: np.ndarray
    v_step: np.ndarray


@dataclass
class _SqpState:
    """The SQP loop's iterate (``Q`` (T, nj) [rad] and its evaluation) and its
    globalisation: Levenberg-Marquardt damping ``mu``, the l1 merit's penalty ``rho``,
    the QP's warm-start duals, whether the trust box is off after a failed QP; ``slow``
    the accepted steps in a row that lowered the merit by less than ``sqp.stall_cost_rel``
    (relative) at a feasible iterate (a rejected step leaves it as it is); ``knot_box``
    (T,) rad the per-knot trust box after steps rejected at new contacts
    (``sqp.contact_box``; None: the box ``sqp.max_step_rad`` at every knot)."""

    Q: np.ndarray
    ev: _Evaluation
    mu: float
    rho: float
    y_warm: np.ndarray | None = None
    box_off: bool = False
    iterations: int = 0
    status: Status = "max_iterations"
    qp_iters: list[int] = field(default_factory=list)
    slow: int = 0
    knot_box: np.ndarray | None = None


def optimize_candidate(
    ctx: OptimizerContext,
    T_world_tcp_grasp: np.ndarray,
    T_world_obj0: np.ndarray,
    *,
    grasp_index: int = 0,
    q_init: np.ndarray | None = None,
    trace: list[dict[str, Any]] | None = None,
    on_iteration: Callable[[int, float, bool], None] | None = None,
    q_grasp: np.ndarray | None = None,
    time_scale: float | None = None,
) -> CandidateResult:
    """Optimize the joint trajectory for one grasp candidate; never raises on infeasibility.

    ``q_grasp`` (nj,): an IK solution of the grasp pose already found (e.g. by the variant
    search, with joint margin); it seeds the grasp IK instead of the multi-start.

    ``q_init`` (T, nj): an initial guess replacing the per-knot IK (knot 0 is always the
    grasp IK); ``time_scale`` (with ``q_init`` only): the knots' time scale (>= 1) that
    ``q_init`` was made for (e.g. a coarse solve's, :mod:`strep.optimize.coarse`), used
    instead of the one :func:`_time_scale` reads from ``q_init``; ``trace``: if given,
    one dict per SQP iteration is appended (merit, cost, violation, damping, step,
    accepted, OSQP status and iterations); ``on_iteration``: called as
    ``on_iteration(iteration, merit, accepted)`` after each SQP iteration (for progress
    displays; it must not raise).
    """
    s = ctx.settings
    t_start = time.perf_counter()
    ctx.solver.reset()  # the result must not depend on the candidate solved before
    T_grasp = np.asarray(T_world_tcp_grasp, dtype=float)
    T_tcp_obj = grasp_transform(T_grasp, np.asarray(T_world_obj0, dtype=float))
    notes: list[str] = []

    ik0: IkResult = (
        solve_ik(ctx.panda, T_grasp, np.asarray(q_grasp, dtype=float), data=ctx.data)
        if q_grasp is not None
        else solve_ik_multistart(ctx.panda, T_grasp)
    )
    if not ik0.success:
        msg = (
            f"grasp: pose unreachable by IK (closest {ik0.position_error_m * 1000:.1f} mm / "
            f"{np.degrees(ik0.rotation_error_rad):.1f} deg away, at "
            f"[{', '.join(f'{x:.3f}' for x in T_grasp[:3, 3])}] m)"
        )
        return _rejected(ctx, grasp_index, "grasp_unreachable", [msg], T_tcp_obj, T_grasp, t_start)

    Q, ik_ok = initial_knots(ctx, ik0.q, T_tcp_obj, q_init, notes)
    if q_init is None or time_scale is None:
        time_scale = guess_time_scale(ctx, Q, ik_ok, notes)
    dt = ctx.schedule.dt * time_scale
    box = _Box(
        lo=ctx.panda.q_lower + s.limits.joint_limit_margin_rad,
        hi=ctx.panda.q_upper - s.limits.joint_limit_margin_rad,
        v_step=velocity_step_bounds(dt, ctx.panda.v_max, s.limits.velocity_limit_fraction),
    )
    Q = np.clip(Q, box.lo, box.hi)

    terms = _candidate_terms(ctx, T_tcp_obj, T_grasp, dt)
    ev = _evaluate(ctx, terms, Q, box.v_step)
    st = _SqpState(Q=Q, ev=ev, mu=s.sqp.damping_init, rho=s.sqp.merit_penalty)
    t_loop = time.perf_counter()
    while st.iterations < s.sqp.max_iterations:
        st.iterations += 1
        if _sqp_iteration(ctx, terms, st, box, notes, trace, on_iteration):
            break
    loop_time = time.perf_counter() - t_loop
    return _finish(
        ctx,
        terms,
        st,
        box,
        loop_time=loop_time,
        t_start=t_start,
        grasp_index=grasp_index,
        T_tcp_obj=T_tcp_obj,
        T_grasp=T_grasp,
        time_scale=time_scale,
        notes=notes,
    )


def initial_knots(
    ctx: OptimizerContext,
    q0: np.ndarray,
    T_tcp_obj: np.ndarray,
    q_init: np.ndarray | None,
    notes: list[str],
) -> tuple[np.ndarray, np.ndarray]:
    """The SQP's starting knots (T, nj) [rad] and where IK reached its target (T,) bool:
    ``q_init`` clipped to the joint limits with knot 0 at the grasp IK ``q0``, else the
    per-knot IK guess (:func:`initial_guess`); a note when IK missed knots."""
    sched = ctx.schedule
    if q_init is not None:
        Q = np.clip(
            np.asarray(q_init, dtype=float).reshape(sched.n_knots, ctx.panda.nq),
            ctx.panda.q_lower,
            ctx.panda.q_upper,
        )
        Q[0] = q0
        return Q, np.ones(sched.n_knots, dtype=bool)
    Q, ik_ok = initial_guess(ctx, q0, T_tcp_obj, free_axis=ctx.settings.problem.guess_free_axis)
    n_failed = int(np.sum(~ik_ok))
    if n_failed:
        notes.append(
            f"initial guess: IK missed the tracking target at {n_failed} of {sched.n_knots} knots"
        )
    return Q, ik_ok


def guess_time_scale(
    ctx: OptimizerContext, Q: np.ndarray, ik_ok: np.ndarray, notes: list[str]
) -> float:
    """How much slower than the reference's own timing the knots are spaced (>= 1): the
    guess's joint-velocity demand over consecutive knots both reached by IK, against the
    limits' usable fraction, times the margin, capped at :data:`MAX_TIME_SCALE` (1 when
    ``auto_time_scale`` is off; a note says what is needed either way)."""
    lim = ctx.settings.limits
    v_max = ctx.panda.v_max
    time_scale = 1.0
    both = ik_ok[1:] & ik_ok[:-1]
    ratio_v = np.abs(np.diff(Q, axis=0)) / (ctx.schedule.dt[:, None] * v_max[None])
    demand = float(np.max(ratio_v[both])) if np.any(both) else 0.0
    if demand > lim.velocity_limit_fraction:
        needed = demand / lim.velocity_limit_fraction
        if lim.auto_time_scale:
            time_scale = float(min(needed * lim.time_scale_margin, MAX_TIME_SCALE))
            notes.append(
                f"time_scale: the reference at its own timing needs {demand:.2f}x the "
                f"{ctx.panda.name}'s joint velocity limits; knots are spaced "
                f"{time_scale:.2f}x slower"
            )
        else:
            notes.append(
                f"time_scale: the reference needs {demand:.2f}x the joint velocity limits; "
                f"the plan must slow down by at least {needed:.2f}x"
            )
    return time_scale


def _sqp_iteration(
    ctx: OptimizerContext,
    terms: Sequence[Term],
    st: _SqpState,
    box: _Box,
    notes: list[str],
    trace: list[dict[str, Any]] | None,
    on_iteration: Callable[[int, float, bool], None] | None,
) -> bool:
    """One SQP iteration on ``st``: the QP at ``st.Q``, the trial point, its judgement
    against the l1 merit; True when the loop is done (converged, stalled, QP failed)."""
    s = ctx.settings
    # the trust box must not make the linear constraints infeasible: while the iterate
    # violates them (e.g. an initial guess faster than the velocity limits), only the
    # damping limits the step
    max_step = (
        1e3 if (st.box_off or st.ev.violation > s.sqp.box_violation_max) else s.sqp.max_step_rad
    )
    q_lower, q_upper = _knot_bounds(st, box, max_step < 1e3)
    problem = build_qp(
        ctx.pattern,
        st.ev.residuals,
        st.Q,
        q_lower=q_lower,
        q_upper=q_upper,
        dq_velocity_max=box.v_step,
        damping=st.mu,
        max_step=max_step,
    )
    warm = (np.zeros(ctx.pattern.n_vars), st.y_warm) if st.y_warm is not None else None
    sol = ctx.solver.solve(problem, warm_start=warm)
    st.qp_iters.append(sol.iterations)
    if not sol.solved and sol.status not in ("maximum iterations reached",):
        notes.append(f"QP of iteration {st.iterations}: OSQP status {sol.status!r}")
        st.y_warm = None
        if st.box_off:
            st.status = "qp_failed"
            return True
        st.box_off = True
        return False
    dx = sol.x
    st.y_warm = sol.y
    # exact-penalty weight: above the multipliers of the constraint rows (not the
    # bounds, which clipping enforces exactly)
    y_cons = sol.y[ctx.pattern.n_bound_rows :]
    if y_cons.size:
        st.rho = max(st.rho, 2.0 * float(np.max(np.abs(y_cons))))
    dQ = dx.reshape(-1, st.Q.shape[1])
    Q_new, ev_new, ev_raw = _trial_point(ctx, terms, st, box, dQ)
    # predicted decrease of the Gauss-Newton model (without the damping term)
    pred = -(problem.objective(dx) - 0.5 * st.mu * float(dx @ dx))
    pred += st.rho * st.ev.violation  # the linearised constraints are met
    merit_old = st.ev.merit(st.rho)
    actual = merit_old - ev_new.merit(st.rho)
    ratio = actual / pred if pred > 1e-16 else (1.0 if actual >= 0 else -1.0)
    step = float(np.max(np.abs(dQ)))
    accepted = actual > -1e-12 * abs(merit_old)
    if on_iteration is not None:
        on_iteration(st.iterations, float(ev_new.merit(st.rho)), bool(accepted))
    if trace is not None:
        trace.append(_trace_entry(st, ev_new, merit_old, ratio, step, accepted, sol))
    if accepted:
        return _accept(ctx.settings, st, Q_new, ev_new, ratio, actual, merit_old, step)
    if s.sqp.contact_box > 0:
        rose = _contact_knots(st.ev, ev_raw, st.Q.shape[0])
        _contact_box(s, st, dQ, rose)
        # the contact growth only while the per-knot box holds the next step
        return _reject(s, st, step, ratio, contact=bool(rose.any()) and max_step < 1e3)
    return _reject(s, st, step, ratio)


def _knot_bounds(st: _SqpState, box: _Box, boxed: bool) -> tuple[np.ndarray, np.ndarray]:
    """The QP's joint bounds: the box's ``lo``/``hi`` (nj,), or with a per-knot trust box
    (``st.knot_box``, and ``boxed``: the trust box is on) (T, nj) [rad], the joint
    bounds narrowed to ``st.Q`` +- the knot's box."""
    if st.knot_box is None or not boxed:
        return box.lo, box.hi
    kb = st.knot_box[:, None]
    return np.maximum(box.lo, st.Q - kb), np.minimum(box.hi, st.Q + kb)


def _contact_knots(ev: _Evaluation, ev_trial: _Evaluation, T: int) -> np.ndarray:
    """(T,) bool: the knots where the hinge terms' summed cost (scene, table,
    self-collision: rows that exist where the penalty is active; sum w r^2 per knot) is
    higher at the trial point's evaluation ``ev_trial`` than at ``ev`` (by more than 1e-4
    of it plus 1e-12, so rounding does not count as a new contact)."""

    def per_knot(e: _Evaluation) -> np.ndarray:
        c = np.zeros(T)
        for r in e.residuals:
            if r.hinge and r.kind == "cost" and r.r.shape[0]:
                np.add.at(c, r.knots, np.sum(r.weight * r.r**2, axis=1))
        return c

    before = per_knot(ev)
    return np.asarray(per_knot(ev_trial) > before * (1.0 + 1e-4) + 1e-12)


def _contact_box(s: OptimizerSettings, st: _SqpState, dQ: np.ndarray, rose: np.ndarray) -> None:
    """After a step ``dQ`` (T, nj) [rad] rejected with new hinge cost at the knots
    ``rose`` (T,) bool: the per-knot box of those knots and ``sqp.contact_box_spread``
    neighbours each side becomes at most ``sqp.contact_box`` times the rejected step's
    max |dq| there (not below 1e-3 rad)."""
    if not rose.any():
        return
    # within contact_box_spread knots of a knot in rose (any spread, any T: a convolution
    # "same" returns max(T, 2 n + 1) values)
    gap = np.abs(np.arange(rose.size)[:, None] - np.flatnonzero(rose)[None, :])
    near = gap.min(axis=1) <= s.sqp.contact_box_spread
    knot_step = np.abs(dQ).max(axis=1)
    kb = st.knot_box if st.knot_box is not None else np.full(rose.size, s.sqp.max_step_rad)
    tight = np.maximum(s.sqp.contact_box * knot_step, 1e-3)
    st.knot_box = np.where(near, np.minimum(kb, tight), kb)


def _trial_point(
    ctx: OptimizerContext, terms: Sequence[Term], st: _SqpState, box: _Box, dQ: np.ndarray
) -> tuple[np.ndarray, _Evaluation, _Evaluation]:
    """``st.Q + dQ`` clipped to the box, and its evaluation; when it does not lower the
    merit, up to ``sqp.soc_passes`` second-order corrections of it, each kept while it
    lowers the trial point's merit (stop once the merit is below ``st``'s). Also returns
    the evaluation of the uncorrected point."""
    Q_new = np.clip(st.Q + dQ, box.lo, box.hi)
    ev_new = _evaluate(ctx, terms, Q_new, box.v_step)
    ev_raw = ev_new
    merit_old = st.ev.merit(st.rho)
    for _ in range(ctx.settings.sqp.soc_passes):
        if ev_new.merit(st.rho) <= merit_old:
            break
        # second-order correction: the linear step leaves the curved tracking manifold
        # (and the grasp constraint's) by O(|dq|^2); a per-knot Gauss-Newton projection
        # at the trial point pulls it back before the step is judged
        Q_soc = _project(Q_new, ev_new, box.lo, box.hi, st.mu)
        ev_soc = _evaluate(ctx, terms, Q_soc, box.v_step)
        if ev_soc.merit(st.rho) >= ev_new.merit(st.rho):
            break
        Q_new, ev_new = Q_soc, ev_soc
    return Q_new, ev_new, ev_raw


def _trace_entry(
    st: _SqpState,
    ev_new: _Evaluation,
    merit_old: float,
    ratio: float,
    step: float,
    accepted: bool,
    sol: Any,
) -> dict[str, Any]:
    """One SQP iteration's record for ``optimize_candidate(trace=...)``."""
    return dict(
        iteration=st.iterations,
        merit=merit_old,
        merit_new=ev_new.merit(st.rho),
        rho=st.rho,
        violation_new=ev_new.violation,
        ratio=ratio,
        damping=st.mu,
        step=step,
        accepted=accepted,
        qp_status=sol.status,
        qp_iterations=sol.iterations,
        costs={r.name: r.cost() for r in ev_new.residuals if r.kind == "cost"},
    )


def _accept(
    s: OptimizerSettings,
    st: _SqpState,
    Q_new: np.ndarray,
    ev_new: _Evaluation,
    ratio: float,
    actual: float,
    merit_old: float,
    step: float,
) -> bool:
    """Take the step; adapt the damping from the gain ``ratio``; True when converged
    (step, relative or absolute merit decrease below the tolerances) or stalled
    (``sqp.stall_iterations`` accepted steps in a row each below ``sqp.stall_cost_rel``),
    both only at an iterate within ``sqp.tol_violation`` of its constraints."""
    rel = actual / max(abs(merit_old), 1e-12)
    st.Q, st.ev = Q_new, ev_new
    if st.knot_box is not None:  # the per-knot box grows back after each accepted step
        kb = np.minimum(s.sqp.contact_box_regrow * st.knot_box, s.sqp.max_step_rad)
        st.knot_box = None if bool(np.all(kb >= s.sqp.max_step_rad)) else kb
    if ratio > 0.75:
        st.mu = max(st.mu / 5.0, s.sqp.damping_min)
    elif ratio < 0.25:
        st.mu = min(st.mu * 2.0, s.sqp.damping_max)
    feasible = st.ev.violation <= s.sqp.tol_violation
    small_decrease = ratio >= s.sqp.converge_min_ratio and (
        0 <= rel < s.sqp.tol_cost_rel or 0 <= actual < s.sqp.tol_cost_abs
    )
    if feasible and (step < s.sqp.tol_step_rad or small_decrease):
        st.status = "converged"
        return True
    st.slow = st.slow + 1 if feasible and rel < s.sqp.stall_cost_rel else 0
    if 0 < s.sqp.stall_iterations <= st.slow:
        st.status = "converged"
        return True
    return False


def _reject(
    s: OptimizerSettings, st: _SqpState, step: float, ratio: float, *, contact: bool = False
) -> bool:
    """Refuse the step and raise the damping (x8, or x8 min(-ratio,
    ``sqp.reject_growth_cap``) after a gain ``ratio`` below -1; x ``sqp.contact_box_growth``
    when ``contact``: a per-knot box holds the knots of new contacts); True when the step
    was already below the tolerance (converged) or the damping reached its cap (stalled)."""
    growth = 8.0 * (min(-ratio, s.sqp.reject_growth_cap) if ratio < -1.0 else 1.0)
    if contact:
        growth = s.sqp.contact_box_growth
    st.mu = min(st.mu * growth, s.sqp.damping_max)
    if step < s.sqp.tol_step_rad:
        st.status = "converged"
        return True
    if st.mu >= s.sqp.damping_max:
        st.status = "stalled"
        return True
    return False


def _candidate_terms(
    ctx: OptimizerContext, T_tcp_obj: np.ndarray, T_grasp: np.ndarray, dt: np.ndarray
) -> list[Term]:
    """The context's builders' terms for one grasp (``dt`` the scaled knot spacing)."""
    return build_terms(
        ctx.reference,
        ctx.schedule,
        T_tcp_obj=T_tcp_obj,
        T_world_tcp_grasp=T_grasp,
        settings=ctx.settings,
        spheres=ctx.spheres,
        object_points_obj=ctx.object_points_obj,
        table_z=ctx.table_z,
        occupancy=ctx.occupancy,
        robot=ctx.panda,
        dt=dt,
        builders=ctx.builders,
    )


def _project(
    Q: np.ndarray, ev: _Evaluation, lo: np.ndarray, hi: np.ndarray, damping: float
) -> np.ndarray:
    """One block-diagonal Gauss-Newton step per knot on the cost terms that couple no
    knots (width 1), with Q (T, nj) [rad]. At a knot with equality rows of a per-knot
    constraint term (the grasp at knot 0) the step also restores their linearisation
    (``r + J dq = r_target``, r_target = r clipped into [lower, upper]); every other
    knot with a constraint row stays fixed."""
    from strep.optimize.qp import accumulate_residuals

    H, g, cons = accumulate_residuals(ev.residuals, Q.shape[0], Q.shape[1])
    H = H + (damping + 1e-9) * np.eye(Q.shape[1])[None]
    dQ = -np.linalg.solve(H, g[:, :, None])[:, :, 0]
    dQ[0] = 0.0
    for res in cons:
        if res.width != 1 or res.J is None or res.lower is None or res.upper is None:
            continue
        for i, t in enumerate(res.knots):
            dQ[t] = _constrained_knot_step(
                H[t], g[t], res.J[i], np.clip(res.r[i], res.lower[i], res.upper[i]) - res.r[i]
            )
    return np.asarray(np.clip(Q + dQ, lo, hi))


def _constrained_knot_step(
    H: np.ndarray, g: np.ndarray, J: np.ndarray, target: np.ndarray
) -> np.ndarray:
    """argmin_dq 1/2 dq' H dq + g' dq  s.t.  J dq = target, by its KKT system: H (nj, nj)
    the damped Gauss-Newton block of one knot, g (nj,), J (m, nj), target (m,)."""
    m, nj = J.shape
    K = np.zeros((nj + m, nj + m))
    K[:nj, :nj] = H
    K[:nj, nj:] = J.T
    K[nj:, :nj] = J
    try:
        sol = np.linalg.solve(K, np.concatenate([-g, target]))
    except np.linalg.LinAlgError:
        return np.zeros(nj)
    return sol[:nj]


def candidate_problem(
    ctx: OptimizerContext,
    T_world_tcp_grasp: np.ndarray,
    T_world_obj0: np.ndarray,
    *,
    Q: np.ndarray | None = None,
    damping: float | None = None,
) -> tuple[QpProblem, list[Term], np.ndarray]:
    """The first SQP step's QP of a candidate, for inspection (dump) and tests.

    Returns (problem, terms, Q) with Q the linearisation point (default: the IK initial
    guess, unscaled knot timing). Raises ValueError if the grasp pose is unreachable.
    """
    s = ctx.settings
    T_grasp = np.asarray(T_world_tcp_grasp, dtype=float)
    T_tcp_obj = grasp_transform(T_grasp, np.asarray(T_world_obj0, dtype=float))
    if Q is None:
        ik0 = solve_ik_multistart(ctx.panda, T_grasp)
        if not ik0.success:
            raise ValueError("candidate_problem: grasp pose unreachable by IK")
        Q, _ = initial_guess(ctx, ik0.q, T_tcp_obj)
    dt = ctx.schedule.dt
    terms = _candidate_terms(ctx, T_tcp_obj, T_grasp, dt)
    v_step = velocity_step_bounds(dt, ctx.panda.v_max, s.limits.velocity_limit_fraction)
    ev = _evaluate(ctx, terms, Q, v_step)
    problem = build_qp(
        ctx.pattern,
        ev.residuals,
        Q,
        q_lower=ctx.panda.q_lower + s.limits.joint_limit_margin_rad,
        q_upper=ctx.panda.q_upper - s.limits.joint_limit_margin_rad,
        dq_velocity_max=v_step,
        damping=s.sqp.damping_init if damping is None else damping,
        max_step=s.sqp.max_step_rad,
    )
    return problem, terms, Q


def _rejected(
    ctx: OptimizerContext,
    grasp_index: int,
    status: Status,
    violations: list[str],
    T_tcp_obj: np.ndarray,
    T_grasp: np.ndarray,
    t_start: float,
) -> CandidateResult:
    return CandidateResult(
        grasp_index=grasp_index,
        status=status,
        feasible=False,
        violations=violations,
        iterations=0,
        time_per_iteration_s=0.0,
        solve_time_s=time.perf_counter() - t_start,
        term_costs={},
        selection_cost=float("inf"),
        phase_tracking={},
        q=np.zeros((0, ctx.panda.nq)),
        knot_sample_index=ctx.schedule.sample_index.copy(),
        knot_time_s=ctx.schedule.time_s.copy(),
        T_tcp_obj=T_tcp_obj,
        T_world_tcp_grasp=T_grasp,
    )


def phase_tracking(
    reference: ObjectReference,
    schedule: KnotSchedule,
    T_world_obj: np.ndarray,
) -> dict[str, PhaseTracking]:
    """Per-phase position and orientation errors of achieved object poses (T, 4, 4)."""
    ref = reference.T_world_obj[schedule.sample_index]
    out: dict[str, PhaseTracking] = {}
    for k, spec in enumerate(reference.phases):
        knots = np.nonzero(schedule.phase == k)[0]
        if knots.size == 0:
            continue
        dp = np.linalg.norm(T_world_obj[knots, :3, 3] - ref[knots, :3, 3], axis=1)
        measure = "none"
        err: np.ndarray | None = None
        if (
            spec.mode == OrientationMode.axis_constrained
            and spec.axis_object is not None
            and spec.axis_world is not None
        ):
            measure = "axis"
            e = np.asarray(spec.axis_object, float)
            v = np.asarray(spec.axis_world, float)
            a = T_world_obj[knots, :3, :3] @ (e / np.linalg.norm(e))
            rel = spec.relation if spec.relation is not None else Relation.aligned
            err = axis_error_deg(a, v / np.linalg.norm(v), rel)
        elif spec.mode == OrientationMode.full_tracking:
            measure = "full"
            err = rotation_angle_deg(T_world_obj[knots, :3, :3], ref[knots, :3, :3])
        out[spec.name] = PhaseTracking(
            name=spec.name,
            mode=str(spec.mode),
            n_knots=int(knots.size),
            position_rms_m=float(np.sqrt(np.mean(dp**2))),
            position_max_m=float(dp.max()),
            orientation_measure=measure,  # type: ignore[arg-type]
            orientation_rms_deg=None if err is None else float(np.sqrt(np.mean(err**2))),
            orientation_max_deg=None if err is None else float(err.max()),
        )
    return out


def _finish(
    ctx: OptimizerContext,
    terms: Sequence[Term],
    st: _SqpState,
    box: _Box,
    *,
    loop_time: float,
    t_start: float,
    grasp_index: int,
    T_tcp_obj: np.ndarray,
    T_grasp: np.ndarray,
    time_scale: float,
    notes: list[str],
) -> CandidateResult:
    """The candidate's result at the SQP's last iterate: its violations (the terms', the
    joint and velocity limits', the per-phase tracking tolerances), notes on what held
    the motion back, the terms' costs."""
    Q, ev = st.Q, st.ev
    T_obj = ev.kin.T_world_tcp @ T_tcp_obj
    tracking = phase_tracking(ctx.reference, ctx.schedule, T_obj)
    violations = _limit_violations(ctx, terms, ev, Q, box) + _tracking_violations(ctx, tracking)
    if violations:
        notes += _what_held_back(ev, Q, box, ctx.panda.joint_names)
    if not np.all(np.isfinite(Q)):
        violations.append("numerical: non-finite joint values")
    term_costs: dict[str, float] = {}
    for r in ev.residuals:
        if r.kind == "cost":
            term_costs[r.name] = term_costs.get(r.name, 0.0) + r.cost()
    selection_cost = float(sum(term_costs.values()))
    return CandidateResult(
        grasp_index=grasp_index,
        status=st.status,
        feasible=not violations,
        violations=violations,
        iterations=st.iterations,
        time_per_iteration_s=loop_time / max(st.iterations, 1),
        solve_time_s=time.perf_counter() - t_start,
        term_costs=term_costs,
        selection_cost=selection_cost,
        phase_tracking=tracking,
        q=Q.copy(),
        knot_sample_index=ctx.schedule.sample_index.copy(),
        knot_time_s=ctx.schedule.time_s.copy(),
        T_tcp_obj=T_tcp_obj,
        T_world_tcp_grasp=T_grasp,
        time_scale=time_scale,
        notes=notes,
        qp_iterations=st.qp_iters,
    )


def _limit_violations(
    ctx: OptimizerContext, terms: Sequence[Term], ev: _Evaluation, Q: np.ndarray, box: _Box
) -> list[str]:
    """The terms' own violations at the final kinematics, then the joint position and
    velocity limits' (Q (T, nj) [rad])."""
    violations: list[str] = []
    for t in terms:
        violations += t.violations(ev.kin)
    names = ctx.panda.joint_names
    violations += joint_limit_violations(Q, ctx.panda.q_lower, ctx.panda.q_upper, names=names)
    violations += velocity_violations(
        Q, box.v_step / ctx.settings.limits.velocity_limit_fraction, tol=1e-4, names=names
    )
    return violations


def _tracking_violations(ctx: OptimizerContext, tracking: dict[str, PhaseTracking]) -> list[str]:
    """The retain_video phases whose object position [m] or orientation [deg] error
    exceeds the settings' tracking tolerances."""
    tol_s = ctx.settings.tolerances
    violations: list[str] = []
    for spec in ctx.reference.phases:
        pt = tracking.get(spec.name)
        if pt is None or spec.motion != MotionSource.retain_video:
            continue
        if pt.position_max_m > tol_s.tracking_pos_m:
            violations.append(
                f"E_pos[{spec.name}]: object position error up to "
                f"{pt.position_max_m * 1000:.1f} mm > {tol_s.tracking_pos_m * 1000:.1f} mm"
            )
        if pt.orientation_max_deg is not None:
            tol = (
                tol_s.tracking_axis_deg
                if pt.orientation_measure == "axis"
                else tol_s.tracking_full_deg
            )
            if pt.orientation_max_deg > tol:
                violations.append(
                    f"E_ori[{spec.name}] ({spec.mode}): {pt.orientation_measure} error up to "
                    f"{pt.orientation_max_deg:.1f} deg > {tol:.1f} deg"
                )
    return violations


def _what_held_back(ev: _Evaluation, Q: np.ndarray, box: _Box, names: tuple[str, ...]) -> list[str]:
    """Notes for an infeasible candidate: the hinge penalties pressed at which knots, and
    the joints that sit at their bounds."""
    notes: list[str] = []
    for r in ev.residuals:
        if r.hinge and r.r.shape[0]:
            pressed = r.knots[r.r[:, 0] > 1e-4]
            if pressed.size:
                notes.append(
                    f"{r.name} penalty active at knots {_ranges(pressed)}: it "
                    f"holds the motion back from the reference there"
                )
    at_bound = _active_joint_bounds(Q, box.lo, box.hi, names=names)
    if at_bound:
        notes.append("joint bounds active: " + "; ".join(at_bound))
    return notes


def _active_joint_bounds(
    Q: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    tol: float = 1e-3,
    names: tuple[str, ...] | None = None,
) -> list[str]:
    out = []
    names = names if names else tuple(f"panda_joint{j + 1}" for j in range(Q.shape[1]))
    for j in range(Q.shape[1]):
        at_lo = np.nonzero(Q[:, j] <= lo[j] + tol)[0]
        at_hi = np.nonzero(Q[:, j] >= hi[j] - tol)[0]
        for name, idx in (("lower", at_lo), ("upper", at_hi)):
            if idx.size:
                out.append(
                    f"{names[j]} at its {name} limit at {idx.size} knots "
                    f"({int(idx[0])}..{int(idx[-1])})"
                )
    return out


__all__ = [
    "OptimizerContext",
    "candidate_problem",
    "initial_guess",
    "optimize_candidate",
    "phase_tracking",
    "pose_errors",
]
