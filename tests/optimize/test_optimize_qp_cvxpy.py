"""The OSQP assembly of one SQP step solves the same problem as an independent cvxpy
formulation written directly from the terms (residuals, banded Jacobians, limits)."""

from __future__ import annotations

import numpy as np
import pytest

from strep.optimize.kinematics import compute_kinematics
from strep.optimize.linear_terms import smoothness_matrix, velocity_step_bounds
from strep.optimize.qp import solve_qp
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, candidate_problem
from strep.optimize.synthetic import box_points, placement_reference, top_grasps


def cvxpy_step(ctx, terms, Q, *, damping, max_step):
    """min sum_terms w ||r + J vec(dq_t..dq_{t+w-1})||^2 + mu/2 ||dQ||^2
    s.t. joint bounds & trust box, |dq_{t+1} - dq_t + q_{t+1} - q_t| <= v dt, grasp rows."""
    import cvxpy as cp

    s = ctx.settings
    T = Q.shape[0]
    kin = compute_kinematics(ctx.panda, Q)
    dQ = cp.Variable((T, 7))
    cost = 0
    cons = []
    for term in terms:
        res = term.evaluate(kin)
        for row in range(res.r.shape[0]):
            t = int(res.knots[row])
            dq = cp.hstack([dQ[t + k] for k in range(res.width)])
            lin = res.r[row] + res.J[row] @ dq
            if res.kind == "cost":
                cost += cp.sum(cp.multiply(res.weight[row], cp.square(lin)))
            else:
                cons += [lin >= res.lower[row], lin <= res.upper[row]]
    cost += 0.5 * damping * cp.sum_squares(dQ)
    lo, hi = ctx.panda.q_lower, ctx.panda.q_upper
    cons += [Q + dQ >= lo, Q + dQ <= hi, dQ <= max_step, dQ >= -max_step]
    vb = velocity_step_bounds(ctx.schedule.dt, ctx.panda.v_max, s.limits.velocity_limit_fraction)
    diff = (Q[1:] - Q[:-1]) + (dQ[1:] - dQ[:-1])
    cons += [diff <= vb, diff >= -vb]
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver="CLARABEL")
    return np.asarray(dQ.value), prob.value


def dense_gauss_newton(ctx, terms, Q, damping):
    """P = 2 sum J'WJ + mu I and q = 2 sum J'Wr, dense, row by row from the residuals."""
    T, nj = Q.shape
    kin = compute_kinematics(ctx.panda, Q)
    P = damping * np.eye(T * nj)
    q = np.zeros(T * nj)
    for term in terms:
        res = term.evaluate(kin)
        if res.kind != "cost":
            continue
        for i in range(res.r.shape[0]):
            cols = slice(nj * int(res.knots[i]), nj * (int(res.knots[i]) + res.width))
            WJ = res.weight[i][:, None] * res.J[i]
            P[cols, cols] += 2.0 * res.J[i].T @ WJ
            q[cols] += 2.0 * WJ.T @ res.r[i]
    return P, q


EXTRA_TERMS = {"jerk": {"weight": 1e-7}, "joint_centring": {"weight": 10.0, "margin_rad": 1.0}}


