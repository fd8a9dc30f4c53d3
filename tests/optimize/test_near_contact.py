"""Near-contact rows of the hinge terms (``terms.<hinge>.near_m``): the rows within a
buffer of their bounds that are not active keep their gap and Jacobian with weight 0,
and ``build_qp`` turns them into linear inequalities ``gap + J dq <= near_step_m``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from strep.grounding.occupancy import distance_field
from strep.optimize.collision import load_sphere_model
from strep.optimize.kinematics import compute_kinematics
from strep.optimize.protocol import ConstraintRows, Residual
from strep.optimize.qp import UNUSED_SLOT, QpPattern, build_qp, near_contact_rows, solve_qp
from strep.optimize.robot import Q_READY, load_panda
from strep.optimize.settings import OptimizerSettings
from strep.optimize.synthetic import placement_reference
from strep.optimize.terms import NearRows, SelfCollision, TableClearance, near_rows

from .test_optimize_terms_fd import check_fd
from .test_scene_collision import _term


@pytest.fixture(scope="module")
def panda():
    return load_panda()


def _split(res: Residual, near: NearRows) -> tuple[np.ndarray, np.ndarray]:
    """The residual's active rows (weight > 0) and near rows (weight 0), checking what
    each kind carries."""
    assert res.upper is not None and res.kind == "cost" and res.hinge
    act = res.weight[:, 0] > 0
    assert np.all(res.r[act, 0] > 0) and np.all(np.isinf(res.upper[act, 0]))
    nr = ~act
    assert np.all(res.r[nr, 0] <= 0) and np.all(res.r[nr, 0] > -near.within)
    assert np.all(res.upper[nr, 0] == near.step)
    return act, nr


def _same_active_rows(off: Residual, on: Residual, act: np.ndarray) -> None:
    """The active rows with near rows on are the rows with them off, bit for bit, and
    the cost is the same."""
    assert off.upper is None
    assert np.array_equal(on.knots[act], off.knots)
    assert np.array_equal(on.r[act], off.r) and np.array_equal(on.weight[act], off.weight)
    assert on.J is not None and off.J is not None and np.array_equal(on.J[act], off.J)
    assert on.cost() == pytest.approx(off.cost(), rel=1e-12, abs=0.0)


def test_self_collision_near_rows(panda) -> None:
    rng = np.random.default_rng(4)
    Q = Q_READY[None] + rng.normal(0.0, 0.9, (40, 7))
    kin = compute_kinematics(panda, Q)
    near = NearRows(within=0.05, step=0.001, slots=4)
    off = SelfCollision(spheres=load_sphere_model(panda), weight=1.0, d_safe=0.01, tol=0.0)
    on = dataclasses.replace(off, near=near)
    res = on.evaluate(kin)
    act, nr = _split(res, near)
    assert act.sum() > 3 and nr.sum() > act.sum()  # the test has both kinds
    _same_active_rows(off.evaluate(kin), res, act)
    # the near rows are exactly the pairs within d_safe + within, not closer than d_safe
    d, _ = off.distances(kin)
    t, p = np.nonzero((d < 0.06) & (d >= 0.01))
    assert np.array_equal(np.sort(res.r[nr, 0]), np.sort(0.01 - d[t, p]))


def test_near_rows_jacobian(panda) -> None:
    """Finite differences of every row, near rows included (their gap is smooth)."""
    rng = np.random.default_rng(3)
    Q = Q_READY[None] + rng.normal(0.0, 0.25, (4, 7))
    term = SelfCollision(
        spheres=load_sphere_model(panda),
        weight=1.0,
        d_safe=0.3,
        tol=0.0,
        near=NearRows(within=0.2, step=0.0, slots=4),
    )
    res = check_fd(panda, term, Q)
    assert (res.weight[:, 0] == 0).sum() > 5


def test_table_near_rows(panda) -> None:
    rng = np.random.default_rng(7)
    Q = Q_READY[None] + rng.normal(0.0, 0.3, (6, 7))
    kin = compute_kinematics(panda, Q)
    z = float(np.median(kin.T_world_tcp[:, 2, 3]))
    pts = np.array([[0.02, 0.0, -0.05], [-0.03, 0.01, -0.04], [0.0, 0.0, 0.06]])
    off = TableClearance(
        spheres=load_sphere_model(panda),
        table_z=z,
        margin=0.01,
        points_obj=pts,
        obj_bound=np.full(6, z),
        T_tcp_obj=np.eye(4),
        weight=1.0,
        tol=0.0,
    )
    near = NearRows(within=0.15, step=0.0, slots=4)
    res = dataclasses.replace(off, near=near).evaluate(kin)
    act, nr = _split(res, near)
    assert act.sum() > 3 and nr.sum() > 3
    _same_active_rows(off.evaluate(kin), res, act)
    check_fd(panda, dataclasses.replace(off, near=near), Q)


def test_scene_near_rows(panda) -> None:
    rng = np.random.default_rng(5)
    Q = Q_READY[None] + rng.normal(0.0, 0.2, (4, 7))
    kin = compute_kinematics(panda, Q)
    T0 = kin.T_world_tcp[0]
    c = np.asarray(kin.T_world_tcp[:, :3, 3])
    occ = distance_field(
        np.concatenate([c + rng.normal(0, 0.05, c.shape) for _ in range(20)]), voxel_m=0.01
    )
    ref = placement_reference(T0, n_samples=20)
    off = _term(panda, occ, T0, T0, ref, scene_object_margin_m=0.02)
    on = _term(
        panda, occ, T0, T0, ref, scene_object_margin_m=0.02, terms={"scene": {"near_m": 0.03}}
    )
    assert on.near == NearRows(0.03, 0.002, 4) and off.near is None
    res = on.evaluate(kin)
    act, nr = _split(res, on.near)
    assert act.sum() > 3 and nr.sum() > 3
    _same_active_rows(off.evaluate(kin), res, act)


def test_near_rows_off_by_default() -> None:
    s = OptimizerSettings()
    for sec in (s.terms.scene, s.terms.table, s.terms.self_collision):
        assert sec.near_m == 0 and near_rows(sec) is None


def _hinge(knots, r, J, upper) -> Residual:
    r = np.asarray(r, float)[:, None]
    w = np.where(r > 0, 1.0, 0.0)
    return Residual("table", "cost", np.asarray(knots), r, np.asarray(J, float)[:, None], w,
                    upper=np.asarray(upper, float)[:, None], hinge=True)  # fmt: skip


def test_slots_take_the_closest_rows_per_knot() -> None:
    blk = ConstraintRows("table:near", (0, 1, 2), 2)
    e = np.eye(7)
    res = _hinge(
        [1, 1, 1, 2, 0],
        [-0.03, -0.01, 0.02, -0.02, -0.04],
        [e[0], e[1], e[2], e[3], e[4]],
        [0.0, 0.0, np.inf, 0.001, 0.0],
    )
    J, u = near_contact_rows([res], blk, 3, 7)
    # knot 0: one near row; knot 1: the two near rows, closest first (the active row
    # is a cost row, not a slot); knot 2: one
    np.testing.assert_array_equal(J[0, 0], e[4])
    np.testing.assert_array_equal(J[1, 0], e[1])
    np.testing.assert_array_equal(J[1, 1], e[0])
    np.testing.assert_array_equal(J[2, 0], e[3])
    assert not J[0, 1].any() and not J[2, 1].any()
    np.testing.assert_allclose(u, [0.04, UNUSED_SLOT, 0.01, 0.03, 0.021, UNUSED_SLOT])
    # no residual of that term: every slot unused
    J0, u0 = near_contact_rows([], blk, 3, 7)
    assert not J0.any() and np.all(u0 == UNUSED_SLOT)


def test_a_near_row_stops_the_qp_step_at_its_bound() -> None:
    """A cost pulls joint 0 of knot 1 by +0.1 rad; a near row 0.02 from its bound along
    that joint holds the step to 0.02 (+ step 0.005); without the slot the step is 0.1."""
    T, nj = 3, 7
    pull = Residual(
        "E_pos",
        "cost",
        np.array([1]),
        np.array([[-0.1]]),
        np.eye(nj)[None, :1],
        np.array([[1.0]]),
    )
    near = _hinge([1], [-0.02], [np.eye(nj)[0]], [0.005])
    kw = dict(
        Q=np.zeros((T, nj)),
        q_lower=np.full(nj, -3.0),
        q_upper=np.full(nj, 3.0),
        dq_velocity_max=np.full((T - 1, nj), 1.0),
        damping=1e-6,
        max_step=1.0,
    )
    free = solve_qp(build_qp(QpPattern(T, ()), [pull, near], **kw))
    blk = ConstraintRows("table:near", tuple(range(T)), 2)
    held = solve_qp(build_qp(QpPattern(T, (blk,)), [pull, near], **kw))
    assert free.solved and held.solved
    assert free.x[nj] == pytest.approx(0.1, abs=1e-4)
    assert held.x[nj] == pytest.approx(0.025, abs=1e-4)
