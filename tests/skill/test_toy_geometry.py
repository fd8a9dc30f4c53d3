"""The worked example of docs/skill-format.md "Adding a target geometry": a sixth geometry
in this one file.

``heading`` is a target position with a horizontal heading (e.g. "park the toy car at the
mark, facing the arrow"): Gamma_g = (p_g, h_g), file keys ``point`` and ``direction``
(a pair no bundled geometry uses), VLM cue ``axis`` (origin pixel = the position, along
pixels = the heading). Its transfer rule turns the source motion about the world z axis
by the change of heading: R_g^{s->d} = R_z(theta), theta the signed angle from h^s to
h^d about z, P_g^s = I.

The geometry registers itself; the tests then use only the public pipeline functions
(schema, loader and rules, prompts, grounding, adapt's deployment grounding, transfer and
the phase spec, overlay, plan physics). Each hook counts its calls: a dispatch point that
branched on geometry names instead of asking the registry would never reach the toy,
fail on the unknown name, or leave a hook uncalled.
"""

from __future__ import annotations

import collections
import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.geometry.se3 import make_pose, rotation_about, signed_angle
from strep.geometry.target import Target
from strep.scene import Camera, Scene
from strep.skill import geometries
from strep.skill.geometries import GeometryType, TransferInputs
from strep.skill.issues import SkillValidationError
from strep.skill.models import AxisCue, TargetCue, TargetGeometry

Z = np.array([0.0, 0.0, 1.0])
CALLS: collections.Counter[str] = collections.Counter()


def _horizontal(v: np.ndarray) -> np.ndarray:
    h = np.asarray(v, dtype=float) - Z * float(np.asarray(v, dtype=float) @ Z)
    return h / np.linalg.norm(h)


class Heading(GeometryType):
    """A target position and a horizontal heading."""

    name = "heading"
    meaning = "a target position and a horizontal heading the object must face"
    cue_prompt = (
        "`axis: {along: [[u, v], ...], origin: [u, v]}`, the origin at the target position "
        "and at least 2 pixels along the heading (first to last)"
    )
    fields: ClassVar[dict[str, str]] = {"point": "point", "direction": "direction"}
    cues = ("axis",)
    directional = True

    def ground(self, scene: Scene, cue: TargetCue, *, segmenter: Any) -> Target:
        from strep.grounding.lift import lift_pixel, lift_pixels

        CALLS["ground"] += 1
        assert cue.axis is not None
        along = lift_pixels(scene, cue.axis.along, cue="target.axis.along", label=cue.label)
        point = lift_pixel(scene, cue.axis.origin, cue="target.axis.origin")
        return Target(self.name, point=point, direction=_horizontal(along[-1] - along[0]))

    def ground_deployment(self, *args: Any, **kwargs: Any) -> Target:
        CALLS["ground_deployment"] += 1
        return super().ground_deployment(*args, **kwargs)

    def direction(self, target: Target) -> np.ndarray | None:
        CALLS["direction"] += 1
        return super().direction(target)

    def transfer(
        self, T_src: np.ndarray, src: Target, dep: Target, inputs: TransferInputs
    ) -> np.ndarray:
        from strep.transfer.rules import target_transfer

        CALLS["transfer"] += 1
        assert src.direction is not None and dep.direction is not None
        theta = signed_angle(_horizontal(src.direction), _horizontal(dep.direction), Z)
        R = rotation_about(Z, theta)  # R_g^{s->d} = R_z(theta)
        return target_transfer(T_src, R, np.eye(3), src.point, dep.point)

    def draw(self, pen: Any, target: Target) -> None:
        CALLS["draw"] += 1
        assert target.point is not None and target.direction is not None
        pen.point(target.point)
        pen.arrow(target.point, target.point + 0.08 * target.direction)


@pytest.fixture(autouse=True)
def heading() -> Any:
    CALLS.clear()
    toy = geometries.register(Heading())
    yield toy
    geometries.unregister("heading")


# ------------------------------------------------------------------ a flat scene


def flat_scene(path: Path) -> Scene:
    """A textured table z = 0 seen from 0.7 m above, tilted (320 x 240 px)."""
    cam = Camera.looking_at([0.2, -0.3, 0.7], [0.5, 0.0, 0.0], width=320, height=240, fx=300.0)
    v, u = np.mgrid[0 : cam.height, 0 : cam.width]
    rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u, float)], -1)
    R, C = cam.T_wc[:3, :3], cam.T_wc[:3, 3]
    depth = (-C[2] / (rays @ R.T)[..., 2]).astype(np.float32)  # z = 0 along each ray
    rng = np.random.default_rng(0)
    rgb = rng.integers(60, 200, (cam.height, cam.width, 3), dtype=np.uint8)
    return Scene(path, rgb, depth, cam, None)


