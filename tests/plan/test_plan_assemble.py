"""The complete plan: segments, labels, events, limits and object tracking."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_motion import synthetic_motion

from strep.optimize.robot import Q_READY, load_panda, tcp_pose
from strep.plan.assemble import (
    PHASE_APPROACH,
    PHASE_RELEASE,
    ApproachInfeasible,
    PlanSettings,
    TaskMotion,
    assemble_plan,
)

PANDA = load_panda()


@pytest.fixture(scope="module")
def slow_case():
    motion, reference, T0 = synthetic_motion()
    return motion, reference, T0, assemble_plan(PANDA, motion, reference, T0)


def test_plan_starts_and_ends_at_ready_and_passes_the_knots(slow_case) -> None:
    motion, _, _, plan = slow_case
    assert np.allclose(plan.q[0], Q_READY) and np.allclose(plan.q[-1], Q_READY)
    assert np.allclose(plan.q[plan.grasp_index], motion.q[0])
    assert np.allclose(plan.q[plan.release_index], motion.q[-1])
    assert np.allclose(plan.grasp, tcp_pose(PANDA, motion.q[0]))
    assert np.allclose(np.diff(plan.t), 1.0 / plan.rate_hz)
    assert np.allclose(plan.qd[[0, -1]], 0.0)


def test_labels_gripper_and_events(slow_case) -> None:
    _, reference, _, plan = slow_case
    g, r = plan.grasp_index, plan.release_index
    assert np.all(plan.phase[:g] == PHASE_APPROACH)
    assert np.all(plan.phase[r:] == PHASE_RELEASE)
    task = plan.phase[g:r]
    assert set(np.unique(task[task >= 0])) == {0, 1}
    assert np.all(np.diff(task[task >= 0]) >= 0)  # phases in order
    assert np.all(plan.gripper[:g] == 0.08) and np.all(plan.gripper[g:r] == 0.0)
    assert np.all(plan.gripper[r:] == 0.08)
    names = [e.name for e in plan.events]
    assert names == [
        "start",
        "pregrasp_reached",
        "grasp",
        "task_start",
        "phase:lift",
        "phase:carry",
        "release",
        "retreat_start",
        "retreat_end",
        "end",
    ]
    by = {e.name: e for e in plan.events}
    assert by["grasp"].index == g and by["release"].index == r
    assert np.isclose(by["release"].time_s, plan.t[r])
    # the slow demonstration keeps its duration (rounded up to one control period)
    task_seg = next(s for s in plan.segments if s["name"] == "task")
    assert abs(float(task_seg["duration_s"]) - reference.duration) <= 0.01 + 1e-9


def test_within_limits_and_derivatives_consistent(slow_case) -> None:
    *_, plan = slow_case
    assert plan.limits.within
    assert plan.limits.velocity <= 0.9 + 1e-6 and plan.limits.acceleration <= 0.9 + 1e-6
    dt = 1.0 / plan.rate_hz
    # the reported velocities are the derivative of the positions
    fd = (plan.q[2:] - plan.q[:-2]) / (2 * dt)
    assert np.max(np.abs(fd - plan.qd[1:-1])) < 0.05
    fd_v = np.abs(np.diff(plan.q, axis=0)) / dt
    assert np.max(fd_v / PANDA.v_max) <= 1.0


def test_object_follows_reference_while_grasped_and_rests_otherwise(slow_case) -> None:
    _, _, T0, plan = slow_case
    g, r = plan.grasp_index, plan.release_index
    err = np.linalg.norm(plan.object_achieved[:, :3, 3] - plan.object_reference[:, :3, 3], axis=1)
    assert err[g:r].max() < 1e-3
    assert np.allclose(plan.object_achieved[:g], T0)
    assert np.allclose(plan.object_achieved[r:], plan.object_achieved[r])
    # approach is a straight line along the grasp's TCP z
    assert plan.lines["approach"]["max_deviation_m"] < 1e-3
    approach = plan.tcp[next(e.index for e in plan.events if e.name == "pregrasp_reached")]
    d = plan.grasp[:3, 3] - approach[:3, 3]
    assert np.isclose(np.linalg.norm(d), 0.10, atol=1e-3)
    assert np.allclose(d / np.linalg.norm(d), plan.grasp[:3, 2], atol=1e-3)


def test_fast_demonstration_is_slowed_into_the_limits() -> None:
    motion, reference, T0 = synthetic_motion()
    fast = TaskMotion(
        q=motion.q,
        knot_time_s=motion.knot_time_s / 8.0,  # eight times faster than possible
        knot_sample_index=motion.knot_sample_index,
        T_tcp_obj=motion.T_tcp_obj,
    )
    plan = assemble_plan(PANDA, fast, reference, T0, settings=PlanSettings(rate_hz=250.0))
    assert plan.limits.within
    assert plan.retiming.duration_s > 2.0 * plan.retiming.demonstrated_duration_s
    g, r = plan.grasp_index, plan.release_index
    err = np.linalg.norm(plan.object_achieved[:, :3, 3] - plan.object_reference[:, :3, 3], axis=1)
    assert err[g:r].max() < 1e-3  # the reference is carried onto the slower clock


def test_unreachable_approach_is_reported() -> None:
    motion, reference, T0 = synthetic_motion()
    with pytest.raises(ApproachInfeasible, match="approach"):
        assemble_plan(
            PANDA,
            motion,
            reference,
            T0,
            settings=PlanSettings(pregrasp_offset_m=1.5, line_fallback_fractions=[1.0]),
        )


def test_a_shorter_approach_is_used_when_the_full_one_is_out_of_reach() -> None:
    motion, reference, T0 = synthetic_motion()
    plan = assemble_plan(PANDA, motion, reference, T0, settings=PlanSettings(pregrasp_offset_m=1.5))
    line = plan.lines["approach"]
    assert line["fallback"] is True and line["not_reachable"]
    assert line["direction"] == "tcp_-z"
    assert 0.1 < line["length_m"] < 1.5 and line["max_deviation_m"] < 1e-3
    assert plan.limits.within


def test_deterministic(slow_case) -> None:
    motion, reference, T0, plan = slow_case
    again = assemble_plan(PANDA, motion, reference, T0)
    assert np.array_equal(plan.q, again.q) and np.array_equal(plan.tcp, again.tcp)


def test_reference_is_interpolated_smoothly_between_video_frames() -> None:
    from strep.plan.assemble import sample_poses

    # a fast wipe: 0.1 m amplitude, 2 Hz, filmed at 30 fps
    fps, n = 30.0, 61
    t = np.arange(n) / fps
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, 0, 3] = 0.1 * np.sin(2 * np.pi * 2.0 * t)
    x = np.linspace(0.0, n - 1, 1201)
    got = sample_poses(T, x)
    truth = 0.1 * np.sin(2 * np.pi * 2.0 * x / fps)
    assert np.max(np.abs(got[:, 0, 3] - truth)) < 5e-4  # linear chords are off by 2.2 mm
    assert np.allclose(sample_poses(T, np.arange(n, dtype=float)), T)  # exact at frames
    assert np.allclose(got[:, :3, :3], np.eye(3))
