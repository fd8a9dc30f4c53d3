"""The SQP's stopping rule, second-order correction and active-set QP path (issue 18).

Each test fails if the change it covers were undone or wrong: the loop may not stop
while the iterate violates its constraints; the correction restores the grasp rows at
knot 0 (before, knot 0 was held fixed); stopping early does not leave cost on the table
(a converged candidate's cost equals the one of a much tighter run); a warm-started
active set is solved at once and gives the cold solution. (The active-set
rounds' step against OSQP's: ``test_optimize_qp_cvxpy.py``.)
"""

from __future__ import annotations

import numpy as np

from strep.optimize.qp import solve_active_set_qp
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import (
    OptimizerContext,
    _accept,
    _evaluate,
    _Evaluation,
    _project,
    _SqpState,
    candidate_problem,
    optimize_candidate,
)
from strep.optimize.synthetic import box_points, placement_reference, top_grasps

POINTS = box_points((0.03, 0.03, 0.05))


def _case(settings: OptimizerSettings | None = None):
    T0 = np.eye(4)
    T0[:3, 3] = [0.35, -0.1, 0.05]
    ref = placement_reference(T0, n_samples=150)
    ctx = OptimizerContext.create(
        ref,
        settings=settings if settings is not None else OptimizerSettings(),
        object_points_obj=POINTS,
        table_z=0.0,
    )
    return ctx, top_grasps(T0, 1)[0], T0


def _evaluation(cost: float, violation: float) -> _Evaluation:
    return _Evaluation(kin=None, residuals=[], cost=cost, violation=violation)  # type: ignore[arg-type]


def test_a_tiny_merit_decrease_stops_the_loop_only_at_a_feasible_iterate() -> None:
    s = OptimizerSettings()
    tol = s.sqp.tol_violation
    Q = np.zeros((3, 7))
    for violation, done in ((10 * tol, False), (0.5 * tol, True)):
        st = _SqpState(Q=Q, ev=_evaluation(1.0, 0.0), mu=1e-2, rho=1.0)
        # relative decrease 1e-6 < tol_cost_rel: converged only if feasible
        stop = _accept(s, st, Q, _evaluation(1.0 - 1e-6, violation), 1.0, 1e-6, 1.0, 1e-2)
        assert stop is done
        assert st.status == ("converged" if done else "max_iterations")


def test_a_tiny_decrease_from_a_mispredicted_step_is_not_convergence_when_asked() -> None:
    # qp28's II microwave v2: a candidate stopped "converged" on an accepted step of gain
    # ratio 0.003 (actual over predicted decrease) after two rejections
    Q = np.zeros((3, 7))
    on = OptimizerSettings.model_validate({"sqp": {"converge_min_ratio": 0.1}})
    for s, ratio, done in (
        (OptimizerSettings(), 0.003, True),  # the default: any accepted step counts
        (on, 0.003, False),
        (on, 0.1, True),
        (on, 0.9, True),
    ):
        st = _SqpState(Q=Q, ev=_evaluation(1.0, 0.0), mu=1e-2, rho=1.0)
        stop = _accept(s, st, Q, _evaluation(1.0 - 1e-6, 0.0), ratio, 1e-6, 1.0, 1e-2)
        assert stop is done, (s.sqp.converge_min_ratio, ratio)
        # a step below tol_step_rad stops the loop whatever the ratio
        st = _SqpState(Q=Q, ev=_evaluation(1.0, 0.0), mu=1e-2, rho=1.0)
        assert _accept(s, st, Q, _evaluation(1.0 - 1e-6, 0.0), ratio, 1e-6, 1.0, 1e-7)