def pixel(scene: Scene, p: list[float]) -> list[int]:
    uv = scene.camera.project_world(np.array([p]))[0]
    return [round(float(uv[0])), round(float(uv[1]))]


def heading_cue(scene: Scene, at: list[float], towards: list[float]) -> TargetCue:
    a, b = np.array(at), np.array(towards)
    along = [pixel(scene, list(a + s * (b - a))) for s in (0.0, 0.5, 1.0)]
    return TargetCue(
        label="mark", box=[0, 0, 319, 239], axis=AxisCue(along=along, origin=pixel(scene, at))
    )


# ------------------------------------------------------------------ tests


SKILL = """\
strep: 1
name: park_car
version: 1.0.0
instruction: Park the car at the mark, facing the arrow.
objects: {manipulated: car, target: mark}
geometry: heading
phases:
  - name: carry
    frames: [0, 9]
    motion: transition
  - name: park
    frames: [10, 19]
    motion: retain_video
    reference: target
    orientation:
      mode: axis_constrained
      axis: {object_axis: [1, 0, 0], reference: target}
source:
  target: {point: [0.5, 0.0, 0.0], direction: [1, 0, 0]}
  object_pose: {position: [0.3, -0.2, 0.03], quaternion: [0, 0, 0, 1]}
"""


def test_the_schema_lists_the_registered_geometry() -> None:
    from strep.skill.models import Skill

    schema = json.dumps(Skill.model_json_schema())
    assert '"full_6D_pose", "heading"]' in schema
    geometries.unregister("heading")
    assert "heading" not in json.dumps(Skill.model_json_schema())


def test_skill_validation_uses_its_keys_and_direction() -> None:
    from strep.skill.loader import load_skill_bytes

    skill = load_skill_bytes(SKILL).skill
    assert skill.geometry == "heading"
    # its own key set: 'direction' is needed, 'normal' is not one of its keys
    bad = SKILL.replace("direction: [1, 0, 0]}", "normal: [0, 0, 1]}")
    with pytest.raises(SkillValidationError) as err:
        load_skill_bytes(bad)
    text = str(err.value)
    assert "geometry 'heading' needs target key 'direction'" in text
    assert "'normal' is not a key of a 'heading' target (keys: point, direction)" in text
    # an unknown geometry is named with the registered ones
    with pytest.raises(SkillValidationError, match="'full_6D_pose' or 'heading'"):
        load_skill_bytes(SKILL.replace("geometry: heading", "geometry: headings"))


def test_reply_validation_uses_its_cues() -> None:
    from strep.skill.loader import validate_reply

    reply = {
        "geometry": "heading",
        "phases": [
            {"name": "carry", "frames": [0, 9], "motion": "transition"},
            {
                "name": "park",
                "frames": [10, 19],
                "motion": "retain_video",
                "reference": "target",
                "orientation": {
                    "mode": "axis_constrained",
                    "axis": {"object_axis": [1, 0, 0], "reference": "target"},
                },
            },
        ],
        "grounding": {
            "manipulated": {"label": "car", "point": [10, 10], "box": [0, 0, 20, 20]},
            "target": {
                "label": "mark",
                "box": [30, 30, 60, 60],
                "axis": {"along": [[40, 40], [50, 40]], "origin": [40, 40]},
            },
        },
    }
    assert validate_reply("source", reply, origin="reply").geometry == "heading"
    reply["grounding"]["target"]["surface"] = [[31, 31], [40, 31], [35, 40]]  # type: ignore[index]
    with pytest.raises(SkillValidationError, match="'surface' is not a cue of a 'heading'"):
        validate_reply("source", reply, origin="reply")


def test_prompts_explain_it() -> None:
    from strep.skill.loader import load_skill_bytes
    from strep.vlm import prompts

    source = prompts.render_source(
        instruction="park", image_size=(320, 240), frame_count=20, keyframes=[0, 19]
    ).text
    assert f"  - `heading`: {Heading.meaning}" in source
    assert f"   - `heading`: {Heading.cue_prompt}" in source
    assert '"heading"' in source  # the reply schema's enum
    skill = load_skill_bytes(SKILL).skill
    deploy = prompts.render_deploy(instruction="park", image_size=(320, 240), skill=skill).text
    assert "`geometry` must be `heading`" in deploy
    assert Heading.cue_prompt in deploy


