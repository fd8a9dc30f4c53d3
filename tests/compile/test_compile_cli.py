"""``strep compile`` behaviour at the edges: determinism, exit codes, keeping good outputs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from compile_support import run_strep

from strep.skill import load_binding, save_binding


@pytest.fixture(scope="module")
def bottle(skills: dict[str, Path], deploy_scenes, tmp_path_factory) -> tuple[Path, Path]:
    """(skill, deploy scene with a fresh binding) of the bottle task, moved configuration."""
    from strep.stages.adapt import adapt

    scene = tmp_path_factory.mktemp("bottle") / "deploy"
    shutil.copytree(deploy_scenes[("bottle_placement", 1)], scene)
    (scene / "deployment.yaml").unlink(missing_ok=True)
    adapt(skills["bottle_placement"], scene)
    return skills["bottle_placement"], scene


def test_same_inputs_give_the_same_files_bit_for_bit(bottle, tmp_path) -> None:
    skill, scene = bottle
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        p = run_strep("compile", str(skill), str(scene), "-o", str(out), "--no-timings", "-q")
        assert p.returncode == 0, p.stderr
    for name in ("trajectory.npz", "trajectory.csv", "joint_trajectory.json", "plan.json"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes(), name
    plan = json.loads((outs[0] / "plan.json").read_text())
    assert plan["timings"] is None and plan["scene"]["adapted"] is False
    assert all(c.get("solve_time_s") is None for c in plan["candidates"])
    assert all(c.get("solve_cpu_s") is None for c in plan["candidates"])


def test_rate_option_sets_the_control_period(bottle, tmp_path) -> None:
    skill, scene = bottle
    out = tmp_path / "out"
    p = run_strep(
        "compile", str(skill), str(scene), "-o", str(out), "--rate", "50", "-q", "--no-plots"
    )
    assert p.returncode == 0, p.stderr
    t = np.load(out / "trajectory.npz")["t"]
    assert np.allclose(np.diff(t), 0.02)
    assert not (out / "plots").exists()


def test_infeasible_exits_1_explains_why_and_keeps_the_good_plan(
    bottle, compiled, tmp_path
) -> None:
    skill, scene = bottle
    out = tmp_path / "out"
    good_run = compiled[("bottle_placement", 1)]
    assert good_run.proc.returncode == 0
    shutil.copytree(good_run.out, out)  # an existing good plan
    good = (out / "trajectory.npz").read_bytes()

    # the same scene, but every grasp candidate moved out of the Panda's reach
    bad_scene = tmp_path / "unreachable"
    shutil.copytree(scene, bad_scene)
    binding = load_binding(bad_scene / "deployment.yaml")
    for cand in binding.grasp_candidates:
        if cand.pose is not None:
            cand.pose.position = [2.5, 0.0, 0.4]
    save_binding(binding, bad_scene / "deployment.yaml")

    p = run_strep("compile", str(skill), str(bad_scene), "-o", str(out), "--json")
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr and "no feasible plan" in p.stderr
    summary = json.loads(p.stdout)
    assert summary["status"] == "infeasible" and summary["chosen"] is None
    # the good plan is untouched; the explanation is beside it
    assert (out / "trajectory.npz").read_bytes() == good
    assert json.loads((out / "plan.json").read_text())["status"] == "ok"
    why = json.loads((tmp_path / "out.infeasible" / "plan.json").read_text())
    assert why["status"] == "infeasible" and why["feasible"] is False and why["chosen"] is None
    optimized = [c for c in why["candidates"] if c["optimized"]]
    assert optimized and all(not c["feasible"] and c["violations"] for c in optimized)
    assert why["reasons"] and not (tmp_path / "out.infeasible" / "trajectory.npz").exists()

    # into a fresh directory, the explanation goes to OUT_DIR itself
    fresh = tmp_path / "fresh"
    p = run_strep("compile", str(skill), str(bad_scene), "-o", str(fresh), "-q")
    assert p.returncode == 1
    assert json.loads((fresh / "plan.json").read_text())["status"] == "infeasible"


def test_bad_input_exits_2_without_traceback_and_writes_nothing(bottle, tmp_path) -> None:
    skill, scene = bottle
    out = tmp_path / "out"
    p = run_strep("compile", str(tmp_path / "no_such_skill"), str(scene), "-o", str(out))
    assert p.returncode == 2 and "Traceback" not in p.stderr and "error:" in p.stderr
    assert not out.exists()

    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me")
    p = run_strep("compile", str(skill), str(scene), "-o", str(precious), "-q")
    assert p.returncode == 2 and "--force" in p.stderr
    assert sorted(x.name for x in precious.iterdir()) == ["notes.txt"]

    p = run_strep("compile", str(skill), str(scene), "-o", str(out), "--rate", "0")
    assert p.returncode == 2 and not out.exists()

    broken = tmp_path / "broken_scene"
    shutil.copytree(scene, broken)
    (broken / "deployment.yaml").write_text("strep: 1\nskill: [not, a, mapping]\n")
    p = run_strep("compile", str(skill), str(broken), "-o", str(out), "-q")
    assert p.returncode == 2 and "deployment.yaml" in p.stderr and "Traceback" not in p.stderr
    assert not out.exists()


def test_view_builds_the_replay_of_a_compiled_plan(compiled) -> None:
    pytest.importorskip("viser")
    import socket

    from strep.plan.viewer import build_viewer

    run = compiled[("bottle_placement", 1)]
    assert run.proc.returncode == 0
    out = run.out
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    viewer = build_viewer(out, host="127.0.0.1", port=port)
    try:
        z = np.load(out / "trajectory.npz")
        assert z["object_points"].shape[1] == 3 and z["object_points"].shape[0] > 50
        k = int(z["release_index"]) - 1
        viewer.show(k)
        assert np.allclose(viewer._object.position, z["object_achieved"][k][:3, 3])
    finally:
        viewer.stop()


def test_unknown_optimizer_setting_exits_2_naming_the_key(bottle, tmp_path) -> None:
    skill, scene = bottle
    manifest = tmp_path / "batch.yaml"
    manifest.write_text(
        f"strep: 1\nskills: [{skill}]\nscenes: [{scene}]\n"
        "settings: {optimizer: {lambda_pp: 1}}\n"
    )
    p = run_strep("batch", str(manifest), "-o", str(tmp_path / "out"))
    assert p.returncode == 2, p.stderr
    assert "lambda_pp" in p.stderr + p.stdout and "Traceback" not in p.stderr
    assert "did you mean 'lambda_p'" in " ".join((p.stderr + p.stdout).split())
