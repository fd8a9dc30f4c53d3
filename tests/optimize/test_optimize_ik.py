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


def _solve_ik_reference(robot, T, q_init, max_iters, tol_pos=1e-4, tol_rot=1e-3):
    """The solve loop as first written: ``np.linalg.solve`` per system, ``np.clip``."""
    from strep.optimize import ik

    w_rot = 1.0
    if robot.description is not None:
        tol_rot = max(tol_rot, robot.description.ik_rotation_tolerance_rad)
        w_rot = robot.description.ik_rotation_weight
    res = ik._PoseResidual(robot, T, None, w_rot)
    lo, hi = robot.q_lower, robot.q_upper
    q = np.clip(np.asarray(q_init, dtype=float).copy(), lo, hi)
    err, iMd = res.error(q)
    enorm = float(np.sqrt(err @ err))
    it = 0
    for it in range(1, max_iters + 1):
        dp, dr = res.pose_err(err)
        if dp < tol_pos and dr < tol_rot:
            it -= 1
            break
        J = res.jacobian(q, iMd)
        dq = ik._bounded_step_reference(J, err, q, lo, hi, 1e-6 + 1e-2 * enorm**2, 0.5)
        alpha, step = 1.0, None
        for _ in range(6):
            q_new = np.clip(q + alpha * dq, lo, hi)
            err_new, iMd_new = res.error(q_new)
            en = float(np.sqrt(err_new @ err_new))
            if en < enorm:
                step = (q_new, err_new, iMd_new, en)
                break
            alpha *= 0.5
        if step is None:
            err, iMd = res.error(q)
            break
        q, err, iMd, enorm = step
    dp, dr = res.pose_err(err)
    return q, bool(dp < tol_pos and dr < tol_rot), dp, dr, it


@pytest.mark.parametrize("robot_name", ["panda", "so101", "ur5"])
def test_solve_ik_equals_the_reference_loop_bit_for_bit(robot_name) -> None:
    """Reachable, unreachable and joint-limit-bound targets, seeds at and off the bounds."""
    from strep.optimize.robot import load_robot

    robot = load_robot(robot_name)
    rng = np.random.default_rng(7)
    lo, hi = robot.q_lower, robot.q_upper
    blocked_steps = 0
    for k in range(40):
        T = tcp_pose(robot, rng.uniform(lo, hi))
        if k % 4 == 1:
            T[:3, 3] *= 3.0  # out of reach: long solves, failed line searches
        q0 = rng.uniform(lo, hi)
        if k % 2 == 0:  # some joints start at a bound (the active set)
            at = rng.random(lo.size) < 0.4
            q0[at] = np.where(rng.random(lo.size) < 0.5, lo, hi)[at]
        blocked_steps += int(np.any((q0 <= lo + 1e-9) | (q0 >= hi - 1e-9)))
        got = solve_ik(robot, T, q0, max_iters=60)
        q, success, dp, dr, it = _solve_ik_reference(robot, T, q0, 60)
        assert got.q.tobytes() == q.tobytes()
        assert (got.success, got.position_error_m, got.rotation_error_rad, got.iterations) == (
            success,
            dp,
            dr,
            it,
        )
    assert blocked_steps >= 15


def test_bounded_step_equals_the_reference_and_falls_back_on_a_singular_system(panda) -> None:
    from strep.optimize import ik

    rng = np.random.default_rng(3)
    lo, hi = panda.q_lower, panda.q_upper
    box = ik._Box(lo, hi)
    for _ in range(300):
        J = rng.normal(size=(6, 7))
        err = rng.normal(size=6)
        q = rng.uniform(lo, hi)
        at = rng.random(7) < 0.5
        q[at] = np.where(rng.random(7) < 0.5, lo, hi)[at]
        mu = float(10.0 ** rng.uniform(-6, 0))
        got = ik._bounded_step(J, err, q, box, mu, 0.5)
        want = ik._bounded_step_reference(J, err, q, lo, hi, mu, 0.5)
        assert got.tobytes() == want.tobytes()
        x = q + rng.normal(size=7)
        assert box.clip(x).tobytes() == np.clip(x, lo, hi).tobytes()
    # J J^T zero, no damping: singular, LinAlgError as before
    with pytest.raises(np.linalg.LinAlgError), np.errstate(invalid="ignore"):
        ik._bounded_step(np.zeros((6, 7)), np.ones(6), Q_READY, box, 0.0, 0.5)


def test_a_solve_continued_past_its_cap_equals_the_longer_solve_bit_for_bit(panda) -> None:
    """``continue_ik`` from a solve capped at 60 steps against the 200-step solve from the
    same seed: reachable, out-of-reach (capped and stalled) and bound-started solves."""
    from strep.optimize.ik import continue_ik

    rng = np.random.default_rng(5)
    lo, hi = panda.q_lower, panda.q_upper
    ends = set()
    for k in range(40):
        T = tcp_pose(panda, rng.uniform(lo, hi))
        if k % 3 == 1:
            T[:3, 3] *= 1.6  # out of reach
        q0 = rng.uniform(lo, hi) if k % 2 else np.clip(Q_READY, lo, hi)
        short = solve_ik(panda, T, q0, max_iters=60)
        want = solve_ik(panda, T, q0, max_iters=200)
        got = continue_ik(panda, T, short, max_iters=200)
        assert got.q.tobytes() == want.q.tobytes()
        assert (
            got.success,
            got.position_error_m,
            got.rotation_error_rad,
            got.iterations,
            got.stalled,
        ) == (
            want.success,
            want.position_error_m,
            want.rotation_error_rad,
            want.iterations,
            want.stalled,
        )
        ends.add("converged" if short.success else "stalled" if short.stalled else "capped")
    assert ends == {"converged", "stalled", "capped"}
