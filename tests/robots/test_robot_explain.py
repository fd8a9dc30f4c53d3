"""Why a candidate fails on the chosen arm (strep.robots.explain), on the real arm models:
the SO-101 cannot point straight down high above the table (its wrist_flex limit), its
jaws reach 14 mm past its TCP, and a joint at its bound is named."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from strep.optimize.ik import solve_ik
from strep.optimize.result import CandidateResult, PhaseTracking
from strep.optimize.robot import load_robot, tcp_pose
from strep.optimize.settings import ToleranceSettings
from strep.plan.tracking import axis_errors
from strep.robots.explain import (
    axis_limit,
    explain_candidate,
    grasp_below_table,
    joints_at_limits,
    line_note,
)
from strep.transfer.reference import ObjectReference, PhaseSpec
from strep.vocab import MotionSource, OrientationMode, Relation

#: TCP z straight down (x, y in the table plane)
R_DOWN = np.diag([1.0, -1.0, -1.0])
#: the object is the TCP frame; its axis -z (the approach reversed) must point up
DOWN = PhaseSpec(
    "place",
    MotionSource.retain_video,
    OrientationMode.axis_constrained,
    axis_object=np.array([0.0, 0.0, -1.0]),
    axis_world=np.array([0.0, 0.0, 1.0]),
    relation=Relation.aligned,
)


def _pose(p: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_DOWN
    T[:3, 3] = p
    return T


def test_jaws_below_the_table_are_the_grasps_fault() -> None:
    """The wiping grasp of the SO-101's world puts its TCP 7.7 mm above the table: with
    the TCP 8 mm behind the maker's gripper frame (before) the jaws reach 14.3 mm past it,
    6.6 mm into the table; with the TCP at that frame's height they reach 6.3 mm."""
    from strep.robots.description import load_description

    so101 = load_robot("so101")
    assert grasp_below_table(so101, _pose([0.2, 0.0, 0.0077]), 0.0) is None
    low = grasp_below_table(so101, _pose([0.2, 0.0, 0.003]), 0.0)
    assert low is not None and "so101's gripper_link reaches 3.3 mm below the table" in low
    assert "its gripper reaches 6.3 mm past the TCP" in low
    desc = load_description("so101")
    back = desc.model_copy(
        update={"tcp": desc.tcp.model_copy(update={"xyz": [-0.0175, 0.0, -0.008]})}
    )
    before = grasp_below_table(load_robot(back), _pose([0.2, 0.0, 0.0077]), 0.0)
    assert before is not None and "reaches 6.6 mm below" in before and "14.3 mm past" in before
    # the Panda's fingers reach 9.5 mm past its TCP: 17.5 mm up clears, 5 mm up does not
    panda = load_robot("panda")
    assert grasp_below_table(panda, _pose([0.5, 0.0, 0.0175]), 0.0) is None
    assert grasp_below_table(panda, _pose([0.5, 0.0, 0.005]), 0.0) is not None


def test_so101_cannot_point_down_high_above_the_table() -> None:
    """The measurement behind the bottle's E_ori[place]: at 13 cm the SO-101's approach
    stays > 5 deg from vertical with wrist_flex at its limit; at 5 cm it is vertical; with
    the wrist_flex range widened (the ablation) vertical at 13 cm too."""
    so101 = load_robot("so101")
    q0 = so101.q_ready
    high, q_high = axis_limit(so101, DOWN, q0, np.eye(4), np.array([0.24, 0.0, 0.13]), 1e-4)
    assert high > 5.0
    assert any(
        s.startswith("wrist_flex at its upper limit") for s in joints_at_limits(so101, q_high)
    )
    low, _ = axis_limit(so101, DOWN, q0, np.eye(4), np.array([0.24, 0.0, 0.05]), 1e-4)
    assert low < 0.5
    hi = so101.q_upper.copy()
    hi[3] = 2.5
    wide = replace(so101, q_upper=hi)
    free, _ = axis_limit(wide, DOWN, q0, np.eye(4), np.array([0.24, 0.0, 0.13]), 1e-4)
    assert free < 0.5


def _candidate(robot, p: list[float]) -> tuple[CandidateResult, ObjectReference]:
    """A one-phase candidate holding the TCP-frame object at p with the arm's best IK."""
    q = solve_ik(robot, _pose(p), robot.q_ready).q
    T = tcp_pose(robot, q)
    err = float(np.degrees(axis_errors(T[None, :3, :3], DOWN)[0]))
    n = 3
    ref = ObjectReference(np.repeat(_pose(p)[None], n, 0), np.zeros(n, int), (DOWN,), 30.0)
    track = PhaseTracking("place", "axis_constrained", n, 0.0, 0.0, "axis", err, err)
    cand = CandidateResult(
        grasp_index=0,
        status="converged",
        feasible=False,
        violations=[f"E_ori[place] (axis_constrained): axis error up to {err:.1f} deg > 5.0 deg"],
        iterations=1,
        time_per_iteration_s=0.0,
        solve_time_s=0.0,
        term_costs={},
        selection_cost=0.0,
        phase_tracking={"place": track},
        q=np.repeat(q[None], n, 0),
        knot_sample_index=np.arange(n),
        knot_time_s=np.arange(n) / 30.0,
        T_tcp_obj=np.eye(4),
        T_world_tcp_grasp=T,
    )
    return cand, ref


def test_the_axis_phase_is_explained_by_the_arm_not_the_optimizer() -> None:
    so101 = load_robot("so101")
    cand, ref = _candidate(so101, [0.24, 0.0, 0.13])
    (why,) = explain_candidate(so101, cand, ref, table_z=0.0, tolerances=ToleranceSettings())
    assert why.startswith("why E_ori[place]: at knot ")
    assert "no so101 configuration holds the axis closer than" in why
    assert "wrist_flex at its upper limit" in why
    # reachable where the axis is: the sentence says the arm does not forbid it
    cand, ref = _candidate(so101, [0.24, 0.0, 0.05])
    cand = replace(
        cand,
        phase_tracking={"place": replace(cand.phase_tracking["place"], orientation_max_deg=8.0)},
    )
    (why,) = explain_candidate(so101, cand, ref, table_z=0.0, tolerances=ToleranceSettings())
    assert "its reach does not forbid the phase there" in why
    # a 6+-joint arm gets no axis sentence; a feasible candidate none at all
    panda = load_robot("panda")
    cand, ref = _candidate(panda, [0.5, 0.0, 0.13])
    assert explain_candidate(panda, cand, ref, table_z=0.0, tolerances=ToleranceSettings()) == []
    ok = replace(cand, feasible=True)
    assert explain_candidate(panda, ok, ref, table_z=0.0, tolerances=ToleranceSettings()) == []


def test_retreat_note_names_the_bound_and_the_tilt_rising_needs() -> None:
    so101 = load_robot("so101")
    # the bar_tapping release (so101 world, variant 1): the approach vertical 7.6 cm up,
    # 0.28 m out, wrist_flex at its bound
    q = np.array([0.012, 0.387, -0.475, so101.q_upper[3], 1.192])
    assert tcp_pose(so101, q)[2, 2] < -0.999
    note = line_note(so101, q, "release", 0.10)
    assert note.startswith("; at the release wrist_flex at its upper limit (1.658 rad)")
    tilt = float(note.split("no closer than ")[1].split(" deg")[0])
    assert tilt > 20.0  # rising 10 cm with the approach vertical is out of reach
    assert line_note(load_robot("panda"), load_robot("panda").q_ready, "grasp") == ""