def test_target_file_round_trip() -> None:
    model = TargetGeometry(point=[0.5, 0.1, 0.0], direction=[0.0, 1.0, 0.0])
    t = Target.from_model("heading", model)
    assert t.kind == "heading" and t.normal is None and t.pose is None
    np.testing.assert_allclose(t.reference_point, [0.5, 0.1, 0.0])
    np.testing.assert_allclose(t.axis_vector, [0.0, 1.0, 0.0])
    assert t.to_model() == model
    assert Target("heading", point=[0, 0, 0]).missing() == ["direction"]
    with pytest.raises(Exception, match="needs point, direction; missing: direction"):
        Target.from_model("heading", TargetGeometry(point=[0.5, 0.1, 0.0]))


def test_grounding_in_a_scene_and_at_deployment(tmp_path: Path) -> None:
    from strep.grounding import ground_deployment_target, ground_target, ground_target_pair

    scene = flat_scene(tmp_path)
    cue = heading_cue(scene, [0.5, 0.0, 0.0], [0.5, 0.15, 0.0])
    t = ground_target(scene, "heading", cue)
    assert t.kind == "heading"
    assert np.linalg.norm(t.reference_point - [0.5, 0.0, 0.0]) < 0.01
    assert float(t.direction @ [0.0, 1.0, 0.0]) > np.cos(np.radians(3.0))
    src, dep = ground_target_pair(scene, cue, scene, cue, "heading")
    np.testing.assert_allclose(src.direction, dep.direction)
    dep2 = ground_deployment_target(scene, cue, scene, cue, "heading")
    np.testing.assert_allclose(dep2.point, t.point)
    assert CALLS["ground"] == 4 and CALLS["ground_deployment"] == 1


def test_transfer_and_the_phase_spec() -> None:
    from strep.skill.loader import load_skill_bytes
    from strep.transfer.build import build_reference

    skill = load_skill_bytes(SKILL).skill
    src = Target("heading", point=[0.5, 0.0, 0.0], direction=[1.0, 0.0, 0.0])
    dep = Target("heading", point=[0.4, 0.2, 0.0], direction=[0.0, 1.0, 0.0])  # turned +90 deg
    n = 20
    p = np.stack([np.linspace(0.3, 0.55, n), np.linspace(-0.2, 0.02, n), np.full(n, 0.03)], 1)
    T_src = make_pose(np.repeat(np.eye(3)[None], n, 0), p)
    T0_dep = make_pose(np.eye(3), [0.2, 0.0, 0.03])
    policies = [ph.orientation for ph in skill.phases]
    ref = build_reference(T_src, skill.phases, policies, "heading", src, dep, T0_dep, fps=10.0)
    assert CALLS["transfer"] == 1 and CALLS["direction"] >= 1
    park = ref.T_world_obj[ref.phase == 1]
    Rz = rotation_about(Z, np.pi / 2)
    want = dep.point + (p[10:] - src.point) @ Rz.T  # p-hat = p_g^d + R_z (p^s - p_g^s)
    np.testing.assert_allclose(park[:, :3, 3], want, atol=1e-9)
    np.testing.assert_allclose(park[:, :3, :3], np.repeat(Rz[None], 10, 0), atol=1e-9)
    # reference: target resolved through the toy's direction: v = h^d
    np.testing.assert_allclose(ref.phases[1].axis_world, [0.0, 1.0, 0.0], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
    st.lists(st.floats(-0.5, 0.5), min_size=9, max_size=9),
)
def test_heading_transfer_properties(yaw_s: float, yaw_d: float, xs: list[float]) -> None:
    """Through the registry: the motion keeps its heading-relative pose, and the
    deployment equal to the source gives back the source."""
    from strep.transfer.rules import transfer_to_target

    h = lambda yaw: [np.cos(yaw), np.sin(yaw), 0.0]  # noqa: E731
    src = Target("heading", point=[0.5, 0.0, 0.0], direction=h(yaw_s))
    dep = Target("heading", point=[0.3, 0.2, 0.1], direction=h(yaw_d))
    p = np.array(xs).reshape(3, 3)
    T_src = make_pose(rotation_about(np.array([1.0, 0.0, 0.0]), np.array(xs[:3])), p)
    T = transfer_to_target("heading", T_src, src, dep)
    R = rotation_about(Z, yaw_d - yaw_s)
    np.testing.assert_allclose(T[:, :3, 3] - dep.point, (p - src.point) @ R.T, atol=1e-9)
    np.testing.assert_allclose(T[:, :3, :3], R @ T_src[:, :3, :3], atol=1e-9)
    np.testing.assert_allclose(transfer_to_target("heading", T_src, src, src), T_src, atol=1e-12)


