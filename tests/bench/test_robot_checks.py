"""The robot checks, the same for every method, each seen failing: a joint beyond its
limit, a joint too fast, a link through the table, a link through a fixture (the drawer
cabinet), the held object through a static body (the plate)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from strep.bench.robot_checks import check_robot, joint_margin_metrics, joint_margins
from strep.bench.scene_collisions import check_scene_collisions, static_parts
from strep.optimize.ik import solve_ik_multistart
from strep.optimize.robot import Q_READY, load_panda
from strep.world import WorldTruth, load_truth

DOWN = np.diag([1.0, -1.0, -1.0])  # TCP z pointing down, world frame


def _still(q: np.ndarray, n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    return np.arange(n) * 0.01, np.repeat(np.asarray(q, float)[None], n, axis=0)


def _reach(T: np.ndarray) -> np.ndarray:
    res = solve_ik_multistart(load_panda(), T)
    assert res.success
    return res.q


def test_ready_pose_passes() -> None:
    t, q = _still(Q_READY)
    assert check_robot(t, q).ok


def test_joint_beyond_its_limit_fails() -> None:
    panda = load_panda()
    q0 = Q_READY.copy()
    q0[6] = panda.q_upper[6] + 0.05
    t, q = _still(q0)
    res = check_robot(t, q)
    assert not res.ok and "joint 7 position" in res.violations[0]


def test_joint_too_fast_fails() -> None:
    t, q = _still(Q_READY)
    q[10:, 0] += 0.1  # 0.1 rad in 10 ms = 10 rad/s
    res = check_robot(t, q)
    assert not res.ok and any("velocity" in v for v in res.violations)


def test_link_through_the_table_fails() -> None:
    T = np.eye(4)
    T[:3, :3] = DOWN
    T[:3, 3] = [0.5, 0.0, -0.03]
    t, q = _still(_reach(T))
    res = check_robot(t, q)
    assert not res.ok and "through the table" in res.violations[-1]


def test_joint_margins() -> None:
    panda = load_panda()
    q = np.repeat(Q_READY[None], 3, axis=0)
    q[1, 6] = panda.q_upper[6] - 0.01
    m = joint_margin_metrics(q, 1, 2)
    assert m["joint7_margin_at_grasp_rad"] == pytest.approx(0.01)
    assert m["min_joint_margin_held_joint"] == 7
    assert np.all(joint_margins(Q_READY) > 0)


@pytest.fixture(scope="module")
def drawer(world_case_cached: Callable[..., Path]) -> WorldTruth:
    return load_truth(world_case_cached("drawer_matching"))


@pytest.fixture(scope="module")
def apple(world_case_cached: Callable[..., Path]) -> WorldTruth:
    return load_truth(world_case_cached("apple_placement"))


def test_static_parts_leave_out_the_manipulated_body_and_the_table_top(
    drawer: WorldTruth,
) -> None:
    names = [n for n, _, _ in static_parts(drawer)]
    assert "cabinet/carcass" in names and "lower_drawer/front" in names
    assert not any(n.startswith(("upper_drawer/", "table/top", "hand/")) for n in names)


def test_a_plan_through_the_cabinet_fails(drawer: WorldTruth) -> None:
    """The hand reaches 3 cm down into the cabinet's top: a link inside a fixture."""
    from strep.geometry.target import pose_to_matrix

    carcass = drawer.bodies["cabinet"].parts[0]
    T_part = drawer.pose("cabinet", "deploy") @ pose_to_matrix(carcass.pose)
    top = T_part[:3, 3] + np.array([0.0, 0.0, carcass.size[2] / 2])
    T = np.eye(4)
    T[:3, :3] = DOWN
    T[:3, 3] = top - [0.0, 0.0, 0.03]
    q_in = _reach(T)
    t, q = _still(q_in)
    obj = np.repeat(drawer.object_frame("deploy")[None], len(t), axis=0)
    res = check_scene_collisions(drawer, t, q, obj, 0, len(t) - 1)
    assert not res.ok and "cabinet/carcass" in res.violations[0]
    assert res.max_penetration_m > 0.02
    # the same hand 10 cm above the cabinet is clear
    T[2, 3] = top[2] + 0.10
    t, q = _still(_reach(T))
    assert check_scene_collisions(drawer, t, q, obj, 0, len(t) - 1).ok


