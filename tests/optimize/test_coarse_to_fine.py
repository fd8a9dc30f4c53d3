"""The coarse-to-fine solve (``problem.coarse_knots``, issue 18, ctf29; off by default).

Measured in docs/optimizer.md, "Coarse-to-fine solve". Each test fails if what it covers
were undone or wrong: the interpolation keeps the joint limits, knot 0 and the coarse
knots; the fine SQP from a coarse solution reaches the direct solve's tracking on a real
(synthetic-placement) problem; a failed coarse stage falls back to the direct solve bit
for bit; off, ``select_grasp`` gives the direct solve's plan bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from strep.optimize.coarse import coarse_context, interpolate_knots, optimize_coarse_to_fine
from strep.optimize.robot import load_panda
from strep.optimize.select import select_grasp
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.optimize.synthetic import box_points, placement_reference, top_grasps
from strep.vocab import OrientationMode

POINTS = box_points((0.03, 0.03, 0.05))


def _T0() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [0.35, -0.1, 0.05]
    return T


@pytest.fixture(scope="module")
def case():
    """A 300-sample upright placement (100 fine knots) and two top grasps."""
    T0 = _T0()
    ref = placement_reference(
        T0, n_samples=300, yaw_total=0.4, place_mode=OrientationMode.axis_constrained
    )
    return ref, T0, top_grasps(T0, 2)


def _ctx(ref, settings: OptimizerSettings) -> OptimizerContext:
    return OptimizerContext.create(ref, settings=settings, object_points_obj=POINTS, table_z=0.0)


def _settings(**problem) -> OptimizerSettings:
    return OptimizerSettings.model_validate({"problem": problem})


def test_the_interpolation_keeps_the_limits_knot_0_and_the_coarse_knots() -> None:
    panda = load_panda()
    lo, hi = panda.q_lower, panda.q_upper
    rng = np.random.default_rng(0)
    t_c = np.array([0.0, 0.3, 0.5, 1.1, 1.6, 2.0])
    Qc = lo + (hi - lo) * rng.uniform(0.0, 1.0, (t_c.size, 7))
    Qc[2:4, 3] = hi[3]  # two knots on a limit: a cubic through them would overshoot it
    Qc[1, 0] = lo[0]
    t_f = np.linspace(0.0, 2.0, 41)
    q_fine = interpolate_knots(Qc, t_c, t_f, lo, hi)
    assert q_fine.shape == (41, 7)
    assert np.all(q_fine >= lo) and np.all(q_fine <= hi)
    np.testing.assert_array_equal(q_fine[0], Qc[0])  # knot 0 (the grasp IK) as it was
    np.testing.assert_allclose(q_fine[-1], Qc[-1], atol=1e-12)
    at = [int(np.argmin(np.abs(t_f - t))) for t in t_c]
    np.testing.assert_allclose(q_fine[at], Qc, atol=1e-12)  # through the coarse knots
    # between two knots on the limit it stays on it (shape-preserving, no overshoot)
    inside = (t_f >= 0.5) & (t_f <= 1.1)
    np.testing.assert_array_equal(q_fine[inside, 3], hi[3])


def test_the_coarse_context_is_off_at_0_and_when_the_fine_knots_are_fewer(case) -> None:
    ref, _, _ = case
    assert coarse_context(_ctx(ref, _settings())) is None
    assert coarse_context(_ctx(ref, _settings(coarse_knots=120))) is None
    coarse = coarse_context(_ctx(ref, _settings(coarse_knots=30)))
    assert coarse is not None and coarse.schedule.n_knots <= 30
    assert coarse.schedule.time_s[0] == 0.0
    assert coarse.schedule.time_s[-1] == pytest.approx((ref.n_samples - 1) / ref.fps)


def test_coarse_to_fine_reaches_the_direct_solves_tracking(case) -> None:
    ref, T0, grasps = case
    ctx = _ctx(ref, _settings(coarse_knots=30))
    coarse = coarse_context(ctx)
    assert coarse is not None
    for grasp in grasps:
        direct = optimize_candidate(ctx, grasp, T0)
        c2f = optimize_coarse_to_fine(ctx, coarse, grasp, T0)
        assert direct.feasible and c2f.feasible, (direct.violations, c2f.violations)
        assert c2f.notes[0].startswith("coarse-to-fine: ") and "the fine SQP" in c2f.notes[0]
        assert c2f.n_knots == direct.n_knots == ctx.schedule.n_knots
        assert c2f.time_scale == direct.time_scale
        for name, pt in direct.phase_tracking.items():
            got = c2f.phase_tracking[name]
            assert got.position_max_m <= max(pt.position_max_m, 1e-4) + 2e-4, name
            if pt.orientation_max_deg is not None:
                assert got.orientation_max_deg is not None
                assert got.orientation_max_deg <= max(pt.orientation_max_deg, 0.05) + 0.05
        assert c2f.selection_cost <= 1.05 * direct.selection_cost


def test_a_failed_coarse_stage_gives_the_direct_solve_bit_for_bit(case) -> None:
    """A coarse stage held to a tracking tolerance it cannot meet (1 nm) ends
    infeasible; the candidate is then the direct solve (its guess and time scale), equal
    bit for bit."""
    ref, T0, grasps = case
    ctx = _ctx(ref, _settings(coarse_knots=30))
    short = OptimizerSettings.model_validate(
        {"problem": {"max_knots": 30}, "tolerances": {"tracking_pos_m": 1e-9}}
    )
    coarse = _ctx(ref, short)
    assert not optimize_candidate(coarse, grasps[0], T0).feasible  # the premise
    direct = optimize_candidate(ctx, grasps[0], T0)
    res = optimize_coarse_to_fine(ctx, coarse, grasps[0], T0)
    assert "infeasible: the direct solve" in res.notes[0]
    np.testing.assert_array_equal(res.q, direct.q)
    assert res.iterations == direct.iterations and res.selection_cost == direct.selection_cost
    assert res.time_scale == direct.time_scale and res.feasible == direct.feasible


def test_off_select_grasp_is_the_direct_solve_bit_for_bit(case) -> None:
    ref, T0, grasps = case
    settings = _settings(candidate_workers=1)
    sel = select_grasp(ref, grasps, T0, object_points_obj=POINTS, settings=settings)
    ctx = _ctx(ref, settings)
    for i, grasp in enumerate(grasps):
        direct = optimize_candidate(ctx, grasp, T0, grasp_index=i)
        got = sel.candidates[i]
        np.testing.assert_array_equal(got.q, direct.q)
        assert got.iterations == direct.iterations and got.notes == direct.notes
        assert not any(n.startswith("coarse-to-fine") for n in got.notes)
    on = select_grasp(
        ref,
        grasps,
        T0,
        object_points_obj=POINTS,
        settings=_settings(candidate_workers=1, coarse_knots=30),
    )
    assert all(c.notes[0].startswith("coarse-to-fine: ") for c in on.candidates)


def test_a_candidate_below_coarse_min_missed_is_the_direct_solve_bit_for_bit() -> None:
    """``problem.coarse_min_missed`` above the guess's missed knots: the candidate takes
    the direct solve from the guess already made (its time scale passed on), equal to
    ``optimize_candidate`` bit for bit, notes included, with no coarse stage. The case (a
    60 cm placement in 2 s) has knots the guess's IK misses and a time scale > 1, which
    ``optimize_candidate`` would read differently from the guess alone."""
    T0 = _T0()
    ref = placement_reference(T0, n_samples=60, distance=0.6, yaw_total=0.4)
    grasp = top_grasps(T0, 1)[0]
    ctx = _ctx(ref, _settings(coarse_knots=20, coarse_min_missed=10**6))
    coarse = coarse_context(ctx)
    assert coarse is not None
    direct = optimize_candidate(ctx, grasp, T0)
    assert direct.time_scale > 1.0 and any("IK missed" in n for n in direct.notes)  # premise
    res = optimize_coarse_to_fine(ctx, coarse, grasp, T0)
    np.testing.assert_array_equal(res.q, direct.q)
    assert res.notes == direct.notes
    assert not any(n.startswith("coarse-to-fine") for n in res.notes)
    assert res.iterations == direct.iterations and res.selection_cost == direct.selection_cost
    assert res.time_scale == direct.time_scale and res.feasible == direct.feasible


def test_coarse_knots_1_is_refused() -> None:
    with pytest.raises(ValidationError, match="coarse_knots must be 0"):
        _settings(coarse_knots=1)
    assert _settings(coarse_knots=2).problem.coarse_knots == 2
