"""generate_case end to end: files, replies, truth, determinism, bad arguments."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from strep.errors import StrepInputError
from strep.scene import load_scene
from strep.skill.models import DeployReply, GraspReply, SourceReply
from strep.world import TASKS, WorldCase, generate_case, load_truth


def test_tasks_are_the_papers_six() -> None:
    assert TASKS == (
        "apple_placement",
        "bottle_placement",
        "bar_tapping",
        "drawer_matching",
        "microwave_opening",
        "table_wiping",
    )


def test_scene_files_follow_the_spec(bottle_case: WorldCase) -> None:
    src, dep = bottle_case.source, bottle_case.deploy
    for name in ("rgb.png", "depth.png", "camera.yaml", "instruction.txt", "flow.npz"):
        assert (src / name).is_file(), name
    for name in ("rgb.png", "depth.png", "camera.yaml", "instruction.txt"):
        assert (dep / name).is_file(), name
    assert not (src / "truth.json").exists() and not (dep / "truth.json").exists()
    frames = sorted((src / "frames").glob("*.png"))
    assert 8 <= len(frames) <= 12
    assert frames[0].name == "000000.png"
    assert (src / "frames" / "000000.png").read_bytes() == (src / "rgb.png").read_bytes()
    scene = load_scene(src)
    assert scene.rgb.shape == (480, 640, 3) and scene.camera.fx == pytest.approx(605, abs=5)
    assert scene.instruction == "Place the bottle upright on the plate."
    with np.load(src / "flow.npz") as f:
        T, P = f["visible"].shape
        assert f["uv"].shape == (T, P, 2) and f["uv"].dtype == np.float32
        assert f["points"].shape == (T, P, 3) and f["points"].dtype == np.float32
        assert f["visible"].dtype == bool
        assert 15 <= float(f["fps"]) <= 30 and not bool(f["metric"])
        assert 60 <= T <= 150
    assert int(frames[-1].stem) == T - 1


def test_replies_validate(bottle_case: WorldCase) -> None:
    src = SourceReply.model_validate_json((bottle_case.source / "vlm/source.json").read_text())
    dep = DeployReply.model_validate_json((bottle_case.deploy / "vlm/deploy.json").read_text())
    grasps = GraspReply.model_validate_json((bottle_case.deploy / "vlm/grasps.json").read_text())
    assert src.geometry == "point_normal" == dep.geometry
    assert [p.name for p in src.phases] == ["approach", "place"] == [p.name for p in dep.phases]
    place = src.phases[1]
    assert place.motion.value == "retain_video" and place.reference is not None
    assert place.orientation is not None and place.orientation.axis is not None
    assert place.orientation.axis.object_axis == [0, 0, 1]
    assert place.orientation.axis.relation.value == "aligned"
    assert place.orientation.residual is not None and place.orientation.residual.value == "free"
    assert src.grounding.target.surface is not None and len(src.grounding.target.surface) >= 6
    assert len(grasps.proposals) == 3
    truth = load_truth(bottle_case.root)
    assert [p.frames for p in src.phases] == [p.frames for p in truth.phases]


def test_truth_is_consistent(bottle_case: WorldCase) -> None:
    truth = load_truth(bottle_case.root)
    T = truth.trajectory_array()
    assert T.shape == (truth.n_frames, 4, 4)
    # SPEC object frame: origin at the visible centroid, world axes, at source frame 0
    np.testing.assert_allclose(T[0, :3, 3], truth.source.visible_centroid, atol=1e-6)
    np.testing.assert_allclose(T[0, :3, :3], np.eye(3), atol=1e-9)
    # phases contiguous over the whole video
    frames = [p.frames for p in truth.phases]
    assert frames[0][0] == 0 and frames[-1][1] == truth.n_frames - 1
    assert all(a[1] + 1 == b[0] for a, b in itertools.pairwise(frames))
    # the bottle ends upright on the plate, inside its rim
    plate = np.asarray(truth.source.success["plate_center"])
    body_end = truth.body_trajectory_array()[-1]
    assert np.linalg.norm(body_end[:2, 3] - plate[:2]) < 0.03
    assert body_end[2, 3] == pytest.approx(plate[2], abs=2e-3)
    assert body_end[2, 2] > np.cos(np.deg2rad(2))
    # deployment object frame is the source offset carried by the deployment body pose
    Td = truth.pose("bottle", "deploy") @ np.asarray(_pose(truth.T_body_obj))
    np.testing.assert_allclose(Td, truth.object_frame("deploy"), atol=1e-6)
    assert {g.quality for g in truth.grasps} == {"good", "ok", "poor"}
    meshes = truth.body_meshes("bottle")
    assert len(meshes) == len(truth.bodies["bottle"].parts)


def _pose(p: object) -> np.ndarray:
    from strep.geometry.target import pose_to_matrix

    return pose_to_matrix(p)  # type: ignore[arg-type]


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_same_seed_same_bytes(bottle_case: WorldCase, tmp_path: Path) -> None:
    again = generate_case("bottle_placement", tmp_path / "again", variant=2)
    a, b = _tree(bottle_case.root), _tree(again.root)
    assert a.keys() == b.keys()
    different = [k for k in a if a[k] != b[k]]
    assert different == []


def test_variant_zero_resets_and_seeds_change_the_demo() -> None:
    from strep.world.tasks import TASK_DEFS

    for name, task in TASK_DEFS.items():
        src, dep = task.layout(0), task.layout(0, deploy=True)
        assert src.poses.keys() == dep.poses.keys()
        assert all(np.array_equal(src.poses[k], dep.poses[k]) for k in src.poses), name
        moved = task.layout(1, deploy=True)
        assert not np.allclose(moved.poses[src.manipulated], src.poses[src.manipulated]), name
        a = task.demo(src, 0, np.random.default_rng(0)).T_world_body
        b = task.demo(src, 0, np.random.default_rng(1)).T_world_body
        assert a.shape != b.shape or not np.allclose(a, b), name  # another human motion
        c = task.demo(src, 0, np.random.default_rng(0)).T_world_body
        np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"task": "juggling"}, "unknown task"),
        ({"task": "bottle_placement", "variant": 6}, "variant"),
        ({"task": "bottle_placement", "demo": -1}, "demo"),
        ({"task": "bottle_placement", "reuse": "lemon"}, "belongs to task apple_placement"),
        ({"task": "table_wiping", "reuse": "third_mark"}, "unknown reuse"),
    ],
)
def test_bad_arguments(kwargs: dict, match: str, tmp_path: Path) -> None:
    task = kwargs.pop("task")
    with pytest.raises(StrepInputError, match=match):
        generate_case(task, tmp_path / "x", **kwargs)
    assert not (tmp_path / "x").exists()


def test_truth_json_is_plain_json(bottle_case: WorldCase) -> None:
    data = json.loads(bottle_case.truth_path.read_text())
    assert data["task"] == "bottle_placement" and data["variant"] == 2


def test_load_truth_rejects_bad_files(tmp_path: Path) -> None:
    with pytest.raises(StrepInputError, match="cannot read truth file"):
        load_truth(tmp_path)
    (tmp_path / "truth.json").write_text('{"task": "bottle_placement"}')
    with pytest.raises(StrepInputError, match="not a world truth file"):
        load_truth(tmp_path)


def test_regenerating_replaces_the_case_whole(tmp_path: Path) -> None:
    from strep.world import WorldNoise

    out = tmp_path / "case"
    (out / "source" / "frames").mkdir(parents=True)
    (out / "source" / "frames" / "999999.png").write_bytes(b"stale")
    case = generate_case("drawer_matching", out, noise=WorldNoise.clean())
    assert not (out / "source" / "frames" / "999999.png").exists()
    assert case.source == out / "source" and (out / "truth.json").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["case"]  # no temporary left behind


def test_every_demonstration_has_the_papers_phase_structure() -> None:
    from strep.world.case import _rng
    from strep.world.tasks import TASK_DEFS

    for name, task in TASK_DEFS.items():
        lay = task.layout(0)
        policies = task.phase_policies()
        for demo in range(5):
            d = task.demo(lay, demo, _rng(0, TASKS.index(name), 1, demo))
            assert 15 <= d.fps <= 30 and 60 <= d.n_frames <= 150, (name, demo, d.n_frames)
            assert [p[0] for p in d.phases] == [p.name for p in policies]
            assert d.phases[0][1] == 0 and d.phases[-1][2] == d.n_frames - 1
            assert all(a[2] + 1 == b[1] for a, b in itertools.pairwise(d.phases))
            assert 0 < d.grasp_frame < d.release_frame < d.n_frames - 1
            # the object rests until the hand has it
            assert np.allclose(d.T_world_body[: d.grasp_frame + 1], d.T_world_body[0])
