"""Tests of the damped-least-squares IK (strep.optimize.ik)."""

from __future__ import annotations

import numpy as np
import pytest

from strep.optimize.ik import pose_errors, solve_ik, solve_ik_multistart
from strep.optimize.robot import Q_READY, load_panda, tcp_pose


@pytest.fixture(scope="module")
def panda():
    return load_panda()


def test_ik_reaches_poses_of_random_configurations(panda) -> None:
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(20):
        q_true = rng.uniform(panda.q_lower, panda.q_upper)
        T = tcp_pose(panda, q_true)
        res = solve_ik_multistart(panda, T)
        assert np.all(res.q >= panda.q_lower) and np.all(res.q <= panda.q_upper)
        if res.success:
            dp, dr = pose_errors(tcp_pose(panda, res.q), T)
            assert dp < 1e-4 and dr < 1e-3
            assert res.position_error_m == pytest.approx(dp)
            hits += 1
    assert hits >= 18


def test_ik_local_solve_is_fast_and_accurate(panda) -> None:
    T = tcp_pose(panda, Q_READY + 0.2)
    res = solve_ik(panda, T, Q_READY)
    assert res.success and res.iterations < 20
    assert res.position_error_m < 1e-4 and res.rotation_error_rad < 1e-3


def test_ik_unreachable_target_reports_failure_without_nan(panda) -> None:
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]
    res = solve_ik(panda, T, Q_READY)
    assert not res.success
    assert np.all(np.isfinite(res.q))
    assert res.position_error_m > 1.0


def test_ik_respects_joint_limits_when_target_needs_beyond(panda) -> None:
    # A wrist rotation 0.6 rad beyond joint 7's upper bound: IK must stay inside.
    q = Q_READY.copy()
    q[6] = panda.q_upper[6] + 0.6
    import pinocchio as pin

    d = panda.model.createData()
    pin.framesForwardKinematics(panda.model, d, q)
    T = np.array(d.oMf[panda.tcp_frame_id].homogeneous)
    res = solve_ik(panda, T, Q_READY)
    assert np.all(res.q <= panda.q_upper + 1e-12) and np.all(res.q >= panda.q_lower - 1e-12)


def test_ik_rejects_malformed_target(panda) -> None:
    with pytest.raises(ValueError, match="T_world_tcp"):
        solve_ik(panda, np.full((4, 4), np.nan), Q_READY)
