"""The tail of an articulated motion the arm cannot follow (strep.optimize.reach_tail)."""

from __future__ import annotations

import numpy as np
import pytest

from strep.optimize.reach_tail import TAIL_TOL_M, hold_from, tail_candidate, unreachable_tail
from strep.optimize.result import CandidateResult, Selection
from strep.optimize.robot import load_panda, tcp_pose
from strep.transfer.reference import ObjectReference, PhaseSpec
from strep.vocab import MotionSource, OrientationMode

N_KNOTS = 40
Q_READY = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


@pytest.fixture(scope="module")
def panda():
    return load_panda()


def _case(panda, tail_off_m: float, first_bad: int):
    """A candidate whose achieved object (FK of its knots, T_tcp_obj = I) lies on the
    reference up to knot ``first_bad`` and ``tail_off_m`` off it from there."""
    q = Q_READY + np.outer(0.02 * np.arange(N_KNOTS), np.eye(7)[0])
    T = np.stack([tcp_pose(panda, qk) for qk in q])
    ref = T.copy()
    ref[first_bad:, 0, 3] += tail_off_m
    spec = PhaseSpec("open", MotionSource.retain_video, OrientationMode.full_tracking)
    reference = ObjectReference(ref, np.zeros(N_KNOTS, int), (spec,), fps=20.0)
    res = CandidateResult(
        grasp_index=0, status="converged", feasible=True, violations=[], iterations=1,
        time_per_iteration_s=0.0, solve_time_s=0.0, term_costs={}, selection_cost=1.0,
        phase_tracking={}, q=q, knot_sample_index=np.arange(N_KNOTS),
        knot_time_s=np.arange(N_KNOTS) / 20.0, T_tcp_obj=np.eye(4), T_world_tcp_grasp=T[0],
    )  # fmt: skip
    return res, reference


def test_a_sustained_tail_is_cut_before_it(panda) -> None:
    res, reference = _case(panda, 0.02, first_bad=30)
    cut = unreachable_tail(res, reference, panda)
    assert cut is not None and cut.sample == 29
    assert cut.error_max_m == pytest.approx(0.02, abs=1e-9)
    held = hold_from(reference, cut.sample)
    assert np.array_equal(held.T_world_obj[:30], reference.T_world_obj[:30])
    assert np.array_equal(held.T_world_obj[30:], np.repeat(reference.T_world_obj[29:30], 10, 0))
    assert "cannot follow phase 'open'" in cut.warning()


@pytest.mark.parametrize(
    ("off", "first_bad"),
    [(0.5 * TAIL_TOL_M, 30), (0.02, 10)],  # within tolerance; tail longer than the kept half
)
def test_no_cut(panda, off: float, first_bad: int) -> None:
    res, reference = _case(panda, off, first_bad)
    assert unreachable_tail(res, reference, panda) is None


def test_a_tracked_end_is_not_a_tail(panda) -> None:
    res, reference = _case(panda, 0.02, first_bad=30)
    T = reference.T_world_obj.copy()
    T[-1] = tcp_pose(panda, res.q[-1])  # the last knot tracked again
    back = ObjectReference(T, reference.phase, reference.phases, fps=20.0)
    assert unreachable_tail(res, back, panda) is None


def test_tail_candidate_falls_back_to_tracking_only_failures(panda) -> None:
    res, _ = _case(panda, 0.02, first_bad=30)
    bad = res.__class__(**{**res.__dict__, "feasible": False, "violations": ["E_pos[open]: x"]})
    other = res.__class__(**{**bad.__dict__, "violations": ["grasp: unreachable"]})
    assert tail_candidate(Selection([other, bad], None)) is bad
    assert tail_candidate(Selection([other], None)) is None
    assert tail_candidate(Selection([bad, res], 1)) is res