def test_slow_steps_in_a_row_stop_the_loop_and_a_fast_or_infeasible_one_resets_the_run() -> None:
    s = OptimizerSettings.model_validate({"sqp": {"stall_iterations": 2}})
    assert OptimizerSettings().sqp.stall_iterations == 0  # off by default
    n = s.sqp.stall_iterations
    rel = 0.5 * s.sqp.stall_cost_rel  # slow, but above tol_cost_rel: no convergence test fires
    assert rel > s.sqp.tol_cost_rel and n >= 2
    Q = np.zeros((3, 7))

    def step(st: _SqpState, rel_decrease: float, violation: float = 0.0) -> bool:
        m = st.ev.cost
        new = _evaluation(m * (1.0 - rel_decrease), violation)
        return _accept(s, st, Q, new, 1.0, m * rel_decrease, m, 1e-2)

    st = _SqpState(Q=Q, ev=_evaluation(1.0, 0.0), mu=1e-2, rho=1.0)
    assert not any(step(st, rel) for _ in range(n - 1))
    assert not step(st, 10 * s.sqp.stall_cost_rel)  # a fast step: the run starts again
    assert not step(st, rel, violation=10 * s.sqp.tol_violation)  # infeasible: not counted
    assert not any(step(st, rel) for _ in range(n - 1))
    assert step(st, rel) and st.status == "converged"
    off = s.model_copy(update={"sqp": s.sqp.model_copy(update={"stall_iterations": 0})})
    st = _SqpState(Q=Q, ev=_evaluation(1.0, 0.0), mu=1e-2, rho=1.0)
    assert not any(
        _accept(
            off,
            st,
            Q,
            _evaluation(st.ev.cost * (1 - rel), 0.0),
            1.0,
            st.ev.cost * rel,
            st.ev.cost,
            1e-2,
        )
        for _ in range(3 * n)
    )


def test_the_correction_restores_the_grasp_rows_at_knot_0() -> None:
    ctx, grasp, T0 = _case()
    res = optimize_candidate(ctx, grasp, T0)
    assert res.feasible, res.violations
    _, terms, _ = candidate_problem(ctx, grasp, T0, Q=res.q)
    v_step = np.full((res.q.shape[0] - 1, 7), 10.0)  # velocity rows out of the way
    Q = res.q.copy()
    Q[0] += 0.02 * np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0])  # off the grasp pose
    ev = _evaluate(ctx, terms, Q, v_step)
    assert ev.violation > 1e-3
    lo, hi = ctx.panda.q_lower, ctx.panda.q_upper
    ev_soc = _evaluate(ctx, terms, _project(Q, ev, lo, hi, 1e-6), v_step)
    # one Gauss-Newton step on the grasp rows: the violation falls quadratically
    assert ev_soc.violation < 0.05 * ev.violation


def test_a_converged_candidate_stops_at_the_cost_of_a_much_tighter_run() -> None:
    ctx, grasp, T0 = _case()
    res = optimize_candidate(ctx, grasp, T0)
    assert res.status == "converged" and res.feasible
    tight = OptimizerSettings().updated(
        sqp={"tol_cost_rel": 1e-9, "tol_cost_abs": 1e-12, "tol_step_rad": 1e-9}
    )
    ctx_t, _, _ = _case(tight)
    res_t = optimize_candidate(
        ctx_t,
        grasp,
        T0,
    )
    assert res_t.status == "converged" and res_t.iterations >= res.iterations
    # the converged cost is within 0.1 % of where the loop ends anyway, the knots within
    # 0.02 rad (main before issue 18's round 8: 2.7 % and 0.06 rad, and the tight run at
    # the 30-iteration cap: the null-space steps were rejected or undone by the grasp rows)
    assert res.selection_cost <= res_t.selection_cost * 1.001
    np.testing.assert_allclose(res.q, res_t.q, atol=0.02)


def test_a_warm_active_set_solves_in_round_0_and_gives_the_cold_solution() -> None:
    # the first step from the guess under a 5 mrad trust box: 76 box rows active
    ctx, grasp, T0 = _case(OptimizerSettings().updated(sqp={"max_step_rad": 0.005}))
    problem, _, _ = candidate_problem(ctx, grasp, T0)
    assert solve_active_set_qp(problem, ctx.pattern, max_rounds=0) is None
    cold = solve_active_set_qp(problem, ctx.pattern, max_rounds=20)
    assert cold is not None and int(np.sum(cold[1] != 0)) > 50
    warm = solve_active_set_qp(problem, ctx.pattern, max_rounds=0, warm=cold[1])
    assert warm is not None
    np.testing.assert_allclose(warm[0], cold[0], atol=1e-9)
    # a partly wrong warm start (10 inactive bound rows held) ends at the same solution
    wrong = cold[1].copy()
    wrong[np.nonzero(cold[1][: ctx.pattern.n_bound_rows] == 0)[0][::20][:10]] = 1.0
    again = solve_active_set_qp(problem, ctx.pattern, max_rounds=20, warm=wrong)
    assert again is not None
    np.testing.assert_allclose(again[0], cold[0], atol=1e-9)
