"""``strep diff`` (semantic) and the ``validate`` / ``schema`` commands."""

from __future__ import annotations

import itertools
import json
import math
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from strep.cli import app
from strep.skill import load_skill, save_skill
from strep.skill.diff import diff_skills
from strep.skill.models import Skill
from strep.vocab import Reference, Relation

ROOT = Path(__file__).resolve().parents[2]
SKILLS = ROOT / "skills"
SIX = sorted(p.name for p in SKILLS.iterdir() if (p / "skill.yaml").is_file())
runner = CliRunner()


def _skill(name: str) -> Skill:
    return load_skill(SKILLS / name).skill


def _kinds(a: Skill, b: Skill) -> set[str]:
    return {c.kind for c in diff_skills(a, b)}


def test_six_skills_exist() -> None:
    assert len(SIX) == 6


@pytest.mark.parametrize("name", SIX)
def test_a_skill_equals_itself(name: str) -> None:
    assert diff_skills(_skill(name), _skill(name)) == []
    result = runner.invoke(app, ["diff", str(SKILLS / name), str(SKILLS / name / "skill.yaml")])
    assert result.exit_code == 0 and "equal" in result.output


@pytest.mark.parametrize(("a", "b"), list(itertools.combinations(SIX, 2)))
def test_pairs_of_skills_differ(a: str, b: str) -> None:
    changes = diff_skills(_skill(a), _skill(b))
    assert any(c.kind == "name" for c in changes)
    result = runner.invoke(app, ["diff", str(SKILLS / a), str(SKILLS / b)])
    assert result.exit_code == 1
    assert "name 'a" in result.output or "name '" in result.output


def test_apple_vs_bottle() -> None:
    changes = {
        c.path: c for c in diff_skills(_skill("apple_placement"), _skill("bottle_placement"))
    }
    assert changes["geometry"].message == "geometry point -> point_normal"
    assert changes["phases[0].name"].message == "phase 'transport' renamed to 'approach'"
    assert changes["phases[place].orientation.mode"].message == (
        "orientation mode free -> axis_constrained"
    )
    assert changes["phases[place].orientation.axis"].message == "axis constraint added"
    assert changes["source.target.normal"].kind == "added"


def test_bottle_vs_bar_renames_the_retain_phase() -> None:
    changes = diff_skills(_skill("bottle_placement"), _skill("bar_tapping"))
    assert any(c.message == "phase 'place' renamed to 'tap'" for c in changes)
    assert "geometry" not in {c.kind for c in changes}


def _rotz(v: list[float], deg: float) -> list[float]:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]


def _rotx(v: list[float], deg: float) -> list[float]:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return [v[0], c * v[1] - s * v[2], s * v[1] + c * v[2]]


