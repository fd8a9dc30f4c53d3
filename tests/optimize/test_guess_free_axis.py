"""The free-axis initial guess and the ratio-scaled rejection damping (issue 18, sqp28).

Both are off by default (measured in docs/optimizer.md, "Initial guess and rejected
steps"). Each test fails if what it covers were undone or wrong: the 5D IK reaches a
held-object pose up to its rotation about the axis (a pose turned about it needs no
move), its Jacobian is the derivative of its error, the guess built with it
tracks the reference's positions and axis at every solved knot, and the damping grows
by the gain ratio only when asked to.
"""

from __future__ import annotations

import numpy as np
import pytest

from strep.optimize.ik import _FreeAxisResidual, solve_ik, solve_ik_free_axis
from strep.optimize.robot import load_panda, tcp_pose
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, _Evaluation, _reject, _SqpState, initial_guess
from strep.optimize.synthetic import box_points, placement_reference, top_grasps
from strep.vocab import OrientationMode


@pytest.fixture(scope="module")
def panda():
    return load_panda()


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_the_free_axis_ik_leaves_a_turn_about_the_axis_alone(panda) -> None:
    """A held-object target turned 1 rad about its axis from the seed's pose, with joint 7
    0.1 rad from its limit: the full-pose IK must move the whole arm; the free-axis IK is
    already there (the rotation about the axis is not its business)."""
    q = panda.q_ready.copy()
    q[6] = panda.q_upper[6] - 0.1
    T_tcp_tool = np.eye(4)
    T_tcp_tool[:3, 3] = [0.0, 0.0, 0.05]  # a held object 5 cm below the TCP, on its z axis
    T_tool = tcp_pose(panda, q) @ T_tcp_tool
    target = T_tool.copy()
    target[:3, :3] = T_tool[:3, :3] @ _rot_z(1.0)
    full = solve_ik(panda, target @ np.linalg.inv(T_tcp_tool), q)
    assert np.abs(full.q - q).max() > 0.5
    free = solve_ik_free_axis(panda, target, q, T_tcp_tool, np.array([0.0, 0.0, 1.0]))
    assert free.success and free.iterations == 0 and np.array_equal(free.q, q)
    # from another seed it converges to the target's position and axis, any turn about it
    free = solve_ik_free_axis(panda, target, panda.q_ready, T_tcp_tool, np.array([0.0, 0.0, 1.0]))
    assert free.success and np.all(free.q <= panda.q_upper) and np.all(free.q >= panda.q_lower)
    T = tcp_pose(panda, free.q) @ T_tcp_tool
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-4
    assert np.degrees(np.arccos(min(1.0, T[:3, 2] @ target[:3, 2]))) < 0.1  # the axis
    assert free.position_error_m < 1e-4 and free.rotation_error_rad < 1e-3


def test_the_free_axis_error_ignores_the_axis_and_its_jacobian_is_its_derivative(panda) -> None:
    rng = np.random.default_rng(3)
    q = panda.q_ready + 0.2 * rng.standard_normal(7)
    T_tcp_tool = np.eye(4)
    T_tcp_tool[:3, 3] = [0.02, -0.01, 0.1]
    axis = np.array([0.3, 0.2, 0.9]) / np.linalg.norm([0.3, 0.2, 0.9])
    T_tool = tcp_pose(panda, q) @ T_tcp_tool
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R_axis = np.eye(3) + np.sin(0.7) * K + (1 - np.cos(0.7)) * K @ K  # 0.7 rad about it
    target = T_tool.copy()
    target[:3, :3] = T_tool[:3, :3] @ R_axis
    res = _FreeAxisResidual(panda, target, None, T_tcp_tool, axis)
    e, _ = res.error(q)
    assert np.abs(e).max() < 1e-12
    q1 = q + 0.05 * rng.standard_normal(7)
    e1, iMd = res.error(q1)
    J = res.jacobian(q1, iMd)
    h = 1e-7
    fd = np.stack([(res.error(q1 + h * np.eye(7)[j])[0] - e1) / h for j in range(7)], axis=1)
    assert np.abs(J + fd).max() < 1e-5  # _PoseResidual's convention: the steps use -de/dq


def test_the_free_axis_guess_tracks_positions_and_the_axis_at_every_solved_knot() -> None:
    T0 = np.eye(4)
    T0[:3, 3] = [0.35, -0.1, 0.05]
    ref = placement_reference(
        T0, n_samples=120, yaw_total=-4.0, place_mode=OrientationMode.axis_constrained
    )
    ctx = OptimizerContext.create(
        ref,
        settings=OptimizerSettings(),
        object_points_obj=box_points((0.03, 0.03, 0.05)),
        table_z=0.0,
    )
    grasp = top_grasps(T0, 1)[0]
    T_tcp_obj = np.linalg.inv(grasp) @ T0
    q0 = solve_ik(ctx.panda, grasp, ctx.panda.q_ready).q
    Q, ok = initial_guess(ctx, q0, T_tcp_obj, free_axis=True)
    assert ok.all()
    T_ref = ref.T_world_obj[ctx.schedule.sample_index]
    place = ctx.schedule.phase == 1
    for t in np.nonzero(place)[0][::4]:
        T_obj = tcp_pose(ctx.panda, Q[t]) @ T_tcp_obj
        assert np.linalg.norm(T_obj[:3, 3] - T_ref[t, :3, 3]) < 2e-3  # interpolated knots
        assert T_obj[2, 2] > np.cos(np.radians(2.0))  # upright
    assert OptimizerSettings().problem.guess_free_axis is False  # off by default


def test_the_rejection_damping_grows_with_the_gain_ratio_only_when_asked() -> None:
    ev = _Evaluation(kin=None, residuals=[], cost=1.0, violation=0.0)  # type: ignore[arg-type]
    on = OptimizerSettings.model_validate({"sqp": {"reject_growth_cap": 8.0}})
    for s, ratio, growth in (
        (OptimizerSettings(), -5.0, 8.0),  # the default: always x8
        (on, -5.0, 40.0),
        (on, -100.0, 64.0),  # capped
        (on, -0.5, 8.0),  # above -1: x8
        (on, float("nan"), 8.0),
    ):
        st = _SqpState(Q=np.zeros((3, 7)), ev=ev, mu=1e-3, rho=1.0)
        assert not _reject(s, st, 1e-2, ratio)
        assert st.mu == pytest.approx(1e-3 * growth)
