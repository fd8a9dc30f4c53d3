"""Deployment bindings and VLM replies: validated, positioned errors, round trip."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from strep.skill import SkillValidationError, load_binding, save_binding, validate_reply
from strep.skill.models import DeployReply, GraspReply, SourceReply

DATA = Path(__file__).parent / "data"
REPLIES = DATA / "replies"


def test_binding_loads_and_round_trips(tmp_path: Path) -> None:
    binding = load_binding(DATA / "scene")
    assert binding.skill.name == "bottle_placement"
    assert len(binding.grasps.proposals) == 3
    out = tmp_path / "scene"
    out.mkdir()
    digest = save_binding(binding, out)
    assert len(digest) == 64
    assert load_binding(out / "deployment.yaml") == binding


def test_binding_errors_are_positioned(tmp_path: Path) -> None:
    text = (DATA / "scene" / "deployment.yaml").read_text()
    text = text.replace("surface: [[400, 280], [440, 280], [420, 300]]", "point: [400, 280]")
    text = text.replace("mode: axis_constrained", "mode: free")
    bad = tmp_path / "deployment.yaml"
    bad.write_text(text)
    with pytest.raises(SkillValidationError) as info:
        load_binding(bad)
    text = str(info.value)
    assert (
        f"{bad}:10:13: phases[1].orientation.axis: axis is only for mode axis_constrained" in text
    )
    assert "grounding.target.surface: geometry 'point_normal' needs target cue 'surface'" in text
    assert "grounding.target.point: 'point' is not a cue of a 'point_normal' target" in text


def test_binding_save_refuses_a_broken_binding(tmp_path: Path) -> None:
    binding = load_binding(DATA / "scene")
    binding.target.normal = None
    with pytest.raises(SkillValidationError, match="needs target key 'normal'"):
        save_binding(binding, tmp_path / "deployment.yaml")
    assert not (tmp_path / "deployment.yaml").exists()


@pytest.mark.parametrize(
    ("kind", "model"), [("source", SourceReply), ("deploy", DeployReply), ("grasps", GraspReply)]
)
def test_recorded_replies_validate_from_bytes_text_and_dict(kind: str, model: type) -> None:
    raw = (REPLIES / f"{kind}.json").read_bytes()
    for data in (raw, raw.decode(), json.loads(raw)):
        assert isinstance(validate_reply(kind, data, origin=f"vlm/{kind}.json"), model)  # type: ignore[call-overload]


def test_reply_errors_list_everything_with_positions() -> None:
    text = (REPLIES / "source.json").read_text()
    text = text.replace('"surface"', '"surfaces"').replace("[0, 39]", "[0, 38]")
    with pytest.raises(SkillValidationError) as info:
        validate_reply("source", text, origin="vlm/source.json")
    issues = {i.path: i for i in info.value.issues}
    assert issues["grounding.target.surfaces"].message.startswith("unknown key 'surfaces'")
    assert issues["grounding.target.surfaces"].line == 13
    assert "gap after phase 'approach': frame 39 belongs to no phase" in str(info.value)
    assert "needs target cue 'surface'" in str(info.value)


def test_reply_json_syntax_and_grasp_union_errors() -> None:
    with pytest.raises(SkillValidationError, match=r"g\.json:1:16: <json>: invalid JSON"):
        validate_reply("grasps", '{"proposals": [}', origin="g.json")
    bad = (
        '{"proposals": [{"anchor": [1, 2], "pointing": "up", "opening": {"cue": "pixel"}},'
        ' {"anchor": [1, -2], "pointing": "down", "opening": {"cue": "pixels"}}]}'
    )
    with pytest.raises(SkillValidationError) as info:
        validate_reply("grasps", bad, origin="g.json")
    paths = [i.path for i in info.value.issues]
    assert paths == [
        "proposals[0].pointing",
        "proposals[0].opening",
        "proposals[1].anchor[1]",
        "proposals[1].opening.pixels",
    ]
    with pytest.raises(SkillValidationError, match="duplicate key 'proposals'"):
        validate_reply("grasps", '{"proposals": [], "proposals": []}', origin="g.json")
    with pytest.raises(SkillValidationError, match="expected a JSON object"):
        validate_reply("grasps", "[1, 2]", origin="g.json")


def test_validate_imports_no_heavy_library() -> None:
    skill = Path(__file__).resolve().parents[2] / "skills" / "bottle_placement"
    code = (
        "import sys\n"
        f"sys.argv = ['strep', 'validate', {str(skill)!r}]\n"
        "from strep.cli import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('numpy', 'scipy', 'pinocchio', 'open3d', 'cv2', 'matplotlib',"
        " 'mujoco', 'ray') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HEAVY []" in out.stdout, out.stdout + out.stderr