def test_held_object_through_the_plate_fails(apple: WorldTruth) -> None:
    """The robot far away, the apple carried 3 cm down into the plate."""
    s = apple.deploy.success
    center = np.asarray(s.get("plate_center") or s["target_center"], float)
    T_obj = apple.object_frame("deploy").copy()
    T_obj[:3, 3] = center
    t, q = _still(Q_READY)
    obj = np.repeat(T_obj[None], len(t), axis=0)
    res = check_scene_collisions(apple, t, q, obj, 0, len(t) - 1)
    assert not res.ok and "held apple / plate" in res.violations[0]
    lifted = obj.copy()
    lifted[:, 2, 3] += 0.15
    assert check_scene_collisions(apple, t, q, lifted, 0, len(t) - 1).ok


def test_a_finger_turned_into_the_grasped_drawers_front_fails(drawer: WorldTruth) -> None:
    """Holding the upper drawer's handle is clear; the same grasp turned 45 deg about the
    handle puts a finger into the drawer's own front beside it: a collision."""
    from scipy.spatial.transform import Rotation

    from strep.geometry.target import pose_to_matrix
    from strep.world.tasks.articulated import DrawerMatching
    from strep.world.tasks.base import T_tcp

    name = drawer.deploy.manipulated
    T_body = drawer.pose(name, "deploy")
    hx = next(p for p in drawer.bodies[name].parts if p.name == "handle")
    handle = pose_to_matrix(hx.pose)[:3, 3]
    T_grasp = T_tcp(handle, [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert DrawerMatching.name == drawer.task
    obj = np.repeat(drawer.object_frame("deploy")[None], 20, axis=0)
    t, q = _still(_reach(T_body @ T_grasp))
    own = f"{name}/front"
    # (the hand also reaches into the pulled-out lower drawer here: another body)
    assert not any(own in v for v in check_scene_collisions(drawer, t, q, obj, 0, 19).violations)
    T_handle = np.eye(4)
    T_handle[:3, 3] = handle
    hits = {}
    for deg in (40.0, -40.0):  # whichever way the arm can turn it
        turn = np.eye(4)
        turn[:3, :3] = Rotation.from_rotvec([0.0, np.deg2rad(deg), 0.0]).as_matrix()
        T_turned = T_body @ T_handle @ turn @ np.linalg.inv(T_handle) @ T_grasp
        ik = solve_ik_multistart(load_panda(), T_turned)
        if ik.success:
            t, q = _still(ik.q)
            hits[deg] = check_scene_collisions(drawer, t, q, obj, 0, len(t) - 1).violations
    assert hits, "the turned grasp is out of reach both ways"
    for violations in hits.values():
        assert any(own in v and "beside the grasped part" in v for v in violations), hits


def test_the_fingers_are_checked_at_the_opening_the_plan_commands(drawer: WorldTruth) -> None:
    """Turned 25 deg about the handle, the fingers fully open (80 mm, the default) are in
    the drawer's own front; opened to 40 mm (a plan's ``gripper`` command) they are not."""
    from scipy.spatial.transform import Rotation

    from strep.geometry.target import pose_to_matrix
    from strep.world.tasks.base import T_tcp

    name = drawer.deploy.manipulated
    T_body = drawer.pose(name, "deploy")
    hx = next(p for p in drawer.bodies[name].parts if p.name == "handle")
    handle = pose_to_matrix(hx.pose)[:3, 3]
    T_grasp = T_tcp(handle, [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    obj = np.repeat(drawer.object_frame("deploy")[None], 20, axis=0)
    own = f"{name}/front"
    seen = {}
    for deg in (25.0, -25.0):
        turn = np.eye(4)
        turn[:3, :3] = Rotation.from_euler("x", deg, degrees=True).as_matrix()
        ik = solve_ik_multistart(load_panda(), T_body @ T_grasp @ turn)
        if not ik.success:
            continue
        t, q = _still(ik.q)
        wide = check_scene_collisions(drawer, t, q, obj, 0, 19)
        narrow = check_scene_collisions(drawer, t, q, obj, 0, 19, open_m=0.04)
        seen[deg] = (
            any(own in v for v in wide.violations),
            any(own in v for v in narrow.violations),
        )
    assert seen, "the turned grasp is out of reach both ways"
    assert all(w and not n for w, n in seen.values()), seen