@pytest.mark.parametrize(("damping", "extra"), [(1e-2, {}), (1.0, {}), (1e-2, EXTRA_TERMS)])
def test_osqp_assembly_matches_cvxpy(damping, extra) -> None:
    T0 = np.eye(4)
    T0[:3, 3] = [0.45, -0.15, 0.05]
    ref = placement_reference(T0, n_samples=24)
    settings = OptimizerSettings(
        terms=extra, qp={"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 200000}
    )
    ctx = OptimizerContext.create(
        ref, settings=settings, object_points_obj=box_points((0.03, 0.03, 0.05)), table_z=0.0
    )
    grasp = top_grasps(T0, 2)[1]
    # a perturbed linearisation point so every term has non-zero residuals
    _, _, Q_guess = candidate_problem(ctx, grasp, T0)
    Q = Q_guess + np.random.default_rng(0).normal(0.0, 0.03, Q_guess.shape)
    Q = np.clip(Q, ctx.panda.q_lower, ctx.panda.q_upper)
    problem, terms, _ = candidate_problem(ctx, grasp, T0, Q=Q, damping=damping)
    names = {t.name for t in terms}
    assert ctx.pattern.band == (3 if "jerk" in names else 2)
    kin0 = compute_kinematics(ctx.panda, Q)
    for name in ("jerk", "joint_centring"):  # on by their weight; rows at this Q in EXTRA
        assert (name in names) == (settings.terms.model_dump()[name]["weight"] > 0)
        if name in extra:
            assert next(t for t in terms if t.name == name).evaluate(kin0).cost() > 0
    sol = solve_qp(problem, eps_abs=1e-9, eps_rel=1e-9, max_iter=200000)
    assert sol.solved
    # P and q are the dense sums of the (banded) residuals' Gauss-Newton blocks
    P, q = dense_gauss_newton(ctx, terms, Q, damping)
    P_qp = problem.P.toarray()
    np.testing.assert_allclose(
        P_qp + P_qp.T - np.diag(np.diag(P_qp)), P, atol=1e-9 * np.abs(P).max()
    )
    np.testing.assert_allclose(problem.q, q, atol=1e-9 * max(np.abs(q).max(), 1.0))
    dQ_ref, value = cvxpy_step(ctx, terms, Q, damping=damping, max_step=settings.sqp.max_step_rad)
    kin = compute_kinematics(ctx.panda, Q)
    const = sum(t.evaluate(kin).cost() for t in terms)
    if not extra:  # well conditioned: the two solutions agree
        np.testing.assert_allclose(sol.x.reshape(-1, 7), dQ_ref, atol=2e-5)
    # the QP objective differs from the cvxpy cost only by the constant of the model at 0
    # (with the jerk term the objective is flat along some directions: Clarabel stops
    # within 1e-6 of the optimum there, 2.5e-4 rad from OSQP's and the exact solution)
    assert problem.objective(sol.x) + const == pytest.approx(value, rel=1e-5, abs=1e-7)
    # the banded smoothness terms are the quadratic form of the (T, T) smoothness matrix
    sm = settings.terms.smoothness
    S = smoothness_matrix(
        ctx.schedule.dt, w_velocity=sm.w_velocity, w_acceleration=sm.w_acceleration
    )
    linear = sum(t.evaluate(kin).cost() for t in terms if t.name in ("smoothness", "acceleration"))
    assert linear == pytest.approx(float(np.trace(Q.T @ (S @ Q))), rel=1e-12)


def test_qp_dump_roundtrip(tmp_path) -> None:
    import scipy.sparse as sp

    T0 = np.eye(4)
    T0[:3, 3] = [0.45, -0.15, 0.05]
    ref = placement_reference(T0, n_samples=12)
    ctx = OptimizerContext.create(
        ref, settings=OptimizerSettings(), object_points_obj=None, table_z=0.0
    )
    problem, _, _ = candidate_problem(ctx, top_grasps(T0, 1)[0], T0)
    path = tmp_path / "qp.npz"
    problem.dump(str(path))
    z = np.load(path)
    P = sp.csc_matrix((z["P_data"], z["P_indices"], z["P_indptr"]), shape=tuple(z["P_shape"]))
    assert (P != problem.P).nnz == 0
    np.testing.assert_array_equal(z["l"], problem.l)
    assert problem.meta["rows"]["grasp"] == (problem.A.shape[0] - 6, problem.A.shape[0])


def test_direct_equality_path_agrees_with_osqp() -> None:
    """When no inequality is active the banded-Cholesky KKT solve replaces OSQP; both
    must return the same step (and the direct path must decline when a row is active)."""
    from strep.optimize.qp import QpSolver, solve_equality_qp

    T0 = np.eye(4)
    T0[:3, 3] = [0.45, -0.15, 0.05]
    ref = placement_reference(T0, n_samples=40, fps=10.0)  # slow enough for the limits
    ctx = OptimizerContext.create(
        ref, settings=OptimizerSettings(), object_points_obj=None, table_z=0.0
    )
    problem, _, _ = candidate_problem(ctx, top_grasps(T0, 1)[0], T0, damping=1e-3)
    direct = solve_equality_qp(problem, ctx.pattern)
    assert direct is not None
    osqp_only = QpSolver(
        ctx.pattern, eps_abs=1e-10, eps_rel=1e-10, max_iter=100000, direct_first=False
    )
    sol = osqp_only.solve(problem, warm_start=None)
    assert sol.method == "osqp" and sol.solved
    np.testing.assert_allclose(direct[0], sol.x, atol=1e-6)
    np.testing.assert_allclose(direct[1][-6:], sol.y[-6:], rtol=1e-3, atol=1e-6)
    # tighten the trust box below the step: the direct path must hand over to OSQP
    step = float(np.max(np.abs(direct[0])))
    n = ctx.pattern.n_vars
    l, u = problem.l.copy(), problem.u.copy()
    l[:n] = np.maximum(l[:n], -0.5 * step)
    u[:n] = np.minimum(u[:n], 0.5 * step)
    boxed = type(problem)(P=problem.P, q=problem.q, A=problem.A, l=l, u=u, meta=problem.meta)
    assert solve_equality_qp(boxed, ctx.pattern) is None
    solver = QpSolver(ctx.pattern, eps_abs=1e-9, eps_rel=1e-9, max_iter=200000)
    sol_boxed = solver.solve(boxed, warm_start=None)
    assert sol_boxed.method == "osqp" and np.max(np.abs(sol_boxed.x)) <= 0.5 * step + 1e-6
    # the active-set rounds of the direct path find the same solution
    from strep.optimize.qp import solve_active_set_qp

    active = solve_active_set_qp(boxed, ctx.pattern, max_rounds=20, max_active=2000)
    assert active is not None
    np.testing.assert_allclose(active[0], sol_boxed.x, atol=1e-5)
