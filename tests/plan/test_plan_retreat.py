"""The retreat after release: straight lines first, a joint-space retreat when none fits.

The release configuration below has joint 7 at 0.7 mrad from its lower limit (found by a
random search over configurations pointing down above the table): no straight TCP line,
neither along -z nor straight up, is reachable from it, even 2 cm long.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_motion import synthetic_motion

from strep.optimize.robot import load_panda, tcp_pose
from strep.plan.assemble import (
    PlanSettings,
    RetreatInfeasible,
    TaskMotion,
    assemble_plan,
    joint_space_retreat,
    retreat_clears,
)
from strep.transfer.reference import ObjectReference, PhaseSpec
from strep.vocab import MotionSource, OrientationMode

Q_WRIST_AT_LIMIT = np.array([-0.7689, 1.4482, 1.8985, -0.5045, -2.2782, 1.0789, -2.8966])


def _motion_to(q_release: np.ndarray) -> tuple[TaskMotion, ObjectReference, np.ndarray]:
    panda = load_panda()
    q_grasp = synthetic_motion()[0].q[0]
    n = 20
    q = q_grasp + np.linspace(0.0, 1.0, n)[:, None] * (q_release - q_grasp)
    T_tcp_obj = np.eye(4)
    T_tcp_obj[2, 3] = 0.03
    T_obj = np.stack([tcp_pose(panda, qq) @ T_tcp_obj for qq in q])
    ref = ObjectReference(
        T_world_obj=T_obj,
        phase=np.zeros(n, dtype=int),
        phases=(PhaseSpec("carry", MotionSource.retain_video, OrientationMode.free),),
        fps=10.0,
    )
    motion = TaskMotion(
        q=q, knot_time_s=np.arange(n) / 10.0, knot_sample_index=np.arange(n), T_tcp_obj=T_tcp_obj
    )
    return motion, ref, T_obj[0]


def test_without_the_fallback_a_wrist_at_its_limit_is_a_retreat_failure() -> None:
    motion, ref, T0 = _motion_to(Q_WRIST_AT_LIMIT)
    with pytest.raises(RetreatInfeasible, match="retreat: no straight TCP line"):
        assemble_plan(
            load_panda(), motion, ref, T0, settings=PlanSettings(retreat_fallback_joint_space=False)
        )


def test_joint_space_retreat_rises_inside_the_cone_and_keeps_the_task() -> None:
    panda = load_panda()
    motion, ref, T0 = _motion_to(Q_WRIST_AT_LIMIT)
    plan = assemble_plan(panda, motion, ref, T0)
    line = plan.lines["retreat"]
    assert line["direction"].startswith("joint_space")
    assert line["fallback"] and line["not_reachable"]
    assert plan.limits.within
    retreat = next(s for s in plan.segments if s["name"] == "retreat")
    a = round(float(retreat["start_s"]) * plan.rate_hz)
    b = a + int(retreat["samples"])
    tcp = plan.tcp[a : b + 1]
    assert retreat_clears(tcp)
    assert tcp[-1, 2, 3] - tcp[0, 2, 3] == pytest.approx(0.10, abs=1e-3)
    # the task motion itself is untouched: the release is the last knot
    np.testing.assert_allclose(plan.q[plan.release_index], Q_WRIST_AT_LIMIT, atol=1e-9)


def test_retreat_clears_rejects_a_sideways_or_sagging_path() -> None:
    T = np.repeat(np.eye(4)[None], 11, axis=0)
    s = np.linspace(0.0, 1.0, 11)
    T[:, 2, 3] = 0.1 * s
    assert retreat_clears(T)
    sideways = T.copy()
    sideways[:, 0, 3] = 0.2 * s  # 63 deg from vertical
    assert not retreat_clears(sideways)
    sag = T.copy()
    sag[3, 2, 3] -= 0.02  # below the sample before it
    assert not retreat_clears(sag)


def test_joint_space_retreat_refuses_when_nothing_rises() -> None:
    panda = load_panda()
    with pytest.raises(RetreatInfeasible, match="joint-space retreat"):
        joint_space_retreat(panda, Q_WRIST_AT_LIMIT, 2.0)  # 2 m up is out of reach


#: The SO-101 releasing the tapped bar 7.5 cm above the table (bar_tapping in its own
#: world, ``strep world bar_tapping --robot so101``): wrist_flex at its limit, so no
#: target with the full TCP pose fixed (raised, turned and tilted as for the Panda) has
#: an IK solution on five joints.
Q_SO101_BAR_RELEASE = np.array([-0.04071, 0.31241, -0.41304, 1.65803, 0.07774])


def test_a_five_joint_arm_retreats_by_position_with_the_least_tilt() -> None:
    from strep.optimize.robot import load_robot

    so101 = load_robot("so101")
    W, how = joint_space_retreat(so101, Q_SO101_BAR_RELEASE, 0.10)
    assert how.startswith("joint_space, position only"), how
    d = so101.new_data()
    T0, T1 = tcp_pose(so101, W[0], d), tcp_pose(so101, W[-1], d)
    assert np.allclose(T1[:3, 3] - T0[:3, 3], [0.0, 0.0, 0.10], atol=2e-4)
    s = np.linspace(0.0, 1.0, 21)[:, None]
    path = W[0] + (10 * s**3 - 15 * s**4 + 6 * s**5) * (W[-1] - W[0])
    assert retreat_clears(np.stack([tcp_pose(so101, q, d) for q in path]))
    tilt = np.degrees(np.arccos(np.clip(T0[:3, 2] @ T1[:3, 2], -1.0, 1.0)))
    assert 10.0 < tilt < 45.0  # 27.5 deg: the least this arm's wrist allows here
    assert f"tilted {tilt:.0f} deg" in how
