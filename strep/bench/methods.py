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
from typing import TYPE_CHECKING

import numpy as np

from strep.bench.checks import Execution, execution_from_npz
from strep.errors import PlanInfeasible, StrepError

if TYPE_CHECKING:
    from strep.bench.baselines.dream2flow import Dream2FlowResult
    from strep.optimize.robot import PandaModel
    from strep.plan.assemble import Plan, TaskMotion
    from strep.skill.models import DeploymentBinding
    from strep.transfer.reference import ObjectReference

METHODS = ("strep", "novaflow", "dream2flow")


class MethodFailed(Exception):
    """A method produced no executable plan; the message says why.

    ``failure``: ``planning`` (no task motion), ``approach`` or ``retreat`` (a task motion
    was found, the line into or out of the grasp was not); ``info`` what the method chose.
    """

    def __init__(
        self, message: str, *, failure: str | None = None, info: dict | None = None
    ) -> None:
        super().__init__(message)
        self.failure = failure if failure is not None else classify_failure(message)
        self.info = dict(info or {})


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
    vlm_level: str = "exact",
    flow: str = "synthetic",
) -> CaseDirs:
    """Generate the world case and acquire its skill (recorded oracle replies).

    ``tracker`` / ``depth_model``: the flow's tracker profile and depth error model
    (``strep.world.flow``); ``vlm_level``: the oracle's errors
    (:data:`strep.world.vlm_errors.VLM_LEVELS`); ``flow``: ``synthetic`` (the world's
    scripted tracker error model) or ``tracked`` (the classical tracker of ``strep.track`` on
    the rendered video, ``docs/track.md``).
    """
    from dataclasses import replace

    from strep.stages.acquire import acquire
    from strep.world import generate_case, world_noise

    noise = world_noise(tracker, depth_model)
    if vlm_level != "exact":
        noise = replace(noise, vlm=vlm_level)
    generate_case(
        task, root, variant=variant, demo=demo, seed=seed, reuse=reuse, noise=noise, flow=flow
    )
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


#: Protocol I twin policies: ``select`` offers both 180-deg twins of the shared proposal
#: and each method picks by its own criterion; ``plain`` / ``flipped`` offer only one (the
#: ablation that isolates the twin choice).
TWIN_POLICIES = ("select", "plain", "flipped")


def shared_grasp(scene: Path, twin: str = "select") -> tuple[int, ...]:
    """The grasp every method gets in protocol I: the first grounded proposal with a
    feasible candidate, as the indices of its feasible candidates (the plain pose and
    its twin turned 180 deg about the approach axis: physically the same parallel-jaw
    grasp). ``twin`` filters them (:data:`TWIN_POLICIES`)."""
    from strep.skill import load_binding

    if twin not in TWIN_POLICIES:
        raise ValueError(f"twin policy {twin!r} is not one of {TWIN_POLICIES}")
    cands = load_binding(scene).grasp_candidates
    usable = [i for i, c in enumerate(cands) if c.feasible and c.pose is not None]
    if not usable:
        raise MethodFailed("grounding found no feasible grasp candidate")
    proposal = cands[usable[0]].proposal
    twins = [i for i in usable if cands[i].proposal == proposal]
    if twin != "select":
        twins = [i for i in twins if cands[i].flipped == (twin == "flipped")]
        if not twins:
            raise MethodFailed(f"the {twin} twin of proposal {proposal} is not feasible")
    return tuple(twins)


def keep_only_grasp(scene: Path, index: int | tuple[int, ...]) -> None:
    """Bypass grasp selection: every candidate not in ``index`` is marked as not offered."""
    from strep.skill import load_binding, save_binding

    keep = {index} if isinstance(index, int) else set(index)
    binding = load_binding(scene)
    for i, c in enumerate(binding.grasp_candidates):
        if i not in keep:
            c.feasible = False
            c.reason = "not offered: the protocol gives every method the same grasp"
    save_binding(binding, scene)


def classify_failure(message: str) -> str:
    """``retreat`` / ``approach`` when a method's line out of or into the grasp failed
    (its task motion was found), ``planning`` otherwise."""
    if "retreat:" in message:
        return "retreat"
    if "approach:" in message:
        return "approach"
    return "planning"


