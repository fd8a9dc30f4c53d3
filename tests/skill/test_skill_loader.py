"""Loader, saver and round trip of skill files and bindings (strep.skill)."""

from __future__ import annotations

import io
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from strep.errors import StrepInputError
from strep.skill import (
    LoadedSkill,
    SkillValidationError,
    check_skill,
    load_skill,
    load_skill_bytes,
    save_skill,
    sha256_file,
    skill_dir_files,
)
from strep.skill.models import OrientationPolicy, Phase, Skill
from strep.skill.yamlio import SKILL_MODELINE
from strep.vocab import MotionSource, OrientationMode, Reference, ResidualPolicy

ROOT = Path(__file__).resolve().parents[2]
SKILLS = ROOT / "skills"
HERE = Path(__file__).parent
SIX = [
    "apple_placement",
    "bottle_placement",
    "bar_tapping",
    "drawer_matching",
    "microwave_opening",
    "table_wiping",
]


@pytest.mark.parametrize("name", SIX)
def test_six_skills_load_cleanly(name: str) -> None:
    loaded = load_skill(SKILLS / name)
    assert isinstance(loaded, LoadedSkill)
    assert loaded.skill.name == name
    assert loaded.warnings == []
    assert loaded.path == SKILLS / name / "skill.yaml"
    assert loaded.sha256 == sha256_file(loaded.path)
    first_line = loaded.path.read_text().splitlines()[0]
    assert first_line == SKILL_MODELINE
    assert check_skill(loaded.skill) == []


def test_paper_policies() -> None:
    bottle = load_skill(SKILLS / "bottle_placement").skill
    assert [p.motion for p in bottle.phases] == [MotionSource.transition, MotionSource.retain_video]
    place = bottle.phases[1].orientation
    assert place is not None and place.mode is OrientationMode.axis_constrained
    assert place.axis is not None and place.axis.object_axis == [0, 0, 1]
    assert load_skill(SKILLS / "drawer_matching").skill.geometry == "full_6D_pose"
    apple = load_skill(SKILLS / "apple_placement").skill.phases[1]
    assert apple.reference is Reference.target
    assert apple.orientation is not None and apple.orientation.mode is OrientationMode.free


def test_error_is_a_strep_input_error_listing_every_issue(tmp_path: Path) -> None:
    text = (SKILLS / "bottle_placement" / "skill.yaml").read_text()
    text = text.replace("frames: [40, 95]", "frames: [44, 95]")
    text = text.replace("geometry: point_normal", "geometry: point_normall")
    text = text.replace("normal: [0, 0, 1]", "normal: [0, 0, 0]")
    path = tmp_path / "skill.yaml"
    path.write_text(text)
    with pytest.raises(StrepInputError) as info:
        load_skill(path)
    err = info.value
    assert isinstance(err, SkillValidationError)
    assert len(err.issues) == 3
    lines = str(err).splitlines()
    assert lines[0] == f"{path}: 3 errors"
    assert lines[1].strip().startswith(f"{path}:10:11: geometry: Input should be")
    assert f"{path}:16:13: phases[1].frames: gap after phase 'approach'" in str(err)
    assert "source.target.normal: is a zero vector" in str(err)


def test_unchanged_round_trip_is_byte_identical(tmp_path: Path) -> None:
    for name in SIX:
        loaded = load_skill(SKILLS / name)
        out = tmp_path / name / "skill.yaml"
        digest = save_skill(loaded, out)
        assert out.read_bytes() == (SKILLS / name / "skill.yaml").read_bytes(), name
        assert digest == loaded.sha256


def test_edit_round_trip_matches_golden(tmp_path: Path) -> None:
    """Comments, key order and flow style survive edits made in code."""
    loaded = load_skill(SKILLS / "bottle_placement")
    s = loaded.skill
    s.version = "1.1.0"
    s.phases[1].frames = [40, 90]
    assert s.phases[1].orientation is not None
    s.phases[1].orientation.residual = ResidualPolicy.fixed_from_video
    s.phases.append(
        Phase(
            name="release",
            frames=[91, 95],
            motion=MotionSource.retain_video,
            reference=Reference.phase_initial,
            orientation=OrientationPolicy(mode=OrientationMode.free),
        )
    )
    s.source.target.point = [0.56, 0.10, 0.012]
    s.source.files = {"trajectory.npz": "ab" * 32}
    s.provenance.vlm = "gpt-4o"
    out = tmp_path / "skill.yaml"
    digest = save_skill(loaded, out)
    golden = HERE / "golden" / "bottle_placement_edited.yaml"
    assert out.read_text() == golden.read_text()
    assert digest == sha256_file(out) == loaded.sha256
    assert loaded.path == out
    again = load_skill(out, check_files=False)
    assert again.skill == s


def test_fresh_skill_save_writes_modeline_and_reloads(tmp_path: Path) -> None:
    skill = load_skill(SKILLS / "table_wiping").skill
    fresh = Skill.model_validate(skill.model_dump())
    out = tmp_path / "wipe"
    save_skill(fresh, out)
    text = (out / "skill.yaml").read_text()
    assert text.splitlines()[0] == SKILL_MODELINE
    assert "frames: [0, 34]" in text  # vectors and windows in flow style
    assert load_skill(out).skill == fresh


