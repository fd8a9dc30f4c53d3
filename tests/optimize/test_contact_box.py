"""The per-knot trust box after steps rejected at new contacts (``sqp.contact_box``).

Each test fails if the part it covers were undone or wrong: the knots of new hinge cost
are found (and only those), the box narrows there and at the neighbours and grows back
after accepted steps, the QP's bounds hold the box, and with the option off the bounds
are the box's own arrays (the old path).
"""

from __future__ import annotations

import numpy as np

import strep.optimize.sqp as sqp
from strep.optimize.protocol import Residual
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import (
    OptimizerContext,
    _accept,
    _Box,
    _contact_box,
    _contact_knots,
    _Evaluation,
    _knot_bounds,
    _SqpState,
    optimize_candidate,
)
from strep.optimize.synthetic import box_points, placement_reference, top_grasps

POINTS = box_points((0.03, 0.03, 0.05))
T, NJ = 10, 7


def _ev(knots: list[int], gaps: list[float], *, hinge: bool = True) -> _Evaluation:
    r = np.array(gaps, dtype=float)[:, None]
    res = Residual(
        "table", "cost", np.array(knots, int), r, None, np.full_like(r, 1e5), hinge=hinge
    )
    return _Evaluation(kin=None, residuals=[res], cost=res.cost(), violation=0.0)  # type: ignore[arg-type]


def _settings(**sqp_fields: float) -> OptimizerSettings:
    return OptimizerSettings.model_validate({"sqp": sqp_fields})


def test_contact_knots_are_where_the_hinge_cost_rose() -> None:
    before = _ev([2, 2, 5], [0.01, 0.01, 0.02])
    after = _ev([2, 5, 7], [0.01, 0.02, 0.001])  # knot 2 fell, 5 the same, 7 new
    assert np.flatnonzero(_contact_knots(before, after, T)).tolist() == [7]
    deeper = _ev([2, 2, 5], [0.01, 0.01, 0.03])
    assert np.flatnonzero(_contact_knots(before, deeper, T)).tolist() == [5]
    # rows that are no hinge's do not count
    other = _ev([1], [0.5], hinge=False)
    assert not _contact_knots(
        before, _Evaluation(None, before.residuals + other.residuals, 0, 0), T
    )[1]  # type: ignore[arg-type]


def _state() -> _SqpState:
    return _SqpState(Q=np.zeros((T, NJ)), ev=_ev([], []), mu=1e-3, rho=1.0)


def test_box_narrows_at_the_contact_knots_and_neighbours_and_grows_back() -> None:
    s = _settings(contact_box=0.5, contact_box_spread=1)
    st = _state()
    dQ = np.full((T, NJ), 0.2)
    dQ[4, 3] = 0.4
    rose = np.zeros(T, bool)
    rose[4] = True
    _contact_box(s, st, dQ, rose)
    assert st.knot_box is not None
    np.testing.assert_allclose(st.knot_box[[3, 4, 5]], [0.1, 0.2, 0.1])
    np.testing.assert_allclose(np.delete(st.knot_box, [3, 4, 5]), 0.5)
    _contact_box(s, st, np.full((T, NJ), 1e-5), rose)  # never below 1e-3 rad, never wider
    np.testing.assert_allclose(st.knot_box[[3, 4, 5]], 1e-3)
    merit = 1.0
    for _ in range(9):  # 1e-3 * 2^9 > 0.5
        assert st.knot_box is not None
        _accept(s, st, st.Q, st.ev, 0.5, 0.1 * merit, merit, 0.1)
        merit *= 0.9
    assert st.knot_box is None  # back to sqp.max_step_rad everywhere


def test_box_spread_wider_than_the_knots_covers_them_all() -> None:
    """A spread whose window (2 spread + 1 knots) is longer than the trajectory (a short
    reference, or a large ``contact_box_spread``): every knot within the spread narrows,
    the others keep their box, and the box keeps one value per knot."""
    s = _settings(contact_box=0.5, contact_box_spread=2)
    st = _SqpState(Q=np.zeros((4, NJ)), ev=_ev([], []), mu=1e-3, rho=1.0)
    rose = np.array([False, False, False, True])
    _contact_box(s, st, np.full((4, NJ), 0.2), rose)
    assert st.knot_box is not None and st.knot_box.shape == (4,)
    np.testing.assert_allclose(st.knot_box, [0.5, 0.1, 0.1, 0.1])
    st = _state()
    rose = np.zeros(T, bool)
    rose[[0, 9]] = True
    step = np.full((T, NJ), 0.4)
    _contact_box(_settings(contact_box=0.5, contact_box_spread=3 * T), st, step, rose)
    assert st.knot_box is not None
    np.testing.assert_allclose(st.knot_box, np.full(T, 0.2))
    _contact_box(_settings(contact_box=0.25, contact_box_spread=0), st, step, rose)
    np.testing.assert_allclose(st.knot_box, [0.1] + [0.2] * (T - 2) + [0.1])


def test_knot_bounds_hold_the_box_and_are_the_old_arrays_when_off() -> None:
    box = _Box(lo=np.full(NJ, -2.0), hi=np.full(NJ, 2.0), v_step=np.ones((T - 1, NJ)))
    st = _state()
    st.Q[:, 0] = 1.9
    lo, hi = _knot_bounds(st, box, True)
    assert lo is box.lo and hi is box.hi
    st.knot_box = np.full(T, 0.5)
    st.knot_box[2] = 0.05
    lo, hi = _knot_bounds(st, box, True)
    assert lo.shape == hi.shape == (T, NJ)
    assert (
        hi[2, 0] == 1.9 + 0.05 and lo[2, 0] == 1.9 - 0.05 and hi[2, 1] == 0.05 and lo[2, 1] == -0.05
    )
    assert hi[3, 0] == 2.0 and hi[3, 1] == 0.5 and lo[3, 0] == 1.9 - 0.5
    assert _knot_bounds(st, box, False)[0] is box.lo  # trust box off: no per-knot box


def test_table_contact_case_runs_with_the_box_and_its_steps_keep_it(monkeypatch) -> None:
    """The video pushes the object 8 cm into the table: steps are rejected at new table
    contacts; every later QP step stays inside the per-knot box."""
    T0 = np.eye(4)
    T0[:3, 3] = [0.35, -0.1, 0.05]
    ref = placement_reference(T0, n_samples=90, drop=-0.08)
    s = _settings(contact_box=0.5, contact_box_growth=1.0)  # the box alone holds the step
    ctx = OptimizerContext.create(ref, settings=s, object_points_obj=POINTS, table_z=0.0)
    inner = sqp._trial_point
    boxed: list[float] = []

    def trial(ctx, terms, st, box, dQ):  # type: ignore[no-untyped-def]
        if st.knot_box is not None and not st.box_off and st.ev.violation <= 1e-9:
            boxed.append(float(np.max(np.abs(dQ).max(axis=1) - st.knot_box)))
        return inner(ctx, terms, st, box, dQ)

    monkeypatch.setattr(sqp, "_trial_point", trial)
    res = optimize_candidate(ctx, top_grasps(T0, 1)[0], T0)
    assert np.all(np.isfinite(res.q)) and not res.feasible
    assert boxed, "no step was taken under a per-knot box"
    assert max(boxed) <= 1e-6
