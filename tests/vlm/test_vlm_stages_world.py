"""``strep acquire`` + ``strep adapt`` on the six tasks and three reuse cases of the world.

Each case comes from ``strep.world.generate_case`` with its recorded oracle replies. The
skills must pass ``strep validate``, carry the paper's target-geometry labels (Sec. IV.A),
and their grounding and motion must agree with the world's truth; the bindings must
bring the three instruction-reuse cases of Sec. IV.D out of the same skills.

Generated cases are cached across runs (see the ``world_case`` fixture in conftest.py).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from strep.cli import app
from strep.geometry.target import pose_to_matrix
from strep.skill import load_binding, load_skill
from strep.stages.adapt import adapt
from strep.world import REUSES, TASKS, load_truth

#: The labels of paper Sec. IV.A: the target geometry the VLM infers for each task.
PAPER_GEOMETRY = {
    "apple_placement": "point",
    "bottle_placement": "point_normal",
    "bar_tapping": "point_normal",
    "drawer_matching": "full_6D_pose",
    "microwave_opening": "axis",
    "table_wiping": "plane",
}

#: Tolerance [m] on the grounded object frame origin vs the world's visible centroid. For
#: every task the origin must also project into the object's grounding box.
FRAME_TOL = 0.01


def _assert_in_box(scene_dir: Path, point_world: np.ndarray, reply: Path) -> None:
    """The object frame origin projects into the manipulated object's grounding box."""
    import json

    from strep.scene import load_scene

    camera = load_scene(scene_dir).camera
    u, v = camera.project_world(point_world)
    u0, v0, u1, v1 = json.loads(reply.read_text())["grounding"]["manipulated"]["box"]
    assert u0 <= u <= u1 and v0 <= v <= v1, (u, v, (u0, v0, u1, v1))


def _deploy_copy(case: Path, tmp_path: Path) -> Path:
    dest = tmp_path / "deploy"
    shutil.copytree(case / "deploy", dest)
    return dest


def _validate(*paths: Path) -> None:
    result = CliRunner().invoke(app, ["validate", "--strict", *map(str, paths)])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("task", TASKS)
def test_acquire_and_adapt_every_task(task, world_case, skills, tmp_path) -> None:
    case = world_case(task)
    truth = load_truth(case)
    skill_dir = skills(task)
    loaded = load_skill(skill_dir, strict=True)
    skill = loaded.skill
    _validate(skill_dir)

    # the paper's label, the phases of the recorded reply, names from the grounding
    assert skill.geometry == PAPER_GEOMETRY[task] == truth.geometry
    assert skill.name == task
    assert [p.frames for p in skill.phases][-1][1] <= truth.n_frames - 1
    assert skill.objects.manipulated == truth.bodies[truth.source.manipulated].label
    assert skill.instruction == truth.source.instruction
    assert skill.provenance.vlm == "recorded"
    assert set(skill.provenance.prompts) == {"source.j2"}
    assert (skill_dir / "source" / "vlm" / "source.json").is_file()
    # the exact oracle reply passes the checks against the recovered motion untouched
    replied = json.loads((skill_dir / "source" / "vlm" / "source.json").read_text())
    assert [p.frames for p in skill.phases] == [p["frames"] for p in replied["phases"]]
    assert "vlm_checks" not in (skill.provenance.motion or {})

    # grounding and motion agree with the world: object frame T^s(0) and tau^s
    T0 = pose_to_matrix(skill.source.object_pose)
    T0_true = pose_to_matrix(truth.source.object_frame)
    _assert_in_box(case / "source", T0[:3, 3], skill_dir / "source" / "vlm" / "source.json")
    assert np.linalg.norm(T0[:3, 3] - T0_true[:3, 3]) < FRAME_TOL
    with np.load(skill_dir / "trajectory.npz") as npz:
        poses = npz["poses"]
        assert float(npz["fps"]) == pytest.approx(truth.fps)
    assert poses.shape == (truth.n_frames, 4, 4)
    # tau^s moves like the world's object: the rigid motion A_t = T(t) T(0)^-1 (independent
    # of where the frame origin sits) applied to the true centroid, frame by frame
    true = truth.trajectory_array()
    A_est = poses @ np.linalg.inv(poses[0])
    A_true = true @ np.linalg.inv(true[0])
    p0 = np.append(T0_true[:3, 3], 1.0)
    err = np.linalg.norm((A_est @ p0)[:, :3] - (A_true @ p0)[:, :3], axis=1)
    travel = np.linalg.norm((A_true @ p0)[:, :3] - p0[:3], axis=1).max()
    assert np.median(err) < 0.05 * travel + 0.005, (
        f"median motion error {np.median(err):.4f} m (travel {travel:.3f} m)"
    )

    deploy = _deploy_copy(case, tmp_path)
    result = adapt(skill_dir, deploy)
    assert result.path == deploy / "deployment.yaml"
    _validate(result.path)
    binding = load_binding(result.path)
    assert binding.skill.sha256 == loaded.sha256
    assert binding.geometry == skill.geometry
    assert [p.name for p in binding.phases] == [p.name for p in skill.phases]
    assert set(binding.provenance.prompts) == {"deploy.j2", "grasps.j2"}
    Td = pose_to_matrix(binding.object_pose)
    Td_true = pose_to_matrix(truth.deploy.object_frame)
    _assert_in_box(deploy, Td[:3, 3], deploy / "vlm" / "deploy.json")
    assert np.linalg.norm(Td[:3, 3] - Td_true[:3, 3]) < FRAME_TOL + 0.005
    assert len(binding.grasp_candidates) == 2 * len(binding.grasps.proposals)
    for c in binding.grasp_candidates:  # every candidate is either a pose or a reason
        assert (c.pose is not None) if c.feasible else (c.reason is not None)
    feasible = [c for c in binding.grasp_candidates if c.feasible]
    assert feasible, [c.reason for c in binding.grasp_candidates]


