"""The QP backends behind ``QpSolver`` agree, and parallel candidates equal sequential ones."""

from __future__ import annotations

import numpy as np
import pytest

from strep.optimize.parallel import candidate_workers
from strep.optimize.qp import QpSolver
from strep.optimize.select import select_grasp
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, candidate_problem
from strep.optimize.synthetic import box_points, placement_reference, top_grasps


def _boxed_problem():
    """A placement step whose trust box is active on every variable of the larger steps."""
    T0 = np.eye(4)
    T0[:3, 3] = [0.45, -0.15, 0.05]
    ref = placement_reference(T0, n_samples=40, fps=10.0)
    ctx = OptimizerContext.create(
        ref, settings=OptimizerSettings(), object_points_obj=None, table_z=0.0
    )
    problem, _, _ = candidate_problem(ctx, top_grasps(T0, 1)[0], T0, damping=1e-3)
    free = QpSolver(ctx.pattern, eps_abs=1e-9, eps_rel=1e-9, max_iter=10, direct_first=True)
    step = float(np.max(np.abs(free.solve(problem, warm_start=None).x)))
    n = ctx.pattern.n_vars
    l, u = problem.l.copy(), problem.u.copy()
    l[:n] = np.maximum(l[:n], -0.1 * step)
    u[:n] = np.minimum(u[:n], 0.1 * step)
    boxed = type(problem)(P=problem.P, q=problem.q, A=problem.A, l=l, u=u, meta=problem.meta)
    return ctx, boxed, 0.1 * step


def test_piqp_solves_the_boxed_step_like_osqp_with_the_same_multipliers() -> None:
    ctx, boxed, box = _boxed_problem()
    kw = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000)
    osqp = QpSolver(ctx.pattern, **kw, direct_first=False).solve(boxed, warm_start=None)
    piqp = QpSolver(ctx.pattern, **kw, direct_first=False, backend="piqp").solve(
        boxed, warm_start=None
    )
    assert osqp.solved and piqp.solved and piqp.method == "piqp"
    active = int(np.sum(np.abs(piqp.x) >= box - 1e-7))
    assert active >= 10  # many bounds active: the case the backend is for
    from strep.optimize.qp import solve_active_set_qp

    exact = solve_active_set_qp(boxed, ctx.pattern, max_rounds=30, max_active=5000)
    assert exact is not None
    piqp_err = float(np.max(np.abs(piqp.x - exact[0])))
    osqp_err = float(np.max(np.abs(osqp.x - exact[0])))
    assert piqp_err < 1e-5 and piqp_err <= osqp_err, (piqp_err, osqp_err)
    # OSQP's sign convention: P x + q + A' y = 0
    Px = boxed.P @ piqp.x + boxed.P.T @ piqp.x - boxed.P.diagonal() * piqp.x
    stationarity = Px + boxed.q + boxed.A.T @ piqp.y
    assert np.max(np.abs(stationarity)) < 1e-6
    np.testing.assert_allclose(piqp.y, exact[1], atol=1e-4 * max(1.0, np.abs(exact[1]).max()))


def test_unknown_backend_is_refused() -> None:
    ctx, _, _ = _boxed_problem()
    with pytest.raises(ValueError, match="backend"):
        QpSolver(ctx.pattern, eps_abs=1e-4, eps_rel=1e-4, max_iter=10, backend="nope")


def test_parallel_candidates_give_bit_identical_results() -> None:
    T0 = np.eye(4)
    T0[:3, 3] = [0.45, -0.15, 0.05]
    ref = placement_reference(T0, n_samples=90)
    grasps = top_grasps(T0, 4)
    points = box_points((0.03, 0.03, 0.05))
    runs = {}
    for workers in (1, 2):
        s = OptimizerSettings(qp_solver="piqp", candidate_workers=workers)
        assert candidate_workers(s, len(grasps)) == workers
        seen: list[int] = []

        def note(i: int, n: int, r: object, seen: list[int] = seen) -> None:
            seen.append(i)

        runs[workers] = select_grasp(
            ref,
            grasps,
            T0,
            object_points_obj=points,
            table_z=0.0,
            settings=s,
            progress=note,
        )
        assert sorted(seen) == list(range(len(grasps)))
    a, b = runs[1], runs[2]
    assert a.chosen == b.chosen
    for ca, cb in zip(a.candidates, b.candidates, strict=True):
        assert ca.grasp_index == cb.grasp_index and ca.iterations == cb.iterations
        assert ca.q.tobytes() == cb.q.tobytes() and ca.selection_cost == cb.selection_cost


def test_candidates_run_in_parallel_with_every_backend() -> None:
    for backend in ("osqp", "piqp", "osqp+piqp"):
        s = OptimizerSettings(qp_solver=backend, candidate_workers=4)
        assert candidate_workers(s, 6) == 4
    assert candidate_workers(OptimizerSettings(candidate_workers=4), 2) == 1  # too few
    assert candidate_workers(OptimizerSettings(candidate_workers=1), 6) == 1


