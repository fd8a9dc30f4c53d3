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
    from strep.optimize.qp import _Rows, _SparseRows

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
    assert rows.dense(W).tobytes() == A[W].toarray().tobytes()
    # the rounds take A_W x0 from A x0: each row's product is its own
    assert rows.times(x)[W].tobytes() == rows.product(W, x).tobytes()
    general = _SparseRows(boxed.A)
    assert general.product(W, Y).tobytes() == np.asarray(A[W] @ Y).tobytes()
    assert general.times(x)[W].tobytes() == (A[W] @ x).tobytes()
    assert general.dense(W).tobytes() == rows.dense(W).tobytes()
    # another layout of A: no structured rows, the general path
    other = boxed.A.copy()
    other.data = other.data * 2.0
    assert ctx.pattern.term_rows(other) is None


def test_the_general_path_solves_a_problem_of_another_layout_like_the_pattern_path() -> None:
    # A with an explicit zero entry more: not the pattern's layout, so the rounds index
    # its sparse rows (_SparseRows); the same active set, the same solution
    import scipy.sparse as sp

    from strep.optimize.qp import solve_active_set_qp

    ctx, boxed, _ = _boxed_problem()
    coo = boxed.A.tocoo()
    rows, cols = np.append(coo.row, 0), np.append(coo.col, 5)  # (0, 5) stored, value 0
    A = sp.csc_matrix((np.append(coo.data, 0.0), (rows, cols)), shape=coo.shape)
    assert A.nnz == boxed.A.nnz + 1 and ctx.pattern.term_rows(A) is None
    other = type(boxed)(P=boxed.P, q=boxed.q, A=A, l=boxed.l, u=boxed.u, meta=boxed.meta)
    exact = solve_active_set_qp(boxed, ctx.pattern, max_rounds=30, max_active=5000)
    general = solve_active_set_qp(other, ctx.pattern, max_rounds=30, max_active=5000)
    assert exact is not None and general is not None
    np.testing.assert_allclose(general[0], exact[0], atol=1e-12)
    np.testing.assert_array_equal(general[1] != 0, exact[1] != 0)


def test_the_qp_objective_is_the_sparse_expression_bit_for_bit() -> None:
    # objective() calls scipy's kernels directly; the bits are those of the expression
    _, boxed, _ = _boxed_problem()
    P, q = boxed.P, boxed.q
    rng = np.random.default_rng(1)
    for _ in range(3):
        x = rng.standard_normal(q.size)
        Px = P @ x + P.T @ x - P.diagonal() * x
        assert boxed.objective(x) == float(0.5 * x @ Px + q @ x)
    x = rng.standard_normal(2 * q.size)[::2]  # not contiguous: the expression itself
    Px = P @ x + P.T @ x - P.diagonal() * x
    assert boxed.objective(x) == float(0.5 * x @ Px + q @ x)


def test_a_residual_cost_is_computed_once_and_is_the_weighted_square_sum() -> None:
    from strep.optimize.protocol import Residual

    rng = np.random.default_rng(3)
    r, w = rng.standard_normal((5, 3)), rng.uniform(size=(5, 3))
    res = Residual("e", "cost", np.arange(5), r, None, w)
    assert res.cost() == float(np.sum(w * r**2)) and res.__dict__["_cost"] == res.cost()
    assert res == Residual("e", "cost", res.knots, r, None, w)  # the memo is not a field
    assert Residual("g", "constraint", np.arange(5), r, None, w).cost() == 0.0


def test_constant_jacobian_products_are_kept_only_for_the_same_weights() -> None:
    from strep.optimize.qp import _GN_CACHE, _gauss_newton_products

    rng = np.random.default_rng(2)
    J = rng.standard_normal((20, 7, 21))
    J.setflags(write=False)
    w = rng.uniform(0.5, 2.0, (20, 7))

    def fresh(weight):
        WJt = (weight[:, :, None] * J).transpose(0, 2, 1)
        return WJt, WJt @ J

    first = _gauss_newton_products(J, w)
    again = _gauss_newton_products(J, w.copy())  # equal weights, another array: kept
    assert again[1] is first[1] and id(J) in _GN_CACHE
    assert again[1].tobytes() == fresh(w)[1].tobytes()
    w2 = w.copy()
    w2[3, 2] *= 1.5
    other = _gauss_newton_products(J, w2)  # other weights: computed anew
    assert other[1] is not first[1] and other[1].tobytes() == fresh(w2)[1].tobytes()
    writable = J.copy()  # a Jacobian that may change: never kept
    _gauss_newton_products(writable, w)
    assert id(writable) not in _GN_CACHE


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


def test_knot_layouts_choose_slice_fancy_index_or_add_at() -> None:
    from strep.optimize.qp import _knot_layout

    cases = {
        (): "unique",
        (4,): "consecutive",
        (3, 4, 5, 6): "consecutive",
        (3, 5, 6): "unique",
        (6, 3, 5): "unique",
        (3, 3, 5): "repeated",
        (5, 4, 5): "repeated",
    }
    for knots, layout in cases.items():
        assert _knot_layout(np.array(knots, dtype=np.int64)) == layout, knots
