# ruff: noqa: E501
"""Checks beyond the schema: pixels, boxes, windows, cues, and skill compatibility."""

from __future__ import annotations

import copy

import pytest

from strep.skill.models import Skill
from strep.vlm.validation import ReplyContext, parse_json, validate


def skill_from(source: dict) -> Skill:
    """A skill with the phases and geometry of a source reply."""
    return Skill.model_validate(
        {
            "strep": 1,
            "name": "bottle_placement",
            "version": "1.0.0",
            "instruction": "Place the bottle upright on the plate.",
            "objects": {"manipulated": "bottle", "target": "plate"},
            "geometry": source["geometry"],
            "phases": source["phases"],
            "source": {
                "target": {"point": [0.5, 0, 0], "normal": [0, 0, 1]},
                "object_pose": {"position": [0.4, 0, 0.1], "quaternion": [0, 0, 0, 1]},
            },
        }
    )


def errors_of(kind: str, data: dict, vlm, **ctx) -> list[str]:
    context = ReplyContext(image_size=vlm.IMAGE_SIZE, **ctx)
    model, errors = validate(kind, data, context)
    assert (model is None) == bool(errors)
    return errors


def test_sample_replies_are_valid(vlm) -> None:
    skill = skill_from(vlm.source_reply())
    assert errors_of("source", vlm.source_reply(), vlm, frame_count=vlm.FRAME_COUNT) == []
    assert errors_of("deploy", vlm.deploy_reply(), vlm, skill=skill) == []
    assert errors_of("grasps", vlm.grasp_reply(), vlm) == []


# (edit, field path of the error, a word of its message). The SPEC rules (phases, policies,
# cues, inverted boxes) come from strep.skill.validate_reply; image and video bounds from here.
@pytest.mark.parametrize(
    ("edit", "path", "word"),
    [
        (lambda r: r["grounding"]["manipulated"].update(point=[64, 20]), "grounding.manipulated.point", "outside the 64x48"),
        (lambda r: r["grounding"]["manipulated"].update(point=[20, 20]), "grounding.manipulated.point", "lies outside"),
        (lambda r: r["grounding"]["target"].update(box=[30, 40, 60, 20]), "grounding.target.box", "v0 <= v1"),
        (lambda r: r["grounding"]["target"].update(box=[30, 20, 60, 48]), "grounding.target.box corner [u1, v1]", "outside"),
        (lambda r: r["grounding"]["target"].pop("surface"), "grounding.target.surface", "needs"),
        (lambda r: r["grounding"]["target"].update(surface=[[35, 25], [40, 25], [45, 25]]), "grounding.target.surface", "one line"),
        (lambda r: r["grounding"]["target"].update(surface=[[35, 25], [35, 25], [45, 30]]), "grounding.target.surface", "3 distinct"),
        (lambda r: r["grounding"]["target"].update(surface=[[35, 25], [99, 25], [45, 30]]), "grounding.target.surface[1]", "outside"),
        (lambda r: r["grounding"]["target"].update(surface=[[35, 25], [55, 25], [5, 45]]), "grounding.target.surface[2]", "outside target.box"),
        (lambda r: r["grounding"]["target"].update(axis={"along": [[1, 1], [5, 5]], "origin": [1, 1]}), "grounding.target.axis", "not a cue"),
        (lambda r: r["phases"][1].update(frames=[20, 50]), "phases[1].frames", "beyond the video's last frame 49"),
        (lambda r: r["phases"][1].update(frames=[19, 49]), "phases[1].frames", "overlaps"),
        (lambda r: r["phases"][1].update(frames=[21, 49]), "phases[1].frames", "gap"),
        (lambda r: r["phases"][0].update(frames=[5, 0]), "phases[0].frames", "before it starts"),
        (lambda r: r["phases"][1].pop("reference"), "phases[1].reference", "needs a reference"),
        (lambda r: r["phases"][1].pop("orientation"), "phases[1].orientation", "needs an orientation"),
        (lambda r: r["phases"][0].update(reference="target"), "phases[0].reference", "only retain_video"),
        (lambda r: r["phases"][0].update(orientation={"mode": "free"}), "phases[0].orientation", "only retain_video"),
        (lambda r: r["phases"][1].update(motion="transition"), "phases", "retain_video"),
        (lambda r: r["phases"][1]["orientation"].pop("axis"), "phases[1].orientation.axis", "needs an axis"),
        (lambda r: r["phases"][1]["orientation"].update(mode="free"), "phases[1].orientation.residual", "only for"),
        (lambda r: r["phases"][1]["orientation"]["axis"].update(object_axis=[0, 0, 0]), "phases[1].orientation.axis.object_axis", "zero"),
        (lambda r: r["phases"][1]["orientation"]["axis"].update(reference="world"), "phases[1].orientation.axis.direction", "needs a direction"),
        (lambda r: r["phases"][1]["orientation"]["axis"].update(direction=[0, 0, 1]), "phases[1].orientation.axis.direction", "only for"),
        (lambda r: r["phases"][1].update(name="approach"), "phases[1].name", "already used"),
        (lambda r: r.update(geometry="cylinder"), "geometry", "point"),
    ],
)  # fmt: skip
def test_source_reply_checks(vlm, edit, path, word) -> None:
    reply = copy.deepcopy(vlm.source_reply())
    edit(reply)
    errors = errors_of("source", reply, vlm, frame_count=vlm.FRAME_COUNT)
    assert any(e.startswith(path + ": ") and word in e for e in errors), errors