def test_overlay_and_plan_traits(tmp_path: Path, heading: Heading) -> None:
    from strep.grounding import draw_overlay
    from strep.plan import physics_needs

    scene = flat_scene(tmp_path)
    t = Target("heading", point=[0.5, 0.0, 0.0], direction=[0.0, 1.0, 0.0])
    out = draw_overlay(scene, target=t, path=tmp_path / "overlay.png")
    assert out.is_file() and CALLS["draw"] == 1
    assert physics_needs.press_depth("car", "heading", None).values["applies"] is False
    assert physics_needs.compliance_needs(0.01, "heading").values["applies"] is False
    assert not physics_needs.is_articulated("car", "heading")
    # the plan checks read the traits from the registry, not from the name
    heading.surface_contact = True  # type: ignore[misc]
    heading.articulated = True  # type: ignore[misc]
    assert physics_needs.press_depth("car", "heading", None).values["applies"] is True
    assert physics_needs.compliance_needs(0.01, "heading").values["applies"] is True
    assert physics_needs.is_articulated("car", "heading")


def test_reply_checks_read_its_surface_trait(heading: Heading) -> None:
    from strep.vlm.validation import check_grounding

    grounding = {
        "manipulated": {"label": "car", "point": [10, 10], "box": [0, 0, 20, 20]},
        "target": {
            "label": "mark",
            "box": [30, 30, 40, 40],
            "surface": [[31, 31], [39, 31], [90, 90]],
        },
    }
    assert check_grounding(grounding, (320, 240), geometry="heading") == []
    heading.surface_in_box = True  # type: ignore[misc]
    errors = check_grounding(grounding, (320, 240), geometry="heading")
    assert any("surface[2]" in e and "outside target.box" in e for e in errors)


# ------------------------------------------------------------------ end to end (opt-in)


@pytest.mark.slow
@pytest.mark.skipif(
    __import__("os").environ.get("STREP_WORLD_TESTS") != "1",
    reason="set STREP_WORLD_TESTS=1 to run the world-case tests (a world case, two compiles)",
)
def test_a_registered_geometry_compiles_end_to_end(tmp_path: Path) -> None:
    """``spot``, a geometry registered here that reuses point's grounding and transfer,
    runs through acquire and compile (no core module knows its name) and gives the same
    plan as ``point`` on the same world case."""
    import shutil

    from strep.skill import load_skill
    from strep.skill.geometries.point import Point
    from strep.stages.acquire import acquire
    from strep.stages.compile import compile_skill
    from strep.world import generate_case

    class Spot(Point):
        name = "spot"

    geometries.register(Spot())
    try:
        generate_case("apple_placement", tmp_path / "point", variant=1, demo=0, seed=0)
        shutil.copytree(tmp_path / "point", tmp_path / "spot")
        for reply in ("source/vlm/source.json", "deploy/vlm/deploy.json"):
            path = tmp_path / "spot" / reply
            data = json.loads(path.read_text())
            assert data["geometry"] == "point"
            path.write_text(json.dumps({**data, "geometry": "spot"}, indent=2))
        plans = {}
        for g in ("point", "spot"):
            case = tmp_path / g
            acquire(case / "source", tmp_path / f"skill_{g}", name="apple_placement")
            out = tmp_path / f"plan_{g}"
            compile_skill(tmp_path / f"skill_{g}", case / "deploy", out, settings={"plots": False})
            plans[g] = np.load(out / "trajectory.npz")
            assert load_skill(tmp_path / f"skill_{g}").skill.geometry == g
            assert json.loads((out / "plan.json").read_text())["feasible"]
    finally:
        geometries.unregister("spot")
    assert set(plans["point"].files) == set(plans["spot"].files)
    for key in plans["point"].files:
        np.testing.assert_array_equal(plans["point"][key], plans["spot"][key], err_msg=key)
