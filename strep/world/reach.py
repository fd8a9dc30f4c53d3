"""A world case for a chosen robot (``strep world --robot NAME``): scale and reach.

The world's tasks are laid out for the Panda (objects for its 80 mm jaws, layouts
0.4-0.65 m from the base). An arm whose description sets ``world_scale`` s < 1 (the
SO-101: 35 mm jaws, ~0.3 m reach) gets the same case scaled uniformly by s about the base
origin: every length of the world — bodies, layout, demonstration, camera position — is
multiplied by s. A pinhole camera sees a uniformly scaled scene about a uniformly
scaled camera position in exactly the same image, only depth scales, so the scaled case
is the generated one with (per scene) the camera translation and ``depth_scale`` of
``camera.yaml`` times s and the 3D points of ``flow.npz`` times s; RGB images, VLM
replies (pixel cues) and the video keyframes are unchanged. ``truth.json`` stays in the
unscaled world's metres, with ``axes.world_scale = s`` recorded: the bench's task checks
have absolute tolerances (cm) and are not rescaled (docs/robots.md).

Then every task body's starting position (manipulated object and target, source and
deployment layouts) must lie within the robot's ``reach_m`` horizontally from the base:
a case out of reach is refused (exit 2) naming the body and its distance.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from strep.errors import StrepInputError

#: scene files whose lengths scale (the rest are images and pixel-space replies)
CAMERA_FILE = "camera.yaml"
FLOW_FILE = "flow.npz"


def world_scale(robot: str) -> float:
    """The robot description's ``world_scale`` (1.0 for the Panda-sized arms)."""
    from strep.robots.description import load_description

    return float(load_description(robot).world_scale)


def scale_camera_file(path: Path, s: float) -> None:
    """``camera.yaml`` of a world scaled by s: translation and depth_scale times s."""
    from ruamel.yaml import YAML

    from strep.scene.io import load_camera

    cam = load_camera(path)
    T = np.array(cam.T_world_camera, dtype=float)
    T[:3, 3] *= s
    scaled = cam.model_copy(
        update={"T_world_camera": T.tolist(), "depth_scale": cam.depth_scale * s}
    )
    yaml = YAML()
    yaml.default_flow_style = None
    with path.open("w", encoding="utf-8") as fh:
        yaml.dump(scaled.model_dump(), fh)


def scale_flow_file(path: Path, s: float) -> None:
    """``flow.npz`` of a world scaled by s: its 3D ``points`` times s (pixels unchanged)."""
    from strep.world.case import save_npz

    with np.load(path) as data:
        arrays = {k: np.array(data[k]) for k in data.files}
    arrays["points"] = (arrays["points"] * np.float32(s)).astype(arrays["points"].dtype)
    save_npz(path, arrays)


def scale_case(case_dir: Path, s: float) -> None:
    """Scale the generated case in ``case_dir`` by s about the base (module docstring)."""
    if s == 1.0:
        return
    for scene in ("source", "deploy"):
        scale_camera_file(case_dir / scene / CAMERA_FILE, s)
    if (case_dir / "source" / "depth_frames").exists():
        raise StrepInputError("--robot with a world scale: --video/--flow tracked are not scaled")
    scale_flow_file(case_dir / "source" / FLOW_FILE, s)
    truth_path = case_dir / "truth.json"
    truth = json.loads(truth_path.read_text(encoding="utf-8"))
    truth.setdefault("axes", {})["world_scale"] = s
    truth_path.write_text(json.dumps(truth, indent=1) + "\n", encoding="utf-8")


def reach_problems(truth: Any, robot: str, s: float) -> list[str]:
    """Task bodies whose start lies beyond the robot's reach (scaled world), in words."""
    from strep.robots.description import load_description

    desc = load_description(robot)
    out = []
    for scene_name in ("source", "deploy"):
        scene = getattr(truth, scene_name)
        for body in (scene.manipulated, scene.target):
            p = np.asarray(scene.poses[body].position, dtype=float) * s
            d = float(np.hypot(p[0], p[1]))
            if d > desc.reach_m:
                out.append(
                    f"{scene_name}: the {body} is {d:.2f} m from the {desc.name}'s base, beyond "
                    f"its {desc.reach_m:.2f} m reach"
                )
    return out


def fit_case_to_robot(case_dir: Path, truth: Any, robot: str) -> None:
    """Scale the case for ``robot`` and check its task bodies are within reach (exit 2)."""
    s = world_scale(robot)
    problems = reach_problems(truth, robot, s)
    if problems:
        raise StrepInputError(f"{truth.task} for {robot}: " + "; ".join(problems))
    scale_case(case_dir, s)


# ------------------------------------------------------------------ the arm's wrist reach

#: how far the deployment layout may be moved towards the base, in steps, m
SHIFT_STEP_M = 0.02
MAX_SHIFT_M = 0.12
#: frames of the retained task motion whose TCP poses are tested (besides the grasp)
N_MOTION_POSES = 12


