"""Finite-difference checks of every optimizer term's Jacobian, and of the kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from strep.optimize.collision import load_sphere_model
from strep.optimize.kinematics import compute_kinematics
from strep.optimize.linear_terms import difference_operators, linear_costs, smoothness_matrix
from strep.optimize.robot import Q_READY, load_panda, tcp_pose
from strep.optimize.terms import (
    AxisAlignment,
    GraspPose,
    OrientationTracking,
    PositionTracking,
    SelfCollision,
    TableClearance,
    _rowwise_point_jacobian,
)
from strep.vocab import Relation

H = 1e-6


@pytest.fixture(scope="module")
def panda():
    return load_panda()


@pytest.fixture(scope="module")
def Q():
    rng = np.random.default_rng(3)
    return Q_READY[None] + rng.normal(0.0, 0.25, (4, 7))


def _T_tcp_obj() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    T[:3, 3] = [0.01, -0.02, 0.05]
    return T


def check_fd(panda, term, Q, *, atol=1e-5):
    kin = compute_kinematics(panda, Q)
    res = term.evaluate(kin)
    assert res.J is not None and res.r.shape[0] > 0, "term produced no rows to check"
    for row_knot in np.unique(res.knots):
        rows = np.nonzero(res.knots == row_knot)[0]
        for j in range(7):
            Qp, Qm = Q.copy(), Q.copy()
            Qp[row_knot, j] += H
            Qm[row_knot, j] -= H
            rp = term.evaluate(compute_kinematics(panda, Qp), jacobian=False)
            rm = term.evaluate(compute_kinematics(panda, Qm), jacobian=False)
            assert rp.r.shape == res.r.shape and np.array_equal(rp.knots, res.knots)
            fd = (rp.r[rows] - rm.r[rows]) / (2 * H)
            np.testing.assert_allclose(res.J[rows, :, j], fd, atol=atol, rtol=1e-4)
    return res


def test_point_jacobian_matches_pinocchio_frame_jacobian(panda, Q) -> None:
    import pinocchio as pin

    kin = compute_kinematics(panda, Q)
    p = kin.T_world_tcp[:, None, :3, 3]
    J = kin.point_jacobian(p, 7)[:, 0]
    d = panda.new_data()
    for t in range(Q.shape[0]):
        Jf = pin.computeFrameJacobian(
            panda.model, d, Q[t], panda.tcp_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        np.testing.assert_allclose(J[t], Jf[:3], atol=1e-10)
        np.testing.assert_allclose(kin.T_world_tcp[t], tcp_pose(panda, Q[t]), atol=1e-12)


def test_position_tracking_jacobian(panda, Q) -> None:
    knots = np.arange(4)
    term = PositionTracking(
        knots=knots, p_ref=np.full((4, 3), 0.3), weight=np.ones(4), T_tcp_obj=_T_tcp_obj()
    )
    check_fd(panda, term, Q)


@pytest.mark.parametrize("relation", list(Relation))
def test_axis_alignment_jacobian(panda, Q, relation) -> None:
    term = AxisAlignment(
        knots=np.array([1, 3]),
        axis_obj=np.array([0.0, 0.6, 0.8]),
        axis_world=np.array([0.0, 0.0, 1.0]),
        relation=relation,
        weight=np.ones(2),
        T_tcp_obj=_T_tcp_obj(),
    )
    res = check_fd(panda, term, Q)
    assert res.r.shape[1] == (1 if relation == Relation.perpendicular else 3)


def test_orientation_tracking_jacobian(panda, Q) -> None:
    from scipy.spatial.transform import Rotation

    R_ref = Rotation.from_rotvec(np.random.default_rng(0).normal(size=(4, 3))).as_matrix()
    term = OrientationTracking(
        knots=np.arange(4), R_ref=R_ref, weight=np.ones(4), T_tcp_obj=_T_tcp_obj()
    )
    check_fd(panda, term, Q)


@pytest.mark.parametrize("kind", ["cost", "constraint"])
def test_grasp_pose_jacobian(panda, Q, kind) -> None:
    T_g = tcp_pose(panda, Q[0] + 0.2)
    check_fd(panda, GraspPose(T_world_tcp_grasp=T_g, weight=1.0, kind=kind), Q)


def test_self_collision_jacobian(panda, Q) -> None:
    # a large safety distance makes many pairs active (away from the hinge kink)
    term = SelfCollision(spheres=load_sphere_model(panda), weight=1.0, d_safe=0.5, tol=0.0)
    res = check_fd(panda, term, Q)
    assert res.r.shape[0] > 10


@pytest.mark.parametrize("d_safe", [0.005, 0.02, 0.1])
def test_self_collision_rows_from_the_link_balls_equal_the_dense_pass(panda, d_safe) -> None:
    """``evaluate`` computes only the sphere pairs whose links' balls are within d_safe:
    the same rows, in the same order, values and Jacobians, bit for bit, as taking the
    active pairs of every pair's distance (:meth:`SelfCollision.distances`)."""
    rng = np.random.default_rng(4)
    Q = Q_READY[None] + rng.normal(0.0, 0.9, (60, 7))
    kin = compute_kinematics(panda, Q)
    term = SelfCollision(spheres=load_sphere_model(panda), weight=1.0, d_safe=d_safe, tol=0.0)
    res = term.evaluate(kin)
    d, c = term.distances(kin)
    t, p = np.nonzero(d < d_safe)
    assert t.size > 3  # the test has active pairs
    a, b = term.spheres.pairs[p, 0], term.spheres.pairs[p, 1]
    n = c[t, a] - c[t, b]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    Ja = _rowwise_point_jacobian(kin, t, c[t, a], term.spheres.joint[a])
    Jb = _rowwise_point_jacobian(kin, t, c[t, b], term.spheres.joint[b])
    assert np.array_equal(res.knots, t)
    assert np.array_equal(res.r[:, 0], d_safe - d[t, p])
    assert res.J is not None and np.array_equal(res.J, -(n[:, None, :] @ (Ja - Jb)))
    open_pairs = term.spheres.link_balls.open_pairs(kin.oMi, d_safe)
    assert not open_pairs.all()  # pairs were left out


