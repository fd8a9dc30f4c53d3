"""The three methods of the benchmark, run on one synthetic-world case.

- ``strep``: this project (acquire -> adapt -> compile).
- ``novaflow``: a NovaFlow-style re-implementation: the rigid object trajectory recovered
  from the flow, expressed relative to the initial object pose and tracked in full 6D
  at every frame; no phases, no target reference, no constraint relaxation; the same
  optimizer, robot limits and plan assembly as ours, so only the representation differs.
  Its skill is our acquired skill with the phases replaced by one
  ``retain_video / phase_initial / full_tracking`` phase over the same frames.
- ``dream2flow``: a Dream2Flow-style re-implementation: joints optimised to track the
  object's 3D flow particles directly (:mod:`strep.bench.baselines.dream2flow`), object
  rigidly attached from the start, no collision term, no grasp selection.

Every method returns an :class:`~strep.bench.checks.Execution`; the checks are the same
for all. Frames: world = Panda base, metres.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from strep.bench.checks import Execution, execution_from_npz
from strep.errors import PlanInfeasible, StrepError

METHODS = ("strep", "novaflow", "dream2flow")


class MethodFailed(Exception):
    """A method produced no executable plan; the message says why."""


@dataclass(frozen=True)
class CaseDirs:
    """Folders of one prepared case: the world case, its skill and deployment scene."""

    root: Path
    source: Path
    deploy: Path
    skill: Path


def prepare_case(
    root: Path,
    task: str,
    *,
    variant: int,
    demo: int,
    seed: int,
    reuse: str | None,
    tracker: str = "dense",
    depth_model: str | None = None,
) -> CaseDirs:
    """Generate the world case and acquire its skill (recorded oracle replies).

    ``tracker`` / ``depth_model``: the flow's tracker profile and depth error model
    (``strep.world.flow``).
    """
    from strep.stages.acquire import acquire
    from strep.world import generate_case, world_noise

    noise = world_noise(tracker, depth_model)
    generate_case(task, root, variant=variant, demo=demo, seed=seed, reuse=reuse, noise=noise)
    skill = root / "skill"
    acquire(root / "source", skill, force=True)
    return CaseDirs(root=root, source=root / "source", deploy=root / "deploy", skill=skill)


def _scene_copy(case: CaseDirs, method: str) -> Path:
    """A private copy of the deployment scene (each method writes its own binding)."""
    dest = case.root / f"deploy_{method}"
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(case.deploy, dest, ignore=shutil.ignore_patterns("deployment.yaml"))
    return dest


def adapt_scene(case: CaseDirs, method: str) -> Path:
    """Adapt the skill to a private copy of the deployment scene; returns that scene dir."""
    from strep.stages.adapt import adapt

    scene = _scene_copy(case, method)
    adapt(case.skill, scene)
    return scene


def shared_grasp(scene: Path) -> int:
    """The grasp every method gets in protocol I: the first feasible candidate."""
    from strep.skill import load_binding

    binding = load_binding(scene)
    for i, c in enumerate(binding.grasp_candidates):
        if c.feasible and c.pose is not None:
            return i
    raise MethodFailed("grounding found no feasible grasp candidate")


def keep_only_grasp(scene: Path, index: int) -> None:
    """Bypass grasp selection: every candidate but ``index`` is marked as not offered."""
    from strep.skill import load_binding, save_binding

    binding = load_binding(scene)
    for i, c in enumerate(binding.grasp_candidates):
        if i != index:
            c.feasible = False
            c.reason = "not offered: the protocol gives every method the same grasp"
    save_binding(binding, scene)


#: In the benchmark a plan is executed whenever it respects the robot's hard limits (joint
#: limits, velocities, collisions, table); whether it did the task is for the task check
#: to say. The compiler's tracking-error acceptance thresholds are therefore lifted for
#: every method, so no method is failed by our own acceptance test (the Dream2Flow-style
#: planner has none).
EXECUTE_ANYWAY = {
    "tracking_tol_pos_m": 10.0,
    "tracking_tol_axis_deg": 180.0,
    "tracking_tol_full_deg": 180.0,
}


def _compile(skill: Path, scene: Path, out: Path, *, plots: bool = False) -> Execution:
    from strep.stages.compile import compile_skill

    settings = {"plots": plots, "optimizer": dict(EXECUTE_ANYWAY)}
    try:
        compile_skill(skill, scene, out, settings=settings, force=True)
    except PlanInfeasible as exc:
        raise MethodFailed(f"no feasible plan: {exc}") from None
    except StrepError as exc:
        raise MethodFailed(str(exc)) from None
    return execution_from_npz(np.load(out / "trajectory.npz"))


def run_strep(case: CaseDirs, out: Path, *, grasp: int | None, plots: bool = False) -> Execution:
    """Ours: compile the acquired skill (grasp selection unless ``grasp`` is given)."""
    scene = adapt_scene(case, "strep")
    if grasp is not None:
        keep_only_grasp(scene, grasp)
    return _compile(case.skill, scene, out, plots=plots)


def novaflow_skill(case: CaseDirs) -> Path:
    """Our skill with its phases replaced by one full-6D phase_initial tracking phase."""
    from strep.skill import load_skill, save_skill
    from strep.skill.models import OrientationPolicy, Phase
    from strep.vocab import MotionSource, OrientationMode, Reference

    dest = case.root / "skill_novaflow"
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(case.skill, dest)
    loaded = load_skill(dest / "skill.yaml")
    skill = loaded.skill.model_copy(deep=True)
    first, last = skill.phases[0].frames[0], skill.phases[-1].frames[1]
    skill.name = f"{skill.name}_novaflow"
    skill.phases = [
        Phase(
            name="track",
            frames=[first, last],
            motion=MotionSource.retain_video,
            reference=Reference.phase_initial,
            orientation=OrientationPolicy(mode=OrientationMode.full_tracking),
        )
    ]
    (dest / "skill.yaml").unlink()
    save_skill(skill, dest / "skill.yaml")
    return dest


def run_novaflow(case: CaseDirs, out: Path, *, grasp: int | None) -> Execution:
    """NovaFlow-style: full 6D tracking of the recovered trajectory, same optimizer."""
    from strep.skill import load_binding, load_skill, save_binding
    from strep.skill.models import DeployPhase, OrientationPolicy, SkillRef
    from strep.vocab import OrientationMode

    skill_dir = novaflow_skill(case)
    scene = adapt_scene(case, "novaflow")  # grounding and grasps as ours, then rebound
    loaded = load_skill(skill_dir / "skill.yaml")
    binding = load_binding(scene)
    binding.skill = SkillRef(
        name=loaded.skill.name, version=loaded.skill.version, sha256=loaded.sha256
    )
    binding.phases = [
        DeployPhase(name="track", orientation=OrientationPolicy(mode=OrientationMode.full_tracking))
    ]
    save_binding(binding, scene)
    if grasp is not None:
        keep_only_grasp(scene, grasp)
    return _compile(skill_dir, scene, out)


def dream2flow_particles(case: CaseDirs) -> tuple[np.ndarray, np.ndarray, float, list[int]]:
    """Object flow particles in the world frame (T, N, 3), validity (T, N), fps, window.

    Tracks starting inside the object's frame-0 segment; the tracker depth aligned to the
    measured frame-0 depth by one global scale and shift (no per-frame correction).
    """
    from strep.grounding import object_frame
    from strep.motion.flow import load_flow
    from strep.motion.recovery import fit_depth_alignment
    from strep.scene import load_scene
    from strep.skill import load_skill
    from strep.stages.adapt import source_reply_of

    scene = load_scene(case.skill / "source")
    reply = source_reply_of(case.skill)
    frame = object_frame(scene, reply.grounding.manipulated)
    flow = load_flow(case.skill / "source" / "flow.npz")
    H, W = scene.camera.height, scene.camera.width
    uv0 = np.round(flow.uv[0]).astype(int)
    inside = (uv0[:, 0] >= 0) & (uv0[:, 0] < W) & (uv0[:, 1] >= 0) & (uv0[:, 1] < H)
    col, row = np.clip(uv0[:, 0], 0, W - 1), np.clip(uv0[:, 1], 0, H - 1)
    sel = flow.visible[0] & inside & frame.mask[row, col]
    P = flow.points[:, sel].astype(float)
    if not flow.metric:
        z_meas = scene.depth[row[sel], col[sel]]
        ok = z_meas > 0
        s, b = fit_depth_alignment(P[0, ok, 2], z_meas[ok])
        z = P[..., 2]
        P *= np.where(z > 1e-6, (s * z + b) / np.where(z > 1e-6, z, 1.0), 0.0)[..., None]
    Twc = scene.camera.T_wc
    X = P @ Twc[:3, :3].T + Twc[:3, 3]
    skill = load_skill(case.skill / "skill.yaml").skill
    window = [skill.phases[0].frames[0], skill.phases[-1].frames[1]]
    sl = slice(window[0], window[1] + 1)
    return X[sl], flow.visible[sl, :][:, sel], float(flow.fps), window


def run_dream2flow(case: CaseDirs, out: Path, *, grasp: int) -> Execution:
    """Dream2Flow-style: LM over joints tracking the particles, from the shared grasp."""
    from strep.bench.baselines.dream2flow import plan_dream2flow
    from strep.geometry.target import pose_to_matrix
    from strep.optimize.ik import solve_ik_multistart
    from strep.optimize.robot import load_panda, tcp_pose
    from strep.plan.assemble import ApproachInfeasible, TaskMotion, assemble_plan
    from strep.skill import load_binding
    from strep.transfer.reference import ObjectReference, PhaseSpec
    from strep.vocab import MotionSource, OrientationMode

    panda = load_panda()
    scene = adapt_scene(case, "dream2flow")
    binding = load_binding(scene)
    record = binding.grasp_candidates[grasp]
    assert record.pose is not None
    T_grasp = pose_to_matrix(record.pose)
    ik = solve_ik_multistart(panda, T_grasp)
    if not ik.success:
        raise MethodFailed("the shared grasp pose has no IK solution")
    particles, valid, fps, _window = dream2flow_particles(case)
    result = plan_dream2flow(panda, particles, valid, ik.q)
    T_obj0 = pose_to_matrix(binding.object_pose)
    T_tcp_obj = np.linalg.inv(tcp_pose(panda, result.q[0])) @ T_obj0
    motion = TaskMotion(
        q=result.q,
        knot_time_s=result.sample_index / fps,
        knot_sample_index=result.sample_index,
        T_tcp_obj=T_tcp_obj,
    )
    achieved = np.stack([tcp_pose(panda, q) @ T_tcp_obj for q in result.q])
    n = particles.shape[0]
    full = np.repeat(achieved[:1], n, axis=0)
    full[result.sample_index] = achieved
    reference = ObjectReference(
        T_world_obj=full,
        phase=np.zeros(n, dtype=int),
        phases=(PhaseSpec("track", MotionSource.retain_video, OrientationMode.free),),
        fps=fps,
    )
    try:
        plan = assemble_plan(panda, motion, reference, T_obj0)
    except ApproachInfeasible as exc:
        raise MethodFailed(str(exc)) from None
    out.mkdir(parents=True, exist_ok=True)
    ex = Execution(
        t=plan.t,
        q=plan.q,
        T_world_obj=plan.object_achieved,
        grasp_index=plan.grasp_index,
        release_index=plan.release_index,
        phase=plan.phase,
    )
    np.savez(
        out / "trajectory.npz",
        t=plan.t,
        q=plan.q,
        object_achieved=plan.object_achieved,
        grasp_index=plan.grasp_index,
        release_index=plan.release_index,
        phase=plan.phase,
        particle_error_m=result.mean_particle_error_m,
    )
    return ex


def run_method(
    method: str, case: CaseDirs, out: Path, *, grasp: int | None, plots: bool = False
) -> Execution:
    """Run one method on a prepared case; raises :class:`MethodFailed` without a plan."""
    if method == "strep":
        return run_strep(case, out, grasp=grasp, plots=plots)
    if method == "novaflow":
        return run_novaflow(case, out, grasp=grasp)
    if method == "dream2flow":
        if grasp is None:
            raise MethodFailed("the Dream2Flow-style baseline has no grasp selection")
        return run_dream2flow(case, out, grasp=grasp)
    raise ValueError(f"unknown method {method!r}")
