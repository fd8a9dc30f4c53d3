"""Grasp selection that prefers well-posed grasps, and reach within a grasp's uncertainty."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strep.optimize.robot import load_panda
from strep.optimize.select import (
    TIE_BAND_REL,
    grasp_risk,
    limit_margin_risk,
    rank_candidates,
    select_grasp,
)
from strep.optimize.synthetic import box_points, placement_reference, top_grasps
from strep.optimize.variants import Bounds, Offset, offsets, reach, search_variant
from strep.skill.models import GraspUncertainty

POINTS = box_points((0.03, 0.03, 0.05))


def _unc(
    opening: float, approach: float = 1.0, margin: float | None = 0.04, **kw
) -> GraspUncertainty:
    ill = opening > 15 or approach > 15 or (margin is not None and margin < 0)
    return GraspUncertainty(
        opening_sigma_deg=opening,
        approach_sigma_deg=approach,
        position_sigma_m=0.002,
        depth_noise_m=0.001,
        jaw_margin_m=margin,
        ill_posed=ill,
        why=["opening direction uncertain"] if ill else [],
        **kw,
    )


WELL, ILL = _unc(5.0), _unc(40.0, cue_separation_px=4.0)


def test_risk_grows_with_each_uncertainty() -> None:
    assert grasp_risk(None) == 0.0
    assert grasp_risk(_unc(5.0)) < grasp_risk(_unc(10.0)) < grasp_risk(_unc(20.0))
    assert grasp_risk(_unc(5.0, approach=12.0)) > grasp_risk(_unc(5.0))
    assert grasp_risk(_unc(5.0, margin=0.002)) > grasp_risk(_unc(5.0, margin=0.02))


def test_near_tie_goes_to_the_well_posed_grasp() -> None:
    # the ill-posed one is 0.1 % cheaper (the case): the well-posed one wins
    order, ranking = rank_candidates([0.999, 1.0], [True, True], [ILL, WELL])
    assert order == [1, 0]
    assert ranking[1]["verdict"].startswith("chosen")
    assert ranking[0]["ill_posed"] and "ill-posed" in ranking[0]["verdict"]
    # two well-posed near-ties: the better-posed wins although 1 % costlier
    order, ranking = rank_candidates([0.99, 1.0], [True, True], [_unc(12.0), _unc(3.0)])
    assert order == [1, 0]
    assert "tie band" in ranking[1]["verdict"] and "riskier" in ranking[0]["verdict"]


def test_a_much_cheaper_ill_posed_grasp_still_ranks_after_a_well_posed_one() -> None:
    """The rule: its cost was evaluated at a direction the cue does not determine."""
    order, _ = rank_candidates([0.5, 1.0, 1.3], [True, True, True], [ILL, WELL, _unc(6.0)])
    assert order == [1, 2, 0]
    # only ill-posed candidates feasible: they are used, best first, and it says so
    order, ranking = rank_candidates([0.5, 1.0], [True, False], [ILL, WELL])
    assert order == [0]
    assert "although ill-posed" in ranking[0]["verdict"]
    assert ranking[1]["rank"] is None and ranking[1]["verdict"] == "infeasible"


def test_outside_the_tie_band_cost_decides() -> None:
    c = 1.0 + 2 * TIE_BAND_REL
    order, ranking = rank_candidates([1.0, c], [True, True], [_unc(12.0), _unc(1.0)])
    assert order == [0, 1]
    assert "outside" in ranking[1]["verdict"]
    # no uncertainty known (an old binding): the cheapest, as before
    order, _ = rank_candidates([1.0, 0.9, float("inf")], [True, True, False], [None] * 3)
    assert order == [1, 0]


def test_select_grasp_breaks_an_exact_tie_for_the_well_posed_grasp() -> None:
    """Real optimization: the same grasp twice, once with an ill-posed cue. The old rule
    (lowest cost, first of equals) took the first; now the well-posed one wins."""
    T0 = np.eye(4)
    T0[:3, 3] = [0.45, -0.15, 0.05]
    ref = placement_reference(T0, n_samples=60)
    g = top_grasps(T0, 1)[0]
    kw = dict(object_points_obj=POINTS, table_z=0.0)
    old = select_grasp(ref, [g, g], T0, **kw)  # type: ignore[arg-type]
    assert old.chosen == 0
    sel = select_grasp(ref, [g, g], T0, uncertainties=[ILL, WELL], **kw)  # type: ignore[arg-type]
    assert sel.candidates[0].selection_cost == pytest.approx(sel.candidates[1].selection_cost)
    assert sel.chosen == 1 and sel.order == [1, 0]
    assert sel.to_dict()["ranking"][0]["ill_posed"]


def _edge_grasp(x: float) -> np.ndarray:
    """Top-down grasp at the edge of the Panda's reach, TCP x pointing away from the base."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [x, 0.0, 0.05]
    return T


ALONG = _unc(3.0, approach=0.0, along_m=[-0.03, 0.03])