def test_table_clearance_jacobian(panda, Q) -> None:
    pts = np.array([[0.02, 0.0, -0.05], [-0.03, 0.01, -0.04], [0.0, 0.0, 0.06]])
    term = TableClearance(
        spheres=load_sphere_model(panda),
        table_z=0.75,  # above the arm: every non-base sphere and object point is "below"
        margin=0.01,
        points_obj=pts,
        obj_bound=np.full(4, 0.75),
        T_tcp_obj=_T_tcp_obj(),
        weight=1.0,
        tol=0.0,
    )
    res = check_fd(panda, term, Q)
    assert res.r.shape[0] > 20


def test_linear_terms_match_their_matrix() -> None:
    rng = np.random.default_rng(5)
    dt = rng.uniform(0.02, 0.05, 9)
    Q = rng.normal(size=(10, 7))
    S = smoothness_matrix(dt, w_velocity=0.3, w_acceleration=0.07)
    c = linear_costs(Q, dt, w_velocity=0.3, w_acceleration=0.07)
    assert np.trace(Q.T @ (S @ Q)) == pytest.approx(c["smoothness"] + c["acceleration"])
    V, A = difference_operators(dt)
    # a quadratic (constant acceleration) trajectory has A q = 2 a exactly
    t = np.concatenate([[0.0], np.cumsum(dt)])
    np.testing.assert_allclose(A @ (1.5 * t**2), 3.0, rtol=1e-9)
    np.testing.assert_allclose(V @ t, 1.0, rtol=1e-9)


def test_self_collision_violation_names_the_link_pair(panda) -> None:
    """Arm folded back onto its base: the report names the SRDF-enabled pairs that overlap;
    the ready pose is collision-free and disabled (adjacent) pairs are never checked."""
    model = load_sphere_model(panda)
    term = SelfCollision(spheres=model, weight=1.0, d_safe=0.01, tol=0.005)
    folded = np.array([[-0.88, 1.19, -0.17, -2.74, -2.7, 1.97, -1.46]])
    msgs = term.violations(compute_kinematics(panda, folded))
    assert any(m.startswith("self_collision: panda_link0/panda_link6 overlap") for m in msgs)
    assert term.violations(compute_kinematics(panda, Q_READY[None])) == []
    pairs = {model.link_pair_name(i) for i in range(model.pairs.shape[0])}
    assert "panda_link0/panda_link1" not in pairs and "panda_link6/panda_link7" not in pairs
    assert "panda_link1/panda_link5" in pairs


def test_kinematics_backends_agree(panda) -> None:
    rng = np.random.default_rng(11)
    Q = rng.uniform(panda.q_lower, panda.q_upper, (25, 7))
    a = compute_kinematics(panda, Q)
    b = compute_kinematics(panda, Q, backend="pinocchio")
    np.testing.assert_allclose(a.oMi, b.oMi, atol=1e-12)
    np.testing.assert_allclose(a.J, b.J, atol=1e-12)
    np.testing.assert_allclose(a.T_world_tcp, b.T_world_tcp, atol=1e-12)


