"""The prompt templates: one source of truth, task-independent, and golden renderings.

Regenerate the golden files after an intended template change with
``STREP_UPDATE_GOLDEN=1 .venv/bin/pytest tests/vlm/test_vlm_prompts.py`` and review the diff.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import pytest

from strep import vocab
from strep.skill import geometries
from strep.skill.models import DeployReply, GraspReply, Skill, SourceReply
from strep.vlm import prompts

GOLDEN = Path(__file__).parent / "golden"
TASK_WORDS = re.compile(
    r"\b(apples?|lemons?|bottles?|plates?|bars?|tap\w*|drawers?|microwaves?|doors?|tables?"
    r"|sponges?|wip\w*|marks?|mugs?|cups?)\b"
)


def sample_skill() -> Skill:
    return Skill.model_validate(
        {
            "strep": 1,
            "name": "sample",
            "version": "1.0.0",
            "instruction": "<source instruction>",
            "objects": {"manipulated": "<object>", "target": "<target>"},
            "geometry": "point_normal",
            "phases": [
                {"name": "first", "frames": [0, 39], "motion": "transition"},
                {
                    "name": "second",
                    "frames": [40, 95],
                    "motion": "retain_video",
                    "reference": "target",
                    "orientation": {
                        "mode": "axis_constrained",
                        "axis": {"object_axis": [0, 0, 1], "reference": "target"},
                        "residual": "free",
                    },
                },
            ],
            "source": {
                "target": {"point": [0.5, 0, 0], "normal": [0, 0, 1]},
                "object_pose": {"position": [0.4, 0, 0.1], "quaternion": [0, 0, 0, 1]},
            },
        }
    )


def rendered() -> dict[str, prompts.RenderedPrompt]:
    return {
        "source": prompts.render_source(
            instruction="<instruction>",
            image_size=(640, 480),
            frame_count=96,
            keyframes=[14, 27, 41, 54, 68, 81, 95],
            fps=24.0,
        ),
        "deploy": prompts.render_deploy(
            instruction="<deployment instruction>", image_size=(640, 480), skill=sample_skill()
        ),
        "grasps": prompts.render_grasps(
            instruction="<deployment instruction>",
            image_size=(640, 480),
            manipulated_label="<object>",
            manipulated_box=[100, 120, 180, 260],
        ),
    }


@pytest.mark.parametrize("kind", prompts.KINDS)
def test_rendered_prompt_matches_golden(kind) -> None:
    text = rendered()[kind].text
    path = GOLDEN / f"{kind}.txt"
    if os.environ.get("STREP_UPDATE_GOLDEN"):
        path.write_text(text, encoding="utf-8")
    assert path.is_file(), f"{path} missing: run with STREP_UPDATE_GOLDEN=1"
    assert text == path.read_text(encoding="utf-8"), (
        f"prompts/{kind}.j2 renders differently from {path}; if intended, regenerate with "
        "STREP_UPDATE_GOLDEN=1 and review the diff"
    )


@pytest.mark.parametrize(
    ("kind", "model"), [("source", SourceReply), ("deploy", DeployReply), ("grasps", GraspReply)]
)
def test_schema_in_prompt_is_the_models_schema(kind, model) -> None:
    text = rendered()[kind].text
    schema = json.loads(text.split("valid against this JSON Schema:\n", 1)[1])
    assert schema == model.model_json_schema()


def test_vocabulary_comes_from_the_enums_and_the_geometry_registry() -> None:
    text = rendered()["source"].text
    for g in geometries.registered():
        assert f"  - `{g.name}`: {g.meaning}" in text
        assert f"   - `{g.name}`: {g.cue_prompt}" in text
    for enum in (
        vocab.MotionSource,
        vocab.Reference,
        vocab.OrientationMode,
        vocab.AxisReference,
        vocab.Relation,
        vocab.ResidualPolicy,
    ):
        assert set(prompts.MEANINGS[enum]) == {m.value for m in enum}, enum
        for member in enum:
            assert f"  - `{member.value}`: {prompts.MEANINGS[enum][member.value]}" in text
    grasps = rendered()["grasps"].text
    for enum in (vocab.Pointing, vocab.OpeningCue):
        assert set(prompts.MEANINGS[enum]) == {m.value for m in enum}
        for member in enum:
            assert f"  - `{member.value}`: {prompts.MEANINGS[enum][member.value]}" in grasps


def test_templates_are_task_independent() -> None:
    for kind in prompts.KINDS:
        source = prompts.template_path(kind).read_text(encoding="utf-8").lower()
        found = TASK_WORDS.findall(source)
        assert found == [], f"{kind}.j2 mentions task words {found}"
    for enum_meanings in prompts.MEANINGS.values():
        for meaning in enum_meanings.values():
            assert TASK_WORDS.findall(meaning.lower()) == []
    for g in geometries.registered():
        assert TASK_WORDS.findall(g.meaning.lower() + g.cue_prompt.lower()) == []


def test_template_hash_is_the_file_hash() -> None:
    for kind, prompt in rendered().items():
        raw = prompts.template_path(kind).read_bytes()
        assert prompt.sha256 == hashlib.sha256(raw).hexdigest()
        assert prompt.template == f"{kind}.j2"


def test_deploy_prompt_shows_the_skill_and_its_cue() -> None:
    text = rendered()["deploy"].text
    assert "`geometry` must be `point_normal`" in text
    assert '{"name": "second", "frames": [40, 95], "motion": "retain_video"' in text
    assert geometries.get("point_normal").cue_prompt in text
    assert "retain_video` phases (second)" in text


def test_missing_template_is_a_clear_error(tmp_path, monkeypatch) -> None:
    from strep.errors import StrepInputError

    monkeypatch.setenv("STREP_PROMPTS_DIR", str(tmp_path))
    with pytest.raises(StrepInputError, match=r"source.j2: prompt template missing"):
        prompts.template_sha256("source")


def test_warmed_templates_render_the_same_and_still_follow_an_edited_file(
    tmp_path, monkeypatch
) -> None:
    before = {kind: p.text for kind, p in rendered().items()}
    prompts.warm()
    assert {kind: p.text for kind, p in rendered().items()} == before
    for kind in prompts.KINDS:  # a copy of the templates, one of them edited after warm()
        (tmp_path / f"{kind}.j2").write_bytes(prompts.template_path(kind).read_bytes())
    monkeypatch.setenv("STREP_PROMPTS_DIR", str(tmp_path))
    prompts.warm()
    edited = tmp_path / "deploy.j2"
    edited.write_text("edited {{ vocab | length }}\n")
    os.utime(edited, (1e9 + 7, 1e9 + 7))  # a different mtime, whatever the clock's grain
    assert rendered()["deploy"].text.startswith("edited ")
    (tmp_path / "grasps.j2").unlink()
    prompts.warm()  # a missing template is left for render to name