def test_axis_to_target_needs_a_directional_geometry(vlm) -> None:
    reply = vlm.source_reply()
    reply["geometry"] = "point"
    reply["grounding"]["target"] = {"label": "plate", "box": [30, 20, 60, 40], "point": [45, 30]}
    errors = errors_of("source", reply, vlm, frame_count=vlm.FRAME_COUNT)
    assert len(errors) == 1
    assert errors[0].startswith("phases[1].orientation.axis.reference: ") and "point" in errors[0]


def test_a_target_point_off_its_box_is_a_miss_but_its_edge_is_not(vlm) -> None:
    """A target point far outside the target's own box points at something else (a VLM's
    miss): rejected, so a live VLM is re-asked; pointing noise at the box's edge is not."""
    reply = vlm.source_reply()
    reply["phases"][1]["orientation"] = {"mode": "free"}
    reply["geometry"] = "point"
    box = [30, 20, 60, 40]
    for point, ok in (
        ([45, 30], True),
        ([62, 42], True),
        ([30, 20], True),
        ([10, 45], False),
        ([60, 46], False),
    ):
        reply["grounding"]["target"] = {"label": "plate", "box": box, "point": point}
        errors = errors_of("source", reply, vlm, frame_count=vlm.FRAME_COUNT)
        assert (errors == []) == ok, (point, errors)
        if not ok:
            assert errors == [
                f"grounding.target.point: {point} lies outside target.box {box} (it points at "
                "something other than the target)"
            ]


def test_a_plane_s_surface_may_reach_beyond_its_box(vlm) -> None:
    """A plane target's box is its mark; the surface pixels sample the board around it."""
    reply = vlm.source_reply()
    reply["phases"][1]["orientation"] = {"mode": "free"}
    reply["geometry"] = "plane"
    reply["grounding"]["target"]["surface"] = [[35, 25], [55, 25], [5, 45]]
    assert errors_of("source", reply, vlm, frame_count=vlm.FRAME_COUNT) == []


def test_cues_by_geometry(vlm) -> None:
    base = vlm.source_reply()
    base["phases"][1]["orientation"] = {"mode": "free"}
    box = [30, 20, 60, 40]
    cases = {
        "point": {"point": [45, 30]},
        "point_normal": {"surface": [[35, 25], [55, 25], [45, 35]]},
        "plane": {"surface": [[35, 25], [55, 25], [45, 35]]},
        "axis": {"axis": {"along": [[35, 22], [35, 38]], "origin": [35, 30]}},
        "full_6D_pose": {},
    }
    for geometry, cues in cases.items():
        reply = copy.deepcopy(base)
        reply["geometry"] = geometry
        reply["grounding"]["target"] = {"label": "t", "box": box, **cues}
        assert errors_of("source", reply, vlm, frame_count=50) == [], geometry
    reply = copy.deepcopy(base)
    reply["geometry"] = "full_6D_pose"
    reply["grounding"]["target"] = {"label": "t", "box": box, "point": [45, 30]}
    (error,) = errors_of("source", reply, vlm, frame_count=50)
    assert error.startswith("grounding.target.point: ") and "full_6D_pose" in error
    reply["geometry"] = "axis"
    reply["grounding"]["target"] = {
        "label": "t",
        "box": box,
        "axis": {"along": [[35, 22], [40, 30], [35, 22]], "origin": [35, 30]},
    }
    assert "coincide" in errors_of("source", reply, vlm, frame_count=50)[0]