def check_fd_banded(panda, term, Q, *, atol=1e-6):
    """FD check of a banded residual: every row against every joint of its width knots."""
    kin = compute_kinematics(panda, Q)
    res = term.evaluate(kin)
    assert res.J is not None and res.r.shape[0] > 0, "term produced no rows to check"
    nj = Q.shape[1]
    for k in range(Q.shape[0]):
        for j in range(nj):
            Qp, Qm = Q.copy(), Q.copy()
            Qp[k, j] += H
            Qm[k, j] -= H
            rp = term.evaluate(compute_kinematics(panda, Qp), jacobian=False)
            rm = term.evaluate(compute_kinematics(panda, Qm), jacobian=False)
            fd = (rp.r - rm.r) / (2 * H)
            offset = k - res.knots  # column block of knot k in each row (outside: 0)
            inside = (offset >= 0) & (offset < res.width)
            J = np.zeros_like(fd)
            rows = np.nonzero(inside)[0]
            J[rows] = res.J[rows, :, offset[rows] * nj + j]
            np.testing.assert_allclose(J, fd, atol=atol)
    return res


@pytest.mark.parametrize("name", ["smoothness", "acceleration", "jerk"])
def test_finite_difference_terms_are_banded_and_exact(panda, name) -> None:
    from strep.optimize.linear_terms import (
        FiniteDifferenceCost,
        acceleration_rows,
        jerk_rows,
        velocity_rows,
    )

    rng = np.random.default_rng(7)
    dt = rng.uniform(0.02, 0.05, 7)
    Q = Q_READY[None] + rng.normal(0.0, 0.2, (8, 7))
    coef = {"smoothness": velocity_rows, "acceleration": acceleration_rows, "jerk": jerk_rows}[
        name
    ](dt)
    term = FiniteDifferenceCost(name, coef, np.ones(coef.shape[0]))
    res = check_fd_banded(panda, term, Q)
    assert res.width == {"smoothness": 2, "acceleration": 3, "jerk": 4}[name]
    # on uniform knots the rows are exact for a cubic in time: qd, qdd, qddd of 0.5 t^3
    h = 0.04
    t = h * np.arange(8)
    uniform = FiniteDifferenceCost(
        name,
        {"smoothness": velocity_rows, "acceleration": acceleration_rows, "jerk": jerk_rows}[name](
            np.full(7, h)
        ),
        np.ones(8 - res.width + 1),
    )
    P = np.repeat((0.5 * t**3)[:, None], 7, axis=1)
    r = uniform.evaluate(compute_kinematics(panda, Q_READY[None] + P)).r
    w = res.width
    want = {
        "smoothness": 0.5 * (t[1:] ** 3 - t[:-1] ** 3) / h,
        "acceleration": 3.0 * t[1:-1],
        "jerk": np.full(8 - w + 1, 3.0),
    }[name]
    np.testing.assert_allclose(r, np.repeat(want[:, None], 7, axis=1), rtol=1e-9, atol=1e-9)
    cost = FiniteDifferenceCost("v", velocity_rows(dt), 0.3 * dt)
    sm = smoothness_matrix(dt, w_velocity=0.3, w_acceleration=0.0)
    assert cost.evaluate(compute_kinematics(panda, Q)).cost() == pytest.approx(
        float(np.trace(Q.T @ (sm @ Q))), rel=1e-12
    )


def test_joint_centring_is_a_hinge_near_each_limit(panda) -> None:
    from strep.optimize.linear_terms import JointCentring

    term = JointCentring(panda.q_lower, panda.q_upper, margin=0.2, weight=1.0)
    Q = np.repeat(0.5 * (panda.q_lower + panda.q_upper)[None], 4, axis=0)
    Q[1, 6] = panda.q_upper[6] - 0.05  # 0.15 rad inside the margin, upper side
    Q[2, 0] = panda.q_lower[0] + 0.15  # 0.05 rad inside, lower side
    Q[3, 3] = panda.q_upper[3] - 0.3  # beyond the margin: no row
    res = check_fd(panda, term, Q)
    np.testing.assert_array_equal(res.knots, [1, 2])
    np.testing.assert_allclose(res.r[:, 0], [0.15, 0.05], atol=1e-12)
    assert res.cost() == pytest.approx(0.15**2 + 0.05**2)