def nominal_tcp_poses(spec: Any, src: Any, demo_run: Any, dep: Any, grasp: Any) -> np.ndarray:
    """TCP poses (K, 4, 4) the robot must reach in the deployment scene, world frame:
    the ``grasp`` proposal (a :class:`~strep.world.tasks.base.GraspSpec`) on the object at
    rest, then the demonstration's retained phases (grasp to release) carried to the
    deployment's target (``T_dep_target T_src_target^-1 T_world_body(t) T_body_tcp``),
    as the compiled skill re-targets them."""
    from strep.vocab import MotionSource

    T_body_tcp = np.asarray(grasp.T_body_tcp, dtype=float)
    M = dep.poses[dep.target] @ np.linalg.inv(src.poses[src.target])
    retained = {p.name for p in spec.phase_policies() if p.motion == MotionSource.retain_video}
    g, r = demo_run.grasp_frame, demo_run.release_frame
    frames = [
        t
        for name, a, b in demo_run.phases
        if name in retained
        for t in range(max(a, g), min(b, r) + 1)
    ]
    pick = np.unique(np.linspace(0, len(frames) - 1, N_MOTION_POSES).round().astype(int))
    poses = [dep.poses[dep.manipulated] @ T_body_tcp]
    poses += [M @ demo_run.T_world_body[frames[i]] @ T_body_tcp for i in pick] if frames else []
    return np.stack(poses)


def flange_point(robot: Any, T_world_tcp: np.ndarray) -> np.ndarray:
    """The arm's flange (the last arm joint's origin) when its TCP is at ``T_world_tcp``:
    the gripper length back from the TCP (a constant offset in the TCP frame), world."""
    import pinocchio as pin

    from strep.optimize.robot import tcp_pose

    d = robot.new_data()
    pin.forwardKinematics(robot.model, d, robot.q_ready)
    T_tcp = tcp_pose(robot, robot.q_ready, d)
    p_last = d.oMi[robot.model.njoints - 1].translation
    offset = np.linalg.inv(T_tcp) @ np.r_[p_last, 1.0]
    return (T_world_tcp @ offset)[:3]


def first_unreachable(robot: Any, poses: np.ndarray) -> str | None:
    """None when the arm's IK reaches every TCP pose of ``poses`` (K, 4, 4), else which
    pose is not reached and where its flange is, in words."""
    from strep.optimize.ik import default_seeds

    seeds = default_seeds(robot)
    tests = [(0, T) for T in grasp_margin_poses(poses[0])] + list(enumerate(poses))[1:]
    for i, T in tests:
        res = _reach_one(robot, T, seeds)
        if not res.success:
            f = flange_point(robot, T)
            tilt = _angle_deg(T[:3, 2], poses[0][:3, 2]) if i == 0 else 0.0
            what = (
                f"the grasp (its approach tilted {tilt:.0f} deg)"
                if i == 0 and tilt > 0.5
                else "the grasp"
                if i == 0
                else f"task-motion pose {i}/{len(poses) - 1}"
            )
            return (
                f"{what}: no IK solution (closest {res.position_error_m * 1000:.0f} mm / "
                f"{np.degrees(res.rotation_error_rad):.1f} deg away); TCP at "
                f"{np.round(T[:3, 3], 3).tolist()} m, flange at {np.round(f, 3).tolist()} m "
                f"({np.hypot(f[0], f[1]):.2f} m out)"
            )
        seeds = [res.q, *default_seeds(robot)]
    return None


#: the grasp must stay reachable with its approach tilted this much about the TCP x and
#: y axes, deg: grounding's approach comes out this far off the nominal one (the
#: microwave handle's grasp on variant 1: 10.6 deg, docs/robots.md)
GRASP_TILT_DEG = 12.0


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


def grasp_margin_poses(T: np.ndarray) -> list[np.ndarray]:
    """The grasp TCP pose ``T`` and it tilted by +-GRASP_TILT_DEG about its x and y axes."""
    from scipy.spatial.transform import Rotation

    out = [T]
    for axis in ("x", "y"):
        for sign in (-1.0, 1.0):
            Tt = T.copy()
            Tt[:3, :3] = (
                T[:3, :3]
                @ Rotation.from_euler(axis, sign * GRASP_TILT_DEG, degrees=True).as_matrix()
            )
            out.append(Tt)
    return out


#: turns of a TCP pose about its approach tried, deg: the jaws are symmetric (compile
#: tries each grasp flipped too)
APPROACH_TURNS_DEG = (0, 180)


def _reach_one(robot: Any, T: np.ndarray, seeds: list[np.ndarray]) -> Any:
    """IK of ``T`` or of it turned about its approach (the first success, else the closest)."""
    from scipy.spatial.transform import Rotation

    from strep.optimize.ik import solve_ik_multistart

    best = None
    for deg in APPROACH_TURNS_DEG:
        Tt = T.copy()
        Tt[:3, :3] = T[:3, :3] @ Rotation.from_euler("z", deg, degrees=True).as_matrix()
        res = solve_ik_multistart(robot, Tt, seeds)
        if res.success:
            return res
        best = res if best is None or res.position_error_m < best.position_error_m else best
    return best
