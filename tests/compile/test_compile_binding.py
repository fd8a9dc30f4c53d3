"""Where compile's deployment binding comes from and goes: never into the input scene.

A compile without a binding in the scene adapts in memory and keeps the binding in its
output; a recompile into the same output reuses it while the scene content is the same,
and adapts again when it changed. ``strep plot OUT`` draws the pictures afterwards.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from compile_support import run_strep

from strep.stages.compile import CompileSettings, compile_skill, scene_digest

NO_PLOTS = CompileSettings(plots=False, record_timings=False)


def _snapshot(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


@pytest.fixture
def scene(deploy_scenes: dict[tuple[str, int], Path], tmp_path: Path) -> Path:
    dst = tmp_path / "scene"
    shutil.copytree(deploy_scenes[("bottle_placement", 1)], dst)
    (dst / "deployment.yaml").unlink(missing_ok=True)
    return dst


def test_bind_returns_the_binding_and_writes_nothing(skills, scene) -> None:
    from strep.stages.adapt import bind

    before = _snapshot(scene)
    result = bind(skills["bottle_placement"], scene)
    assert result.path is None and result.binding.skill.name == "bottle_placement"
    assert _snapshot(scene) == before


def test_compile_keeps_the_binding_in_its_output_and_reuses_it(skills, scene, tmp_path) -> None:
    skill = skills["bottle_placement"]
    before = _snapshot(scene)
    out = tmp_path / "out"
    first = compile_skill(skill, scene, out, settings=NO_PLOTS)
    assert first.adapted and _snapshot(scene) == before  # nothing written into the scene
    rec = json.loads((out / "plan.json").read_text())
    assert rec["scene"]["binding_origin"] == "adapt"
    assert rec["scene"]["scene_sha256"] == scene_digest(scene)
    plan_bytes = (out / "trajectory.npz").read_bytes()

    again = compile_skill(skill, scene, out, settings=NO_PLOTS)
    rec = json.loads((out / "plan.json").read_text())
    assert not again.adapted and rec["scene"]["binding_origin"] == "output"
    assert rec["grounding"]["reused"] is True  # same scene content and binding bytes
    assert (out / "trajectory.npz").read_bytes() == plan_bytes

    # other scene content (here only the instruction file's bytes): adapt runs again
    (scene / "instruction.txt").write_text((scene / "instruction.txt").read_text() + "\n")
    third = compile_skill(skill, scene, out, settings=NO_PLOTS)
    rec = json.loads((out / "plan.json").read_text())
    assert third.adapted and rec["scene"]["binding_origin"] == "adapt"
    assert rec["grounding"]["reused"] is False
    assert not (scene / "deployment.yaml").exists()


def test_a_binding_in_the_scene_wins_and_is_copied_verbatim(skills, scene, tmp_path) -> None:
    from strep.stages.adapt import adapt

    adapt(skills["bottle_placement"], scene)
    out = tmp_path / "out"
    report = compile_skill(skills["bottle_placement"], scene, out, settings=NO_PLOTS)
    rec = json.loads((out / "plan.json").read_text())
    assert not report.adapted and rec["scene"]["binding_origin"] == "scene"
    assert (out / "deployment.yaml").read_bytes() == (scene / "deployment.yaml").read_bytes()


def test_strep_plot_draws_the_pictures_of_an_output(skills, scene, tmp_path) -> None:
    out = tmp_path / "out"
    compile_skill(skills["bottle_placement"], scene, out, settings=NO_PLOTS)
    assert not (out / "plots").exists()
    proc = run_strep("plot", str(out))
    assert proc.returncode == 0, proc.stderr
    assert {p.name for p in (out / "plots").iterdir()} == {
        "grasp.png",
        "object_path.png",
        "joints.png",
        "tracking.png",
    }
    assert "plots:" in proc.stderr and "warning" not in proc.stderr
    bad = run_strep("plot", str(tmp_path / "nothing"))
    assert bad.returncode == 2 and "not a compile output" in bad.stderr