def test_unreachable_grasp_is_recovered_by_a_variant_within_its_uncertainty() -> None:
    panda = load_panda()
    T = _edge_grasp(0.82)  # 16 mm beyond reach, on a part 6 cm long along x
    assert not reach(panda, T).reachable
    found = search_variant(panda, T, ALONG)
    assert found.pose is not None and found.offset is not None
    assert -0.03 <= found.offset.along_m < 0 and found.screened <= 32
    assert reach(panda, found.pose).with_margin
    # the whole compile path: the carried object is optimized from the variant
    T0 = T.copy()
    T0[:3, :3] = np.eye(3)
    ref = placement_reference(T0, n_samples=60, distance=-0.3)
    kw = dict(object_points_obj=POINTS, table_z=0.0)
    old = select_grasp(ref, [T], T0, uncertainties=[ALONG], search_variants=False, **kw)  # type: ignore[arg-type]
    assert old.chosen is None and old.candidates[0].status == "grasp_unreachable"
    sel = select_grasp(ref, [T], T0, uncertainties=[ALONG], **kw)  # type: ignore[arg-type]
    res = sel.candidates[0]
    assert sel.chosen == 0 and res.feasible, res.violations
    assert res.variant is not None and res.variant["offset"]["along_m"] < 0
    assert res.notes[0].startswith("grasp varied within its uncertainty: slid")
    assert np.allclose(res.T_world_tcp_grasp, found.pose)


def test_grasp_without_a_reachable_variant_is_rejected_with_the_reason() -> None:
    T = _edge_grasp(0.95)  # 15 cm out: no slide of 3 cm brings it in
    T0 = T.copy()
    T0[:3, :3] = np.eye(3)
    ref = placement_reference(T0, n_samples=60, distance=-0.3)
    sel = select_grasp(ref, [T], T0, uncertainties=[ALONG], object_points_obj=POINTS)
    res = sel.candidates[0]
    assert sel.chosen is None and res.status == "grasp_unreachable"
    (reason,) = res.violations
    assert reason.startswith("grasp: pose unreachable by IK (closest")
    assert "none of" in reason and "variants within its uncertainty" in reason
    assert "slide -30..+30 mm" in reason
    # no uncertainty: nothing to vary, and it says so
    sel = select_grasp(ref, [T], T0, object_points_obj=POINTS)
    assert "no freedom to vary it" in sel.candidates[0].violations[0]


def test_offsets_are_bounded_closest_first_and_within_bounds() -> None:
    b = Bounds(tilt_deg=4.0, roll_deg=10.0, along_lo_m=-0.01, along_hi_m=0.02)
    offs = offsets(b, toward=Offset(30.0, 0.0, 0.0, 0.0), limit=32)
    assert len(offs) == 32
    assert offs[0] == Offset(4.0, 0.0, 0.0, 0.0)  # toward the reached pose, clipped
    for o in offs:
        assert abs(o.tilt_x_deg) <= 4 and abs(o.tilt_y_deg) <= 4 and abs(o.roll_deg) <= 10
        assert -0.01 <= o.along_m <= 0.02
    assert Bounds(0.0, 0.0, 0.0, 0.0).empty


def test_an_offset_pivots_about_the_grasp_centre() -> None:
    T = _edge_grasp(0.5)
    Tv = Offset(tilt_x_deg=10.0, roll_deg=20.0).apply(T)
    assert np.allclose(Tv[:3, 3], T[:3, 3])
    angle = Rotation.from_matrix(T[:3, :3].T @ Tv[:3, :3]).magnitude()
    assert 0.3 < angle < 0.4  # about 22 deg
    assert np.allclose(Offset(along_m=0.02).apply(T)[:3, 3], T[:3, 3] + 0.02 * T[:3, 0])


def test_a_near_tie_at_a_joint_limit_loses_to_its_twin_with_margin() -> None:
    """Twins share their uncertainty; the one whose knots rest on a position limit (the
    bar-tapping case of issue 18: 4.4 % cheaper, joint 2 at its limit, a tap missed in
    the timed plan) ranks after the one with margin, and the verdict says it is riskier."""
    order, ranking = rank_candidates(
        [0.9560, 1.0], [True, True], [WELL, WELL], limit_margins=[0.0, 0.75]
    )
    assert order == [1, 0]
    assert ranking[0]["limit_margin_rad"] == 0.0 and "riskier" in ranking[0]["verdict"]
    # with margin on both, cost decides; outside the tie band, cost decides whatever g is
    assert rank_candidates([0.9560, 1.0], [True, True], [WELL, WELL], limit_margins=[0.06, 0.75])[
        0
    ] == [0, 1]
    assert rank_candidates([0.5, 1.0], [True, True], [WELL, WELL], limit_margins=[0.0, 0.75])[
        0
    ] == [0, 1]


def test_the_limit_margin_risk_grows_below_the_reach_margin() -> None:
    assert limit_margin_risk(None) == 0.0 and limit_margin_risk(0.05) == 0.0
    assert limit_margin_risk(0.0) == pytest.approx(1.0) and 0 < limit_margin_risk(0.03) < 1