def _target_point(target) -> np.ndarray:
    if target.point is not None:
        return np.asarray(target.point)
    if target.origin is not None:
        return np.asarray(target.origin)
    return pose_to_matrix(target.pose)[:3, 3]


@pytest.mark.parametrize("reuse", list(REUSES))
def test_instruction_reuse(reuse, world_case, skills, tmp_path) -> None:
    task = REUSES[reuse]
    case = world_case(task, reuse)
    truth = load_truth(case)
    skill_dir = skills(task)  # the skill of the plain case: the same source scene and video
    skill = load_skill(skill_dir).skill
    assert (case / "source" / "vlm" / "source.json").read_bytes() == (
        skill_dir / "source" / "vlm" / "source.json"
    ).read_bytes(), "the reuse case must share the plain case's source scene"
    deploy = _deploy_copy(case, tmp_path)
    instruction = (deploy / "instruction.txt").read_text(encoding="utf-8").strip()
    assert instruction != skill.instruction
    binding = adapt(skill_dir, deploy).binding
    _validate(deploy / "deployment.yaml")
    assert binding.instruction == instruction
    assert binding.geometry == skill.geometry
    dep_truth = truth.deploy
    if reuse == "lemon":  # manipulated-object selection: the lemon, not the apple
        assert skill.objects.manipulated == "apple"
        assert binding.grounding.manipulated.label == "lemon"
        Td = pose_to_matrix(binding.object_pose)
        Td_true = pose_to_matrix(dep_truth.object_frame)
        assert np.linalg.norm(Td[:3, 3] - Td_true[:3, 3]) < 0.015
    elif reuse == "second_mark":  # interaction-target selection: the mark the text names
        got = _target_point(binding.target)
        want = _target_point(dep_truth.target_geometry)
        assert np.linalg.norm(got[:2] - want[:2]) < 0.03
    else:  # orientation-constraint relaxation: the upright constraint is dropped
        src_modes = {p.name: p.orientation.mode.value for p in skill.phases if p.orientation}
        dep_modes = {p.name: p.orientation.mode.value for p in binding.phases if p.orientation}
        assert "axis_constrained" in src_modes.values()
        assert "axis_constrained" not in dep_modes.values()
        assert dep_modes.keys() == src_modes.keys()