def _compile_choice(out: Path) -> dict[str, object]:
    """What compile chose among the offered candidates (from ``plan.json``)."""
    import json

    try:
        record = json.loads((out / "plan.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    offered = [c for c in record.get("candidates", []) if c.get("optimized")]
    chosen = record.get("chosen")
    info: dict[str, object] = {
        "candidate": chosen,
        "criterion": "optimizer selection cost",
        "twin_costs": {
            ("flipped" if c["flipped"] else "plain"): c.get("selection_cost") for c in offered
        },
        "twin_violations": {
            ("flipped" if c["flipped"] else "plain"): list(c.get("violations", [])) for c in offered
        },
    }
    for c in record.get("candidates", []):
        if c["index"] == chosen:
            info["twin"] = "flipped" if c["flipped"] else "plain"
    # the optimizer's time per optimized candidate (benchmarks/bench_solve_times.py)
    info["candidate_solves"] = [
        {
            "index": c["index"],
            "wall_s": c.get("solve_time_s"),
            "cpu_s": c.get("solve_cpu_s"),
            "iterations": c.get("iterations"),
            "knots": c.get("n_knots"),
            "feasible": bool(c.get("feasible")),
        }
        for c in offered
    ]
    lines = (record.get("plan") or {}).get("lines") or {}
    if "retreat" in lines:
        info["retreat"] = lines["retreat"].get("direction")
    # a task motion was found when some optimized candidate failed only on its lines
    motion_ok = [
        c
        for c in offered
        if c.get("violations")
        and all(str(v).startswith(("approach:", "retreat:")) for v in c["violations"])
    ]
    if chosen is None:
        if any(str(v).startswith("retreat:") for c in motion_ok for v in c["violations"]):
            info["failure"] = "retreat"
        elif motion_ok:
            info["failure"] = "approach"
        else:
            info["failure"] = "planning"
    return info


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


def _compile(
    skill: Path,
    scene: Path,
    out: Path,
    *,
    plots: bool = False,
    plan: dict | None = None,
    optimizer: dict | None = None,
) -> Execution:
    from strep.stages.compile import compile_skill

    settings: dict = {"plots": plots, "optimizer": {**EXECUTE_ANYWAY, **(optimizer or {})}}
    if plan:
        settings["plan"] = dict(plan)
    try:
        compile_skill(skill, scene, out, settings=settings, force=True)
    except PlanInfeasible as exc:
        info = _compile_choice(out)
        raise MethodFailed(
            f"no feasible plan: {exc}", failure=str(info.get("failure", "planning")), info=info
        ) from None
    except StrepError as exc:
        raise MethodFailed(str(exc)) from None
    ex = execution_from_npz(np.load(out / "trajectory.npz"))
    ex.info.update(_compile_choice(out))
    return ex


def run_strep(
    case: CaseDirs,
    out: Path,
    *,
    grasp: tuple[int, ...] | None,
    plots: bool = False,
    plan: dict | None = None,
    skill_ablation: str | None = None,
    optimizer: dict | None = None,
) -> Execution:
    """Ours: compile the acquired skill; with ``grasp`` only those candidates are offered
    (protocol I: the shared proposal's twins, chosen between by the optimizer's cost).
    ``skill_ablation``: a name of :data:`strep.bench.ablations.SKILL_ABLATIONS`, the
    skill transformed so before compile (the representation ablations); ``optimizer``:
    optimizer settings changed (an ablation)."""
    if skill_ablation is not None:
        return run_skill_variant(
            case,
            out,
            skill_ablation,
            grasp=grasp,
            plan=plan,
            label=f"strep_{skill_ablation}",
            optimizer=optimizer,
        )
    scene = adapt_scene(case, "strep")
    if grasp is not None:
        keep_only_grasp(scene, grasp)
    return _compile(case.skill, scene, out, plots=plots, plan=plan, optimizer=optimizer)


def variant_skill(case: CaseDirs, name: str, label: str) -> tuple[Path, Path, list[str]]:
    """The case's skill transformed by ablation ``name`` (``novaflow`` or a name of
    :data:`~strep.bench.ablations.SKILL_ABLATIONS`) and a scene bound to it, both private
    copies named by ``label``: (skill dir, scene dir, the changes in words)."""
    from strep.bench.ablations import ablate_skill
    from strep.skill import load_binding, load_skill, save_binding, save_skill
    from strep.skill.models import SkillRef

    dest = case.root / f"skill_{label}"
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(case.skill, dest)
    scene = adapt_scene(case, label)  # grounding and grasps as ours, then rebound
    binding = load_binding(scene)
    variant = ablate_skill(name, load_skill(dest / "skill.yaml").skill, binding.phases)
    (dest / "skill.yaml").unlink()
    save_skill(variant.skill, dest / "skill.yaml")
    loaded = load_skill(dest / "skill.yaml")
    binding.skill = SkillRef(
        name=loaded.skill.name, version=loaded.skill.version, sha256=loaded.sha256
    )
    binding.phases = variant.deploy_phases
    save_binding(binding, scene)
    return dest, scene, variant.changes


def run_skill_variant(
    case: CaseDirs,
    out: Path,
    name: str,
    *,
    grasp: tuple[int, ...] | None,
    plan: dict | None = None,
    label: str | None = None,
    optimizer: dict | None = None,
) -> Execution:
    """Compile the skill transformed by ``name`` (see :func:`variant_skill`) with the
    same optimizer, limits and plan assembly as ours; ``info.skill_changes`` says what
    the transformation changed (empty: this task's skill is unchanged by it)."""
    skill_dir, scene, changes = variant_skill(case, name, label or name)
    if grasp is not None:
        keep_only_grasp(scene, grasp)
    try:
        ex = _compile(skill_dir, scene, out, plan=plan, optimizer=optimizer)
    except MethodFailed as exc:
        exc.info["skill_changes"] = changes
        raise
    ex.info["skill_changes"] = changes
    return ex


def run_novaflow(
    case: CaseDirs,
    out: Path,
    *,
    grasp: tuple[int, ...] | None,
    plan: dict | None = None,
    optimizer: dict | None = None,
) -> Execution:
    """NovaFlow-style: full 6D tracking of the recovered trajectory, same optimizer
    (:func:`strep.bench.ablations.novaflow_representation`)."""
    label = "novaflow" if not optimizer else "novaflow_opt"
    return run_skill_variant(
        case, out, "novaflow", grasp=grasp, plan=plan, label=label, optimizer=optimizer
    )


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


def _dream2flow_twins(
    panda: PandaModel,
    binding: DeploymentBinding,
    grasp: tuple[int, ...],
    particles: np.ndarray,
    valid: np.ndarray,
    options: dict,
    info: dict,
) -> list[tuple[float, int, str, Dream2FlowResult]]:
    """(final LM cost, candidate index, twin name, result) of each offered twin with an IK
    solution, planned by :func:`plan_dream2flow` with ``options``; each twin's cost, or
    why it has none, goes into ``info``."""
    from strep.bench.baselines.dream2flow import plan_dream2flow
    from strep.geometry.target import pose_to_matrix
    from strep.optimize.ik import solve_ik_multistart

    tried: list[tuple[float, int, str, Dream2FlowResult]] = []
    for index in grasp:
        record = binding.grasp_candidates[index]
        assert record.pose is not None
        name = "flipped" if record.flipped else "plain"
        ik = solve_ik_multistart(panda, pose_to_matrix(record.pose))
        if not ik.success:
            info["twin_violations"][name] = ["the grasp pose has no IK solution"]
            continue
        result = plan_dream2flow(panda, particles, valid, ik.q, **options)
        info["twin_costs"][name] = float(result.final_cost)
        tried.append((float(result.final_cost), index, name, result))
    return tried


def _dream2flow_motion(
    panda: PandaModel, result: Dream2FlowResult, T_obj0: np.ndarray, n_frames: int, fps: float
) -> tuple[TaskMotion, ObjectReference]:
    """The LM joints as a task motion (object rigidly held from the first knot) and the
    object poses they achieve as a one-phase reference over ``n_frames`` flow frames (the
    first achieved pose held until the first knot, world frame)."""
    from strep.optimize.robot import tcp_pose
    from strep.plan.assemble import TaskMotion
    from strep.transfer.reference import ObjectReference, PhaseSpec
    from strep.vocab import MotionSource, OrientationMode

    T_tcp_obj = np.linalg.inv(tcp_pose(panda, result.q[0])) @ T_obj0
    motion = TaskMotion(
        q=result.q,
        knot_time_s=result.sample_index / fps,
        knot_sample_index=result.sample_index,
        T_tcp_obj=T_tcp_obj,
    )
    achieved = np.stack([tcp_pose(panda, q) @ T_tcp_obj for q in result.q])
    full = np.repeat(achieved[:1], n_frames, axis=0)
    full[result.sample_index] = achieved
    reference = ObjectReference(
        T_world_obj=full,
        phase=np.zeros(n_frames, dtype=int),
        phases=(PhaseSpec("track", MotionSource.retain_video, OrientationMode.free),),
        fps=fps,
    )
    return motion, reference


def _save_dream2flow_plan(
    out: Path, plan_: Plan, result: Dream2FlowResult, info: dict
) -> Execution:
    """Write the assembled plan to ``out/trajectory.npz`` (with the LM's mean particle
    error, m) and return it as an :class:`Execution` carrying ``info``."""
    out.mkdir(parents=True, exist_ok=True)
    np.savez(
        out / "trajectory.npz",
        t=plan_.t,
        q=plan_.q,
        object_achieved=plan_.object_achieved,
        grasp_index=plan_.grasp_index,
        release_index=plan_.release_index,
        phase=plan_.phase,
        particle_error_m=result.mean_particle_error_m,
    )
    return Execution(
        t=plan_.t,
        q=plan_.q,
        T_world_obj=plan_.object_achieved,
        grasp_index=plan_.grasp_index,
        release_index=plan_.release_index,
        phase=plan_.phase,
        info=info,
    )


def run_dream2flow(
    case: CaseDirs,
    out: Path,
    *,
    grasp: tuple[int, ...],
    plan: dict | None = None,
    variant: str | None = None,
) -> Execution:
    """Dream2Flow-style: LM over joints tracking the particles, from the shared grasp.

    Each offered twin is planned; the lowest final LM cost (its own objective) is used,
    the other only when the lines into or out of the first cannot be assembled (the same
    rule as compile's). ``variant``: a name of
    :data:`strep.bench.baselines.dream2flow.VARIANTS` (an ablation, not the baseline).
    """
    from strep.bench.baselines.dream2flow import VARIANTS
    from strep.geometry.target import pose_to_matrix
    from strep.optimize.robot import load_panda
    from strep.plan.assemble import ApproachInfeasible, PlanSettings, assemble_plan
    from strep.skill import load_binding

    if variant is not None and variant not in VARIANTS:
        raise ValueError(f"unknown Dream2Flow variant {variant!r}; known: {', '.join(VARIANTS)}")
    options = dict(VARIANTS[variant]) if variant is not None else {}
    panda = load_panda()
    scene = adapt_scene(case, "dream2flow" if variant is None else f"dream2flow_{variant}")
    binding = load_binding(scene)
    particles, valid, fps, _window = dream2flow_particles(case)
    T_obj0 = pose_to_matrix(binding.object_pose)
    info: dict = {"criterion": "final LM cost", "twin_costs": {}, "twin_violations": {}}
    if variant is not None:
        info["variant"] = {"name": variant, **options}
    tried = _dream2flow_twins(panda, binding, grasp, particles, valid, options, info)
    if not tried:
        raise MethodFailed("the shared grasp pose has no IK solution", info=info)
    settings = PlanSettings(**plan) if plan else None
    failures: list[str] = []
    for _cost, index, name, result in sorted(tried, key=lambda x: x[0]):
        motion, reference = _dream2flow_motion(panda, result, T_obj0, particles.shape[0], fps)
        try:
            plan_ = assemble_plan(panda, motion, reference, T_obj0, settings=settings)
        except ApproachInfeasible as exc:
            info["twin_violations"][name] = [str(exc)]
            failures.append(str(exc))
            continue
        info.update(candidate=index, twin=name, retreat=plan_.lines["retreat"]["direction"])
        return _save_dream2flow_plan(out, plan_, result, info)
    raise MethodFailed("; ".join(failures), info=info)


def run_method(
    method: str,
    case: CaseDirs,
    out: Path,
    *,
    grasp: tuple[int, ...] | None,
    plots: bool = False,
    plan: dict | None = None,
    skill_ablation: str | None = None,
    d2f_variant: str | None = None,
    optimizer: dict | None = None,
) -> Execution:
    """Run one method on a prepared case; raises :class:`MethodFailed` without a plan.

    ``grasp``: the candidates offered (protocol I's shared proposal), ``None`` for our
    grasp selection; ``plan``: :class:`~strep.plan.assemble.PlanSettings` overrides
    (the retreat ablation); ``skill_ablation``: strep's skill transformed
    (:mod:`strep.bench.ablations`); ``d2f_variant``: a Dream2Flow-style variant;
    ``optimizer``: compile's optimizer settings changed (strep and NovaFlow-style only).
    """
    if method == "strep":
        return run_strep(
            case,
            out,
            grasp=grasp,
            plots=plots,
            plan=plan,
            skill_ablation=skill_ablation,
            optimizer=optimizer,
        )
    if method == "novaflow":
        return run_novaflow(case, out, grasp=grasp, plan=plan, optimizer=optimizer)
    if method == "dream2flow":
        if grasp is None:
            raise MethodFailed("the Dream2Flow-style baseline has no grasp selection")
        return run_dream2flow(case, out, grasp=grasp, plan=plan, variant=d2f_variant)
    raise ValueError(f"unknown method {method!r}")