def test_reset_osqp_solves_like_a_fresh_instance() -> None:
    # what makes OSQP candidates order-independent: after reset() a QP's solution does
    # not depend on the QPs the instance solved before
    ctx, boxed, _ = _boxed_problem()
    other = type(boxed)(
        P=boxed.P, q=-2.0 * boxed.q, A=boxed.A, l=boxed.l, u=boxed.u, meta=boxed.meta
    )
    kw = dict(eps_abs=1e-4, eps_rel=1e-4, max_iter=4000, direct_first=False)
    fresh = QpSolver(ctx.pattern, **kw).solve(boxed, warm_start=None)
    used = QpSolver(ctx.pattern, **kw)
    used.solve(other, warm_start=None)
    stale = used.solve(boxed, warm_start=None)
    used.reset()
    again = used.solve(boxed, warm_start=None)
    assert fresh.iterations > 0 and fresh.method == "osqp"
    assert again.x.tobytes() == fresh.x.tobytes() and again.iterations == fresh.iterations
    assert stale.x.tobytes() != fresh.x.tobytes()  # without reset it does depend


def test_hybrid_hands_the_qps_osqp_does_not_finish_to_piqp() -> None:
    ctx, boxed, _ = _boxed_problem()
    kw = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=200000, direct_first=False)
    hybrid = QpSolver(ctx.pattern, **kw, backend="osqp+piqp").solve(boxed, warm_start=None)
    piqp = QpSolver(ctx.pattern, **kw, backend="piqp").solve(boxed, warm_start=None)
    assert hybrid.method == "piqp" and hybrid.solved  # OSQP stopped at its 200 iterations
    np.testing.assert_array_equal(hybrid.x, piqp.x)
    easy = QpSolver(
        ctx.pattern,
        eps_abs=1e-3,
        eps_rel=1e-3,
        max_iter=4000,
        direct_first=False,
        backend="osqp+piqp",
    ).solve(boxed, warm_start=None)
    assert easy.method == "osqp" and easy.solved and easy.iterations <= 200


def test_the_rows_products_equal_the_sparse_ones_bit_for_bit() -> None:
    # what keeps the direct path's plans unchanged: the products of the active-set solve
    # by row kind are those of A.tocsr(), to the last bit
    from strep.optimize.qp import _Rows

    ctx, boxed, _ = _boxed_problem()
    A = boxed.A.tocsr()
    term = ctx.pattern.term_rows(boxed.A)
    assert term is not None
    rows = _Rows(ctx.pattern, term)
    rng = np.random.default_rng(0)
    n, m = A.shape[1], A.shape[0]
    W = np.sort(rng.choice(m - 6, 40, replace=False))
    W = np.concatenate([W, np.arange(m - 6, m)])  # with the grasp rows
    Y = rng.standard_normal((n, W.size))
    x = rng.standard_normal(n)
    assert rows.product(W, Y).tobytes() == np.asarray(A[W] @ Y).tobytes()
    assert rows.product(W, x).tobytes() == (A[W] @ x).tobytes()
    assert rows.times(x).tobytes() == (A @ x).tobytes()
    assert rows.dense_t(W).tobytes() == np.ascontiguousarray(A[W].toarray().T).tobytes()
    # another layout of A: no structured rows, the general path
    other = boxed.A.copy()
    other.data = other.data * 2.0
    assert ctx.pattern.term_rows(other) is None


def test_dual_active_set_solves_the_boxed_step_exactly() -> None:
    from strep.optimize.qp import (
        _SpdSolver,
        factor_qp,
        solve_active_set_qp,
        solve_dual_active_set_qp,
    )

    ctx, boxed, _ = _boxed_problem()
    exact = solve_active_set_qp(boxed, ctx.pattern, max_rounds=30, max_active=5000)
    assert exact is not None and np.count_nonzero(exact[1][: ctx.pattern.n_vars]) >= 10
    f = factor_qp(boxed, ctx.pattern, _SpdSolver(ctx.pattern))
    assert f is not None
    for warm in (None, exact[1], -exact[1]):  # cold, right and wrong-signed warm starts
        dual = solve_dual_active_set_qp(f, max_iter=2000, warm=warm)
        assert dual is not None
        np.testing.assert_allclose(dual[0], exact[0], atol=1e-9)
        np.testing.assert_allclose(dual[1], exact[1], atol=1e-6 * np.abs(exact[1]).max())
    # behind QpSolver: without rounds the dual method takes the QP, not OSQP; with too
    # few iterations it hands it on
    kw = dict(eps_abs=1e-4, eps_rel=1e-4, max_iter=4000, active_set_rounds=0)
    solver = QpSolver(ctx.pattern, **kw, dual_iterations=2000)
    sol = solver.solve(boxed, warm_start=None)
    assert sol.method == "dual" and solver.n_dual == 1 and solver.n_osqp == 0
    np.testing.assert_allclose(sol.x, exact[0], atol=1e-9)
    short = QpSolver(ctx.pattern, **kw, dual_iterations=2)
    assert short.solve(boxed, warm_start=None).method == "osqp" and short.n_dual == 0
