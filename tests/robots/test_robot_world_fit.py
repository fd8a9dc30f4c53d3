"""``strep world --robot``: free objects sized to the arm's jaws (the UR5) and the reach
check of the task's TCP poses through the arm's IK (the xArm7's microwave layout moved in)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.errors import StrepInputError
from strep.optimize.robot import load_robot
from strep.world.case import ALL_TASKS, WorldNoise, _fit_reach, check_args, toward_camera
from strep.world.jaws import object_scale, scale_body, with_object_scale
from strep.world.reach import GRASP_TILT_DEG, first_unreachable, flange_point, grasp_margin_poses
from strep.world.render import default_camera


def _fit(task: str, robot: str, variant: int = 1) -> tuple[object, dict]:
    spec = with_object_scale(check_args(task, variant, 0, None), object_scale(robot))
    axes: dict = {}
    out = _fit_reach(spec, ALL_TASKS.index(task), variant, 0, 0, None, WorldNoise(), robot, axes)
    return out, axes


@given(
    k=st.floats(0.2, 1.0),
    rest=st.floats(0.0, 0.05),
    p=st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3),
)
@settings(max_examples=30, deadline=None)
def test_scaling_about_the_contact_point_keeps_it_and_shrinks_offsets(
    k: float, rest: float, p: list[float]
) -> None:
    from strep.world.bodies import Body, Part, make_T
    from strep.world.texture import Texture

    c = np.array([0.0, 0.0, -rest])
    tex = Texture((0.5, 0.5, 0.5), (0.6, 0.6, 0.6), seed=1)
    body = Body("b", "b", (Part("box", "box", (0.04, 0.06, 0.02), tex, make_T(tuple(p))),))
    part = scale_body(body, k, c).parts[0]
    np.testing.assert_allclose(part.size, np.array([0.04, 0.06, 0.02]) * k)
    np.testing.assert_allclose(part.T_body_part[:3, 3] - c, k * (np.array(p) - c), atol=1e-12)


def test_ur5_objects_fit_its_jaws_and_fixtures_keep_their_size() -> None:
    jaw = load_robot("ur5").gripper_max_opening
    k = object_scale("ur5")
    assert k == pytest.approx(jaw / 0.08) and object_scale("xarm7") == 1.0
    for task in ("apple_placement", "bottle_placement", "bar_tapping", "table_wiping"):
        base, spec = (
            check_args(task, 1, 0, None),
            with_object_scale(check_args(task, 1, 0, None), k),
        )
        lay0, lay = base.layout(1, deploy=True), spec.layout(1, deploy=True)
        g0 = base.grasps(lay0, toward_camera(default_camera(), lay0))[0]
        g = spec.grasps(lay, toward_camera(default_camera(), lay))[0]
        assert g.width == pytest.approx(k * g0.width) and g.width < jaw  # the good grasp fits
        # the layout (body frames) is unchanged; the object's bottom stays on the table
        np.testing.assert_allclose(lay.poses[lay.manipulated], lay0.poses[lay0.manipulated])
        tv = np.concatenate([v for v, _ in lay.body(lay.manipulated).meshes])
        tv0 = np.concatenate([v for v, _ in lay0.body(lay0.manipulated).meshes])
        z0 = -spec.rest_height  # type: ignore[attr-defined]
        assert tv[:, 2].min() == pytest.approx(tv0[:, 2].min(), abs=1e-3)
        assert tv0[:, 2].min() == pytest.approx(z0, abs=1e-3)
    wipe = with_object_scale(check_args("table_wiping", 1, 0, None), k).layout(1, deploy=True)
    assert wipe.success["sponge_footprint"] == pytest.approx([0.095 * k, 0.062 * k])
    drawer = check_args("drawer_matching", 1, 0, None)
    assert with_object_scale(drawer, k) is drawer  # a fixture's handle: not scaled


def test_flange_is_the_gripper_length_behind_the_tcp() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.1, 0.3]
    np.testing.assert_allclose(flange_point(load_robot("xarm7"), T), [0.5, 0.1, 0.3 - 0.172])
    poses = grasp_margin_poses(T)
    tilts = [np.degrees(np.arccos(np.clip(P[2, 2], -1, 1))) for P in poses]
    assert len(poses) == 5 and tilts[0] == 0 and tilts[1:] == pytest.approx([GRASP_TILT_DEG] * 4)


def test_out_of_reach_pose_is_named_with_its_flange() -> None:
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # pointing down
    T[:3, 3] = [0.95, 0.0, 0.1]
    why = first_unreachable(load_robot("xarm7"), T[None])
    assert why is not None and "the grasp" in why and "flange at" in why and "0.95 m out" in why


def test_xarm7_microwave_layout_is_moved_in_and_the_panda_one_is_not() -> None:
    _, axes = _fit("microwave_opening", "panda")
    assert "reach_shift_m" not in axes
    spec, axes = _fit("microwave_opening", "xarm7")
    shift = np.array(axes["reach_shift_m"])
    assert 0.0 < np.linalg.norm(shift) <= 0.12 + 1e-9
    base = check_args("microwave_opening", 1, 0, None)
    moved = np.array(spec.configs[1][:2]) - np.array(base.configs[1][:2])  # type: ignore[attr-defined]
    np.testing.assert_allclose(moved, shift, atol=1e-4)
    assert spec.configs[0] == base.configs[0]  # type: ignore[attr-defined]  # the source stays


def test_unreachable_everywhere_is_exit_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import strep.world.reach as reach
    from strep.robots.description import load_description

    monkeypatch.setattr(reach, "MAX_SHIFT_M", 0.0)  # the layout as it is (one IK search)

    text = Path(load_description.__code__.co_filename).with_name("xarm7.yaml").read_text()
    short = tmp_path / "short.yaml"  # the xArm7 with a 0.5 m gripper: nothing is in reach
    short.write_text(text.replace("name: xarm7", "name: short").replace("0.172]", "0.5]"))
    with pytest.raises(StrepInputError, match=r"out of the arm's reach.*flange at"):
        _fit("microwave_opening", str(short))


def test_so101_fit_hulls_leave_the_jaw_gap_free_and_cover_the_mesh() -> None:
    import dataclasses

    from strep.optimize import gripper_fit as gf

    r = load_robot("so101")
    # the gripped part's place: between the jaws, 8-28 mm behind the TCP (the TCP sits at
    # gripper_frame_link's height, the jaw meshes reach 6.3 mm past it)
    between = np.array(
        [
            [x, y, z]
            for x in (-0.01, 0, 0.01)
            for y in np.linspace(-0.012, 0.015, 10)
            for z in (-0.028, -0.008)
        ]
    )

    def depth(robot: object) -> float:
        h = gf.gripper_hulls(robot)  # type: ignore[arg-type]
        return max(
            float(gf.inside_depth(A, b, between).max())
            for A, b, link in zip(h.A, h.b, h.link, strict=True)
            if link == "gripper_link"
        )

    one = r.description.gripper.model_copy(update={"fit_slabs": {}})
    single = dataclasses.replace(r, description=r.description.model_copy(update={"gripper": one}))
    assert depth(single) > 0.005  # one convex hull of the L-shaped link fills the jaw gap
    assert depth(r) == 0.0  # the shipped description's slabs do not
    h = gf.gripper_hulls(r)
    rng = np.random.default_rng(0)
    for k, surf in enumerate(h.surface):  # surface samples lie in some hull of their link
        pts = surf[rng.choice(len(surf), size=min(200, len(surf)), replace=False)]
        inside = np.zeros(len(pts), bool)
        for A, b, link in zip(h.A, h.b, h.link, strict=True):
            if link == h.link[k]:
                inside |= (b[None, :] - pts @ A.T).min(axis=1) >= -1e-9
        assert inside.all()
