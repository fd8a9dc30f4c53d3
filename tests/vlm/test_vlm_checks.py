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


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda r: r["grounding"]["manipulated"].update(point=[64, 20]), "outside the 64x48"),
        (lambda r: r["grounding"]["manipulated"].update(point=[20, 20]), "lies outside"),
        (lambda r: r["grounding"]["target"].update(box=[30, 40, 60, 20]), "inverted"),
        (lambda r: r["grounding"]["target"].update(box=[30, 20, 60, 48]), "corner [u1, v1]"),
        (lambda r: r["grounding"]["target"].pop("surface"), "target.surface: missing"),
        (
            lambda r: r["grounding"]["target"].update(surface=[[35, 25], [40, 25], [45, 25]]),
            "lie on one line",
        ),
        (
            lambda r: r["grounding"]["target"].update(surface=[[35, 25], [35, 25], [45, 30]]),
            "3 distinct",
        ),
        (
            lambda r: r["grounding"]["target"].update(
                axis={"along": [[1, 1], [5, 5]], "origin": [1, 1]}
            ),
            "target.axis: not a cue of geometry point_normal",
        ),
        (lambda r: r["phases"][1].update(frames=[20, 50]), "beyond the video's last frame 49"),
        (lambda r: r["phases"][1].update(frames=[19, 49]), "overlaps"),
        (lambda r: r["phases"][0].update(frames=[5, 0]), "inverted"),
        (lambda r: r["phases"][1].pop("reference"), "reference: missing"),
        (lambda r: r["phases"][0].update(reference="target"), "only for retain_video"),
        (lambda r: r["phases"][0].update(orientation={"mode": "free"}), "orientation: only for"),
        (lambda r: r["phases"][1].update(motion="transition"), "at least one phase"),
        (lambda r: r["phases"].reverse(), "followed by a retain_video"),
        (lambda r: r["phases"][1]["orientation"].pop("axis"), "axis: missing"),
        (lambda r: r["phases"][1]["orientation"].update(mode="free"), "residual: only for"),
        (
            lambda r: r["phases"][1]["orientation"]["axis"].update(object_axis=[0, 0, 0]),
            "zero vector",
        ),
        (
            lambda r: r["phases"][1]["orientation"]["axis"].update(reference="world"),
            "direction: missing",
        ),
        (
            lambda r: r["phases"][1]["orientation"]["axis"].update(direction=[0, 0, 1]),
            "direction: only for reference world",
        ),
        (lambda r: r["phases"][1].update(name="approach"), "used more than once"),
    ],
)
def test_source_reply_checks(vlm, edit, expected) -> None:
    reply = copy.deepcopy(vlm.source_reply())
    edit(reply)
    errors = errors_of("source", reply, vlm, frame_count=vlm.FRAME_COUNT)
    assert any(expected in e for e in errors), errors


def test_axis_to_target_needs_a_directional_geometry(vlm) -> None:
    reply = vlm.source_reply()
    reply["geometry"] = "point"
    reply["grounding"]["target"] = {"label": "plate", "box": [30, 20, 60, 40], "point": [45, 30]}
    errors = errors_of("source", reply, vlm, frame_count=vlm.FRAME_COUNT)
    assert errors == [
        "phases[1] (place).orientation.axis.reference: target needs a geometry with a "
        "direction, not point"
    ]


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
    assert errors_of("source", reply, vlm, frame_count=50) == [
        "grounding.target.point: not a cue of geometry full_6D_pose (it takes the box alone)"
    ]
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
    assert any(
        "must stay the skill's point_normal" in e
        for e in errors_of("deploy", reply, vlm, skill=skill)
    )
    reply = vlm.deploy_reply()
    reply["phases"].reverse()
    errors = errors_of("deploy", reply, vlm, skill=skill)
    assert any(
        "['approach', 'place'] in order by name, got ['place', 'approach']" in e for e in errors
    )
    reply = vlm.deploy_reply()
    reply["phases"][0]["orientation"] = {"mode": "free"}
    errors = errors_of("deploy", reply, vlm, skill=skill)
    assert errors == [
        "phases[0] (approach).orientation: only for retain_video phases (approach is a transition)"
    ]
    reply = vlm.deploy_reply()
    reply["phases"][1]["frames"] = [0, 10]  # frames cannot change at deployment
    assert any(
        "phases[1].frames: Extra inputs" in e for e in errors_of("deploy", reply, vlm, skill=skill)
    )
    reply = vlm.deploy_reply()
    reply["phases"][1]["orientation"] = {"mode": "axis_constrained"}
    assert errors_of("deploy", reply, vlm, skill=skill) == [
        "phases[1] (place).orientation.axis: missing; mode axis_constrained needs it"
    ]


def test_grasp_reply_checks(vlm) -> None:
    reply = vlm.grasp_reply()
    reply["proposals"][1]["opening"]["pixels"][1] = [44, 48]
    reply["proposals"][2]["anchor"] = [64, 3]
    errors = errors_of("grasps", reply, vlm)
    assert len(errors) == 2
    assert errors[0].startswith("proposals[1].opening.pixels[1]: pixel [44, 48] is outside")
    reply = vlm.grasp_reply()
    reply["proposals"][0]["opening"] = {"cue": "pixels"}
    assert any(
        "proposals[0].opening.pixels.pixels: Field required" in e
        for e in errors_of("grasps", reply, vlm)
    )
    reply = vlm.grasp_reply()
    reply["proposals"][0]["pointing"] = "up"
    assert any(
        "proposals[0].pointing" in e and "'down' or 'inward'" in e
        for e in errors_of("grasps", reply, vlm)
    )


def test_parse_json() -> None:
    assert parse_json('{"a": 1}') == ({"a": 1}, [])
    assert parse_json('Here it is: {"a": 1} done') == ({"a": 1}, [])
    assert parse_json('```json\n{"a": 1}\n```') == ({"a": 1}, [])
    data, errors = parse_json("[1, 2]")
    assert data is None and "expected a JSON object" in errors[0]
    data, errors = parse_json("")
    assert data is None and "not valid JSON" in errors[0]