def test_save_refuses_invalid_skill_and_keeps_old_file(tmp_path: Path) -> None:
    shutil.copytree(SKILLS / "apple_placement", tmp_path / "apple")
    path = tmp_path / "apple" / "skill.yaml"
    before = path.read_bytes()
    loaded = load_skill(path)
    loaded.skill.phases[1].motion = MotionSource.transition  # last phase a transition
    with pytest.raises(SkillValidationError, match="the last phase is a transition"):
        save_skill(loaded, path)
    assert path.read_bytes() == before
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]


def test_format0_is_upgraded_with_warning_and_comments_survive(tmp_path: Path) -> None:
    src = HERE / "data" / "format0_table_wiping.yaml"
    loaded = load_skill(src, check_files=False)
    assert loaded.skill.strep == 1
    assert loaded.skill.phases[1].frames == [35, 129]
    assert any("file format 0 upgraded to 1" in w for w in loaded.warnings)
    out = tmp_path / "skill.yaml"
    save_skill(loaded, out)
    text = out.read_text()
    assert "window:" not in text
    assert "frames: [35, 129]        # back-and-forth strokes" in text
    assert text.count("\nstrep: 1 ") == 1
    assert load_skill(out, check_files=False).warnings == []


def test_near_unit_vectors_are_normalised_with_a_warning() -> None:
    text = (SKILLS / "bottle_placement" / "skill.yaml").read_text()
    text = text.replace("object_axis: [0, 0, 1]", "object_axis: [0, 0.7071, 0.7071]")
    loaded = load_skill_bytes(text, origin="near.yaml")
    axis = loaded.skill.phases[1].orientation.axis  # type: ignore[union-attr]
    assert axis is not None
    assert abs(np.linalg.norm(axis.object_axis) - 1.0) < 1e-12
    assert any(
        w.startswith("near.yaml:22:22: phases[1].orientation.axis.object_axis: norm 0.99999")
        for w in loaded.warnings
    ), loaded.warnings


def test_modeline_missing_is_a_warning() -> None:
    text = (SKILLS / "apple_placement" / "skill.yaml").read_text().split("\n", 1)[1]
    loaded = load_skill_bytes(text, origin="x.yaml")
    assert any("modeline" in w for w in loaded.warnings)


def _npz(poses: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, poses=poses, fps=np.float64(24.0))
    return buf.getvalue()


def _skill_dir(tmp_path: Path, name: str = "bottle_placement") -> Path:
    d = tmp_path / name
    shutil.copytree(SKILLS / name, d)
    return d


def test_skill_dir_files_and_hash_verification(tmp_path: Path) -> None:
    d = _skill_dir(tmp_path)
    (d / "trajectory.npz").write_bytes(_npz(np.tile(np.eye(4), (96, 1, 1))))
    (d / "source" / "vlm").mkdir(parents=True)
    (d / "source" / "rgb.png").write_bytes(b"\x89PNG fake but hashed")
    (d / "source" / "vlm" / "source.json").write_text("{}")
    files = skill_dir_files(d)
    assert list(files) == ["source/rgb.png", "source/vlm/source.json", "trajectory.npz"]
    assert files["trajectory.npz"] == sha256_file(d / "trajectory.npz")
    loaded = load_skill(d)
    loaded.skill.source.files = files
    save_skill(loaded)
    ok = load_skill(d, strict=True)
    assert ok.warnings == []
    (d / "source" / "rgb.png").write_bytes(b"changed")
    with pytest.raises(SkillValidationError, match=r"sha256 mismatch: source/rgb\.png"):
        load_skill(d)
    (d / "source" / "rgb.png").unlink()
    assert any("source/rgb.png is missing" in w for w in load_skill(d).warnings)
    with pytest.raises(SkillValidationError, match=r"source/rgb\.png is missing"):
        load_skill(d, strict=True)


def test_strict_reports_missing_trajectory_and_source(tmp_path: Path) -> None:
    d = _skill_dir(tmp_path)
    assert load_skill(d).warnings == []
    with pytest.raises(SkillValidationError) as info:
        load_skill(d, strict=True)
    text = str(info.value)
    assert "trajectory.npz: missing" in text and "source: source scene directory missing" in text


def test_windows_inside_trajectory(tmp_path: Path) -> None:
    d = _skill_dir(tmp_path)
    (d / "trajectory.npz").write_bytes(_npz(np.tile(np.eye(4), (96, 1, 1))))
    warnings = load_skill(d).warnings
    assert any("trajectory.npz is not hashed" in w for w in warnings)
    (d / "trajectory.npz").write_bytes(_npz(np.tile(np.eye(4), (95, 1, 1))))
    with pytest.raises(SkillValidationError, match=r"ends after the last frame .*95 frames"):
        load_skill(d)


def test_trajectory_reader_agrees_with_numpy(tmp_path: Path) -> None:
    from strep.skill.trajectory import load_trajectory

    path = tmp_path / "t.npz"
    poses = np.tile(np.eye(4), (7, 1, 1))
    np.savez(path, poses=poses, fps=np.float64(30.0))
    got, fps = load_trajectory(path)
    assert got.shape == np.load(path)["poses"].shape and fps == 30.0
    with zipfile.ZipFile(path) as zf:
        assert "poses.npy" in zf.namelist()


def test_setting_a_field_to_none_removes_it(tmp_path: Path) -> None:
    loaded = load_skill(SKILLS / "bottle_placement")
    policy = loaded.skill.phases[1].orientation
    assert policy is not None
    policy.residual = None
    out = tmp_path / "skill.yaml"
    save_skill(loaded, out)
    text = out.read_text()
    assert "residual" not in text
    assert "direction: null" in text  # an explicit null written by a person stays
