"""Compile learns what physics needs (strep.plan.physics_needs): a press depth for a
compliant wipe, a grasp the jaws fit around and the hand can hold, compliance for a
hinge; each refused or warned about on a bad plan, and a wipe without the press loses
contact in the simulation."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from strep.plan import physics_needs as pn


def _box_cloud(size: tuple[float, float, float], n: int = 4000) -> np.ndarray:
    """Points on the surface of an axis-aligned box resting on z = 0, centred at x = y = 0."""
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.5, 0.5, (n, 3)) * size
    face = rng.integers(0, 3, n)
    p[np.arange(n), face] = np.sign(p[np.arange(n), face]) * np.asarray(size)[face] / 2
    p[:, 2] += size[2] / 2
    return p


def _top_grasp(z: float) -> np.ndarray:
    """TCP pointing down (z = -world z) at height z, jaws along world y."""
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, 1.0, -1.0])
    T[2, 3] = z
    return T


def _still(z: float) -> np.ndarray:
    return np.tile([0.0, 0.0, z], (50, 1))


def test_grasp_of_a_box_the_jaws_fit_holds() -> None:
    cloud = _box_cloud((0.06, 0.05, 0.1))
    out = pn.grasp_needs(cloud, 0.0, _top_grasp(0.09), _still(0.09), 0.01, label="box")
    assert out.infeasible is None and not out.warnings, out.warnings
    assert out.values["width_m"] == pytest.approx(0.05, abs=0.003)
    lo, hi = out.values["mass_range_kg"]
    assert lo < 0.3 * 0.06 * 0.05 * 0.1 * 1000 + 1e-9 < hi  # 0.3 L of something


def test_too_wide_an_object_is_refused() -> None:
    cloud = _box_cloud((0.06, 0.09, 0.1))  # 90 mm across the jaws
    out = pn.grasp_needs(cloud, 0.0, _top_grasp(0.09), _still(0.09), 0.01, label="box")
    assert out.infeasible is not None and "90 mm wide" in out.infeasible


def test_a_tight_fit_is_warned_about() -> None:
    cloud = _box_cloud((0.06, 0.077, 0.1))
    out = pn.grasp_needs(cloud, 0.0, _top_grasp(0.09), _still(0.09), 0.01, label="box")
    assert out.infeasible is None
    assert any("clear the box" in w for w in out.warnings), out.warnings


def test_an_object_too_heavy_for_the_hand_is_refused_and_a_heavy_one_warned() -> None:
    heavy = _box_cloud((1.0, 0.06, 1.0), n=20000)  # 60 L: >= 18 kg
    out = pn.grasp_needs(heavy, 0.0, _top_grasp(0.99), _still(0.99), 0.01, label="crate")
    assert out.infeasible is not None and "squeeze" in out.infeasible
    medium = _box_cloud((0.35, 0.06, 0.35), n=20000)  # 7.4 L: 2.2 .. 8.8 kg
    out = pn.grasp_needs(medium, 0.0, _top_grasp(0.34), _still(0.34), 0.01, label="crate")
    assert out.infeasible is None
    assert any("may slip" in w for w in out.warnings), out.warnings


def test_acceleration_raises_the_needed_squeeze() -> None:
    cloud = _box_cloud((0.06, 0.05, 0.1))
    t = np.arange(100) * 0.01
    shaking = np.c_[0.05 * np.sin(2 * np.pi * 3 * t), 0 * t, 0.09 + 0 * t]  # ~18 m/s^2
    still = pn.grasp_needs(cloud, 0.0, _top_grasp(0.09), _still(0.09), 0.01)
    shaken = pn.grasp_needs(cloud, 0.0, _top_grasp(0.09), shaking, 0.01)
    assert shaken.values["acceleration_p99_mps2"] > 15.0
    assert shaken.values["grip_force_needed_n"][1] > 2.5 * still.values["grip_force_needed_n"][1]


def test_jaws_closing_beside_the_object_are_warned_about() -> None:
    cloud = _box_cloud((0.06, 0.05, 0.1))
    T = _top_grasp(0.09)
    T[0, 3] = 0.08  # 8 cm beside it
    out = pn.grasp_needs(cloud, 0.0, T, _still(0.09), 0.01, label="box")
    assert any("close on nothing" in w for w in out.warnings), out.warnings


def test_pads_below_the_visible_top_assume_the_object_reaches_the_table() -> None:
    """A sponge seen from above only: its top is 15 mm above the pads; the jaws must
    still clear its width and nothing is reported as missing."""
    rng = np.random.default_rng(2)
    top = np.c_[rng.uniform(-0.03, 0.03, 800), rng.uniform(-0.047, 0.047, 800), np.full(800, 0.035)]
    T = _top_grasp(0.02)
    T[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # jaws along x
    out = pn.grasp_needs(top, 0.0, T, _still(0.02), 0.01, label="sponge")
    assert out.values["width_m"] == pytest.approx(0.06, abs=0.003)
    assert out.values["points_between_jaws"] == 0 and not out.warnings, out.warnings


def test_a_fixture_part_is_not_weighed() -> None:
    door = _box_cloud((0.4, 0.02, 0.3), n=20000)  # a 24 L 'door' the hinge carries
    T = _top_grasp(0.29)
    out = pn.grasp_needs(door, 0.0, T, _still(0.29), 0.01, label="door", carried=False)
    assert out.infeasible is None and not out.warnings and out.values["carried"] is False
    assert pn.is_articulated("microwave door", "axis")
    assert pn.is_articulated("drawer", "full_6D_pose")
    assert not pn.is_articulated("apple", "point")


def test_press_depth_for_a_sponge_is_decided_and_checked() -> None:
    out = pn.press_depth("yellow sponge", "plane", None)
    d = out.values["depth_m"]
    k_lo, _ = pn.FOAM_STIFFNESS_RANGE
    assert d == pytest.approx(pn.WIPE_FORCE_MIN_N / k_lo + 2 * pn.CONTACT_HEIGHT_SIGMA_M)
    assert out.values["force_range_n"][0] == pytest.approx(pn.WIPE_FORCE_MIN_N)
    assert out.infeasible is None and not out.warnings
    through = pn.press_depth("sponge", "plane", 0.015)
    assert through.infeasible is not None and "12 mm of foam" in through.infeasible
    shallow = pn.press_depth("sponge", "plane", 0.001)
    assert any("may lose contact" in w for w in shallow.warnings), shallow.warnings
    rigid = pn.press_depth("wooden block", "plane", None)
    assert rigid.values["depth_m"] == 0.0 and "rigid" in rigid.warnings[0]
    assert pn.press_depth("apple", "point", None).values["applies"] is False


def test_compliance_for_a_hinge_residual() -> None:
    out = pn.compliance_needs(0.01, "axis")
    assert out.values["stiffness_max_n_per_m"] == pytest.approx(3000.0)
    assert out.warnings and "must yield" in out.warnings[0]
    assert not pn.compliance_needs(0.002, "axis").warnings
    assert pn.compliance_needs(0.05, "point").values == {"applies": False}


# --------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def wipe_case(
    world_case_cached: Callable[..., Path], tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, Path, Path]:
    """(case, skill, a fresh deployment scene) of the wiping task, variant 0."""
    from strep.stages.acquire import acquire

    case = world_case_cached("table_wiping")
    root = tmp_path_factory.mktemp("wipe")
    acquire(case / "source", root / "skill", name="table_wiping")
    shutil.copytree(case / "deploy", root / "deploy")
    return case, root / "skill", root / "deploy"


def test_compiled_wipe_presses_with_a_scrubbing_force_without_the_press_too_light(
    wipe_case: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    import json

    from strep.sim.run import load_plan, run_sim
    from strep.stages.compile import compile_skill
    from strep.world import load_truth

    case, skill, scene = wipe_case
    truth = load_truth(case)
    compile_skill(skill, scene, tmp_path / "pressed", settings={"plots": False})
    rec = json.loads((tmp_path / "pressed" / "plan.json").read_text())
    press = rec["physics"]["press"]
    assert press["compliant"] and press["decided"] and press["depth_m"] > 0.003
    pressed = run_sim(load_plan(tmp_path / "pressed"), truth)
    assert pressed.physical.metrics["wipe_contact_fraction"] > 0.5, pressed.physical.reasons
    assert pressed.physical.metrics["wipe_force_median_n"] >= 5.0
    assert pressed.physical.success, pressed.physical.reasons

    compile_skill(skill, scene, tmp_path / "touch", settings={"plots": False, "press_depth_m": 0})
    touching = run_sim(load_plan(tmp_path / "touch"), truth)
    assert touching.kinematic.success  # kinematically the demonstrated height is contact
    assert not touching.physical.success
    assert any(
        r.startswith(("lost contact", "too light a wipe")) for r in touching.physical.reasons
    ), touching.physical.reasons


def test_press_through_the_foam_is_infeasible_exit_1(
    wipe_case: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    from strep.stages.compile import CompileInfeasible, compile_skill

    _, skill, scene = wipe_case
    with pytest.raises(CompileInfeasible, match="12 mm of foam"):
        compile_skill(skill, scene, tmp_path / "out", settings={"press_depth_m": 0.015})


def _cylinder_cloud(radius: float, height: float, n: int = 6000) -> np.ndarray:
    """Points on an upright cylinder's side and top, axis along world z at x = y = 0."""
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, height, n)
    side = np.c_[radius * np.cos(a), radius * np.sin(a), z]
    r = radius * np.sqrt(rng.uniform(0, 1, n // 3))
    b = rng.uniform(0, 2 * np.pi, n // 3)
    top = np.c_[r * np.cos(b), r * np.sin(b), np.full(n // 3, height)]
    return np.concatenate([side, top])


def test_a_round_cap_gripped_off_its_axis_is_refused_centred_it_holds() -> None:
    """The simulation's slipping bottle: jaws 23 mm off an 18 mm cap's axis pinch a chord
    whose normals lean outside the friction cone (tests/sim/test_physics_outcomes.py)."""
    cap = _cylinder_cloud(0.018, 0.03)
    T = _top_grasp(0.02)  # jaws along world y, pads along world x
    centred = pn.grasp_needs(cap, 0.0, T, _still(0.02), 0.01, label="bottle")
    assert centred.infeasible is None and centred.values["contact_tilt_tan"] == 0.0
    T_off = T.copy()
    T_off[0, 3] = 0.023
    off = pn.grasp_needs(cap, 0.0, T_off, _still(0.02), 0.01, label="bottle")
    assert off.infeasible is not None and "friction cone" in off.infeasible
    T_near = T.copy()
    T_near[0, 3] = 0.019
    near = pn.grasp_needs(cap, 0.0, T_near, _still(0.02), 0.01, label="bottle")
    assert near.values["contact_tilt_tan"] > 0.5
    box = _box_cloud((0.06, 0.05, 0.1))
    T_box = _top_grasp(0.09)
    T_box[0, 3] = 0.02  # off-centre on a flat face: no lean
    assert pn.grasp_needs(box, 0.0, T_box, _still(0.09), 0.01).values["contact_tilt_tan"] == 0.0


def test_a_sparse_cloud_of_a_centred_handle_grasp_shows_no_lean() -> None:
    """The grounded cloud is a 2000-point sample of the whole object: a door keeps ~1 point
    per 2 mm bin on its handle. The max of one or two points with 2 mm of depth noise is no
    profile; it made 'leans' of 60-70 deg and refused centred grasps (generalization trial
    #4, docs/benchmark.md). A dense off-axis cap is still refused (the test above)."""
    rng = np.random.default_rng(0)
    z_app, y_jaw = np.array([-1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    R = np.column_stack([np.cross(y_jaw, z_app), y_jaw, z_app])  # TCP x along the handle
    tilts = []
    for _ in range(50):
        # the visible half of a vertical 11 mm bar, 17 cm long, centred on the TCP
        a, h = rng.uniform(-np.pi / 2, np.pi / 2, 80), rng.uniform(-0.085, 0.085, 80)
        pts = np.c_[0.011 * np.cos(a), 0.011 * np.sin(a), h]
        pts[:, 0] += rng.normal(0.0, 0.002, len(pts))  # depth noise along the view
        tilts.append(pn.contact_tilt(pts @ R))
    assert max(tilts) <= pn.FRICTION_RANGE[1], max(tilts)