def test_deploy_reply_must_fit_the_skill(vlm) -> None:
    skill = skill_from(vlm.source_reply())
    reply = vlm.deploy_reply()
    reply["geometry"] = "plane"
    errors = errors_of("deploy", reply, vlm, skill=skill)
    assert any("must stay the skill's 'point_normal', got 'plane'" in e for e in errors)
    reply = vlm.deploy_reply()
    reply["phases"].reverse()
    errors = errors_of("deploy", reply, vlm, skill=skill)
    assert errors == [
        "phases: must list the skill's phases ['approach', 'place'] in order by name, "
        "got ['place', 'approach']"
    ]
    reply = vlm.deploy_reply()
    reply["phases"].pop(0)
    assert any("got ['place']" in e for e in errors_of("deploy", reply, vlm, skill=skill))
    reply = vlm.deploy_reply()
    reply["phases"][0]["orientation"] = {"mode": "free"}
    assert errors_of("deploy", reply, vlm, skill=skill) == [
        "phases[0].orientation: only retain_video phases take an orientation ('approach' is a "
        "transition in the skill)"
    ]
    reply = vlm.deploy_reply()
    reply["phases"][1]["frames"] = [0, 10]  # frames cannot change at deployment
    errors = errors_of("deploy", reply, vlm, skill=skill)
    assert any(e.startswith("phases[1].frames: unknown key") for e in errors), errors
    reply = vlm.deploy_reply()
    reply["phases"][1]["orientation"] = {"mode": "axis_constrained"}
    (error,) = errors_of("deploy", reply, vlm, skill=skill)
    assert error.startswith("phases[1].orientation.axis: ")
    reply = vlm.deploy_reply()
    reply["grounding"]["manipulated"]["box"] = [35, 10, 45, 60]
    (error,) = errors_of("deploy", reply, vlm, skill=skill)
    assert error.startswith("grounding.manipulated.box corner [u1, v1]: pixel [45, 60] is outside")


def test_grasp_reply_checks(vlm) -> None:
    reply = vlm.grasp_reply()
    reply["proposals"][1]["opening"]["pixels"][1] = [44, 48]
    reply["proposals"][2]["anchor"] = [64, 3]
    errors = errors_of("grasps", reply, vlm)
    assert len(errors) == 2
    assert errors[0].startswith("proposals[1].opening.pixels[1]: pixel [44, 48] is outside")
    reply = vlm.grasp_reply()
    reply["proposals"][0]["opening"] = {"cue": "pixels"}
    errors = errors_of("grasps", reply, vlm)
    assert any(e.startswith("proposals[0].opening.pixels: ") for e in errors), errors
    reply = vlm.grasp_reply()
    reply["proposals"][0]["pointing"] = "up"
    errors = errors_of("grasps", reply, vlm)
    assert any(e.startswith("proposals[0].pointing: ") and "'inward'" in e for e in errors)


def test_parse_json() -> None:
    assert parse_json('{"a": 1}') == ({"a": 1}, '{"a": 1}', [])
    assert parse_json('Here it is: {"a": 1} done') == ({"a": 1}, '{"a": 1}', [])
    assert parse_json('```json\n{"a": 1}\n```') == ({"a": 1}, '{"a": 1}', [])
    data, _, errors = parse_json("[1, 2]")
    assert data is None and "expected a JSON object" in errors[0]
    data, _, errors = parse_json("")
    assert data is None and "not valid JSON" in errors[0]
