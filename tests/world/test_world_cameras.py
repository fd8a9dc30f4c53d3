"""Sampled camera mounts (strep.world.cameras): plausible, and they always see the scene.

The acceptance test inside ``sample_camera`` ray-casts a quarter-resolution image; the
property test here checks its promise independently, on the full renderer: in the
image of every sampled camera the manipulated object and the target are sizeable, not
cut by the image border, and the target cue points are in the image, over random seeds,
tasks and (sampled) layouts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from strep.errors import StrepInputError
from strep.world import ALL_TASKS, generate_case, load_truth
from strep.world.cameras import (
    DISTANCE_M,
    ELEVATION_DEG,
    MIN_OBJECT_PX,
    ROBOT_CLEARANCE_M,
    sample_camera,
    visibility,
)
from strep.world.render import default_camera, render
from strep.world.tasks import ALL_TASK_DEFS


def test_the_default_camera_passes_the_acceptance_test_on_every_fixed_layout() -> None:
    cam = default_camera()
    for name, task in ALL_TASK_DEFS.items():
        for v in range(len(task.configs)):
            vis = visibility(task, task.layout(v, deploy=v > 0), cam)
            assert vis.ok, f"{name} v{v}: {vis.why_not()}"


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    task=st.sampled_from(ALL_TASKS),
    sampled_layout=st.booleans(),
)
def test_a_sampled_camera_sees_the_objects(seed: int, task: str, sampled_layout: bool) -> None:
    spec = ALL_TASK_DEFS[task]
    rng = np.random.default_rng(seed)
    if sampled_layout:
        spec = spec.with_configs({1: spec.sample_config(rng)})
    layout = spec.layout(1, deploy=True)
    camera, mount, _ = sample_camera(spec, layout, rng)

    # a mount a person could set up: in range, in front of the wall, clear of the robot
    eye = camera.T_wc[:3, 3]
    assert eye[0] >= -0.25 and np.hypot(eye[0], eye[1]) >= ROBOT_CLEARANCE_M
    assert DISTANCE_M[0] <= mount.distance_m <= DISTANCE_M[1]
    assert ELEVATION_DEG[0] <= mount.elevation_deg <= ELEVATION_DEG[1]
    assert abs(camera.T_wc[2, 0]) < 1e-9  # roll-free: the image x axis is level

    frame = render(camera, layout.bodies, layout.pose_list())
    for name, least in ((layout.manipulated, MIN_OBJECT_PX * 0.8), (layout.cues.body, 1000)):
        m = frame.label == layout.index(name)
        assert m.sum() >= least, f"{task}: {name} covers {m.sum()} px"
        if name != "table":
            assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any()), name
    cues = layout.cues
    for p in [cues.point, cues.origin] + ([] if cues.along is None else list(cues.along)):
        if p is None:
            continue
        uv = camera.project_world(np.asarray(p, float))
        assert 0 <= uv[0] < camera.width and 0 <= uv[1] < camera.height


def test_random_camera_and_poses_are_recorded_and_deterministic(tmp_path: Path) -> None:
    a = generate_case(
        "bar_tapping", tmp_path / "a", variant=2, seed=7, camera="random", poses="random"
    )
    axes = a.truth.axes
    assert axes["camera"] == "random" and axes["poses"] == "random"
    assert set(axes) >= {"source_mount", "deploy_mount", "configs"}
    src_cam = (a.source / "camera.yaml").read_text()
    dep_cam = (a.deploy / "camera.yaml").read_text()
    assert src_cam != dep_cam
    # the source scene depends on (seed, task, demo) only: another variant, same source
    b = generate_case(
        "bar_tapping", tmp_path / "b", variant=4, seed=7, camera="random", poses="random"
    )
    for name in ("camera.yaml", "rgb.png", "flow.npz", "vlm/source.json"):
        assert (a.source / name).read_bytes() == (b.source / name).read_bytes(), name
    assert (a.deploy / "rgb.png").read_bytes() != (b.deploy / "rgb.png").read_bytes()
    t = load_truth(b.root)
    assert t.axes["configs"]["source"] == axes["configs"]["source"]
    assert t.axes["configs"]["deploy"] != axes["configs"]["deploy"]


def test_bad_camera_or_poses_argument_is_a_clear_input_error(tmp_path: Path) -> None:
    with pytest.raises(StrepInputError, match="unknown camera 'fisheye'"):
        generate_case("bar_tapping", tmp_path / "x", camera="fisheye")
    with pytest.raises(StrepInputError, match="unknown poses 'wild'"):
        generate_case("bar_tapping", tmp_path / "x", poses="wild")
    assert not (tmp_path / "x").exists()


def test_a_mount_seeing_the_cue_face_edge_on_is_rejected() -> None:
    """Generalization trial #4's former source mount: the microwave door's front, where the
    hinge cue is drawn, seen at |cos incidence| 0.18 (the sensor drops 85 % of readings
    below 0.2); its hinge cue lifted 2-6 cm toward the camera and the skill's hinge came
    out 8.5 deg / 5 cm off. The acceptance test now says why it refuses the mount."""
    from strep.world.cameras import Mount

    spec = ALL_TASK_DEFS["microwave_opening"]
    layout = spec.with_configs({0: (0.5383, 0.2502, -1.5002)}).layout(0)
    mount = Mount(
        -29.932131652768035, 58.34779101628548, 1.251772234407001, (0.47437, 0.33241, 0.11981)
    )
    vis = visibility(spec, layout, mount.camera())
    assert not vis.ok
    assert any("hinge cue" in p and "grazing" in p for p in vis.unseen_points), vis.why_not()
    # the same door seen from in front of it passes
    front = Mount(-86.0, 40.0, 1.0, (0.47437, 0.33241, 0.11981))
    assert visibility(spec, layout, front.camera()).ok