def test_edited_copy_reports_numbers() -> None:
    a = _skill("bottle_placement")
    b = a.model_copy(deep=True)
    b.phases[0].frames = [0, 44]
    b.phases[1].frames = [45, 100]
    b.source.target.point = [0.55, 0.11, 0.012]  # 10 mm in y
    b.source.target.normal = _rotx([0, 0, 1], 10.0)
    assert b.phases[1].orientation is not None and b.phases[1].orientation.axis is not None
    b.phases[1].orientation.axis.object_axis = [1.0, 0.0, 0.0]
    b.phases[1].orientation.axis.relation = Relation.perpendicular
    b.source.object_pose.quaternion = [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    b.source.object_pose.position = [0.42, -0.12, 0.105]
    b.version = "1.0.1"
    b.instruction = "Stand the bottle on the plate."
    b.objects.target = "saucer"
    changes = {c.path: c.message for c in diff_skills(a, b)}
    assert (
        changes["phases[approach].frames"] == "window [0, 39] -> [0, 44] (start +0, end +5 frames)"
    )
    assert changes["phases[place].frames"] == "window moved by +5 frames ([40, 95] -> [45, 100])"
    assert changes["source.target.point"] == "target point moved by 10.0 mm"
    assert changes["source.target.normal"] == "target normal rotated by 10.00 deg"
    assert (
        changes["phases[place].orientation.axis.object_axis"] == "object axis rotated by 90.00 deg"
    )
    assert changes["phases[place].orientation.axis.relation"] == (
        "axis relation aligned -> perpendicular"
    )
    assert changes["source.object_pose.quaternion"] == "source object pose rotated by 90.00 deg"
    assert changes["source.object_pose.position"] == "source object pose moved by 10.0 mm"
    assert changes["version"] == "version '1.0.0' -> '1.0.1'"
    assert "instruction" in changes and changes["objects.target"].endswith("'saucer'")


def test_phase_added_removed_and_policies(tmp_path: Path) -> None:
    a = _skill("table_wiping")
    b = a.model_copy(deep=True)
    removed = b.phases.pop(0)
    assert removed.name == "approach"
    b.phases[0].reference = Reference.phase_initial
    b.geometry = "point_normal"
    kinds = _kinds(a, b)
    assert {"phase_removed", "reference", "geometry"} <= kinds
    assert {"phase_added"} <= _kinds(b, a)
    c = a.model_copy(deep=True)
    c.phases[1].name = "scrub"
    c.phases[1].motion = a.phases[1].motion
    assert any(ch.message == "phase 'wipe' renamed to 'scrub'" for ch in diff_skills(a, c))


def test_diff_cli_on_edited_file_and_json(tmp_path: Path) -> None:
    shutil.copytree(SKILLS / "microwave_opening", tmp_path / "m")
    loaded = load_skill(tmp_path / "m")
    assert loaded.skill.source.target.direction is not None
    loaded.skill.source.target.direction = _rotz(_rotx([0, 0, 1], 5.0), 30.0)
    save_skill(loaded)
    result = runner.invoke(
        app, ["diff", str(SKILLS / "microwave_opening"), str(tmp_path / "m"), "--json"]
    )
    assert result.exit_code == 1
    data = json.loads(result.output)
    assert data == [
        {
            "kind": "rotated",
            "path": "source.target.direction",
            "message": "axis direction rotated by 5.00 deg",
            "a": [0.0, 0.0, 1.0],
            "b": loaded.skill.source.target.direction,
        }
    ]


def test_diff_on_an_invalid_skill_is_exit_2() -> None:
    result = runner.invoke(
        app,
        [
            "diff",
            str(SKILLS / "apple_placement"),
            str(Path(__file__).parent / "broken" / "phases_gap.yaml"),
        ],
    )
    assert result.exit_code == 2
    assert "gap after phase 'approach'" in result.output


def test_validate_the_skills_folder() -> None:
    result = runner.invoke(app, ["validate", str(SKILLS)])
    assert result.exit_code == 0, result.output
    assert result.output.count("ok ") == 6


def test_validate_a_binding_and_a_folder_without_skills(tmp_path: Path) -> None:
    scene = Path(__file__).parent / "data" / "scene"
    assert runner.invoke(app, ["validate", str(scene / "deployment.yaml")]).exit_code == 0
    assert runner.invoke(app, ["validate", str(scene)]).exit_code == 0
    empty = runner.invoke(app, ["validate", str(tmp_path)])
    assert empty.exit_code == 2 and "no skill.yaml or deployment.yaml" in empty.output
    missing = runner.invoke(app, ["validate", str(tmp_path / "nope.yaml")])
    assert missing.exit_code == 2 and "no such file" in missing.output


def test_validate_lists_every_bad_file(tmp_path: Path) -> None:
    broken = Path(__file__).parent / "broken"
    result = runner.invoke(
        app,
        [
            "validate",
            str(SKILLS / "apple_placement"),
            str(broken / "phases_gap.yaml"),
            str(broken / "zero_normal.yaml"),
        ],
    )
    assert result.exit_code == 2
    assert "ok " in result.output and "2 invalid files" in result.output


def test_schema_command_writes_then_checks(tmp_path: Path) -> None:
    out = tmp_path / "schemas"
    assert runner.invoke(app, ["schema", "--check", "--dir", str(out)]).exit_code == 1
    assert runner.invoke(app, ["schema", "--dir", str(out)]).exit_code == 0
    assert (out / "skill.schema.json").is_file()
    assert runner.invoke(app, ["schema", "--check", "--dir", str(out)]).exit_code == 0
