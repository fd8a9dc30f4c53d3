"""Stage 3, compile: skill + deployment binding + deployment scene -> a Panda plan (SPEC 1, 7).

Pipeline: load the skill (``strep.skill``); load the scene's ``deployment.yaml``, running
the adapt stage first when there is none, when it was made for another skill file
(sha256) or for another instruction; load the source object trajectory tau^s
(``trajectory.npz``); ground the deployment object's cloud in the binding's initial
object frame T^d(0) and the table plane (``strep.grounding``); build the deployment
reference tau-hat^d with the binding's orientation policies (``strep.transfer``);
optimize every feasible grasp candidate and select one (``strep.optimize.select``);
complete the chosen task motion into a full, time-parameterised plan (``strep.plan``);
write the output directory atomically (``strep.plan.outputs``).

If no candidate yields a plan, the output directory still explains why (``plan.json``
with status ``infeasible``, every candidate's violations) and
:class:`CompileInfeasible` (a ``PlanInfeasible``, exit 1) is raised after it is
written. Deterministic: the plan arrays depend only on the inputs and settings; wall
clock times go only into ``plan.json``'s ``timings`` (null with ``record_timings=False``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from strep.errors import PlanInfeasible, StrepInputError
from strep.plan.assemble import PlanSettings
from strep.vocab import MotionSource

#: Stage names in order, as they appear in ``timings`` and in progress reports.
STAGES = ("load", "adapt", "ground", "reference", "optimize", "assemble", "write")

ProgressFn = Callable[..., None]


def _optimizer_settings_type() -> type[BaseModel]:
    from strep.optimize.settings import OptimizerSettings

    return OptimizerSettings


class CompileSettings(BaseModel):
    """Everything that decides a compile's result (recorded in ``plan.json``)."""

    model_config = ConfigDict(extra="forbid")

    plan: PlanSettings = Field(default_factory=PlanSettings)
    optimizer: dict[str, Any] = Field(
        default_factory=dict,
        description="overrides of strep.optimize.settings.OptimizerSettings fields",
    )
    press_depth_m: float = Field(
        0.0, ge=0.0, le=0.02, description="plane rule: press the contact face this far, m"
    )
    plots: bool = Field(True, description="write plots/")
    record_timings: bool = Field(True, description="wall-clock timings in plan.json")

    @field_validator("optimizer")
    @classmethod
    def _known_optimizer_settings(cls, value: dict[str, Any]) -> dict[str, Any]:
        """Unknown or ill-typed optimizer settings are bad input, named (exit 2)."""
        model = _optimizer_settings_type()
        unknown = sorted(str(k) for k in value if k not in model.model_fields)
        if unknown:
            raise ValueError(
                f"unknown optimizer setting(s) {', '.join(unknown)} (known: "
                f"{', '.join(sorted(model.model_fields))})"
            )
        try:
            model(**value)
        except ValidationError as exc:
            raise ValueError(
                "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
            ) from None
        return value

    def optimizer_settings(self) -> Any:
        return _optimizer_settings_type()(**self.optimizer)


def _settings_errors(exc: ValidationError) -> str:
    """One line per bad compile setting: ``field.path: message``."""
    return "; ".join(
        f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: "
        + str(e["msg"]).removeprefix("Value error, ")
        for e in exc.errors()
    )


class CompileInfeasible(PlanInfeasible):
    """No grasp candidate gives a feasible plan; ``report`` says why and where it is written."""

    def __init__(self, message: str, report: CompileReport) -> None:
        super().__init__(message)
        self.report = report


@dataclass
class CompileReport:
    """Summary of one compile (what the CLI prints)."""

    status: str
    out_dir: Path
    skill: str
    skill_version: str
    chosen: int | None
    candidates: list[dict[str, Any]]
    reasons: list[str]
    adapted: bool
    duration_s: float | None = None
    samples: int | None = None
    limits: dict[str, Any] | None = None
    retain_position_error_max_m: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    #: the source motion's self-diagnosis repeated (strep.motion.diagnosis)
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "out_dir": str(self.out_dir),
            "skill": self.skill,
            "skill_version": self.skill_version,
            "chosen": self.chosen,
            "candidates": self.candidates,
            "reasons": self.reasons,
            "adapted": self.adapted,
            "duration_s": self.duration_s,
            "samples": self.samples,
            "limits": self.limits,
            "retain_position_error_max_m": self.retain_position_error_max_m,
            "timings": self.timings,
            "warnings": self.warnings,
        }


class _Clock:
    """Per-stage wall-clock seconds (only ever written to timing fields)."""

    def __init__(self, progress: ProgressFn | None) -> None:
        self.seconds: dict[str, float] = {}
        self.progress = progress

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        if self.progress is not None:
            self.progress("stage", name=name)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


# --------------------------------------------------------------------------- inputs


def _load_source_trajectory(skill_dir: Path) -> tuple[np.ndarray, float]:
    from strep.skill.trajectory import load_trajectory

    path = skill_dir / "trajectory.npz"
    if not path.is_file():
        raise StrepInputError(f"{path}: missing (the skill's source object trajectory)")
    return load_trajectory(path)


def _binding_is_current(binding: Any, sha256: str, instruction: str | None) -> str | None:
    """None when the binding can be used; otherwise why adapt must run again."""
    if binding.skill.sha256 != sha256:
        return "deployment.yaml was made for another skill file (sha256 differs)"
    if instruction is not None and instruction.strip() != binding.instruction.strip():
        return "deployment.yaml was made for another instruction"
    return None


def _run_adapt(skill_dir: Path, scene_dir: Path, instruction: str | None) -> None:
    import importlib

    adapt_stage = importlib.import_module("strep.stages.adapt")
    adapt_stage.adapt(skill_dir, scene_dir, instruction=instruction)


def _policies(skill: Any, binding: Any) -> list[Any]:
    """c_k^d per skill phase: the binding's orientation by name (None = free)."""
    by_name = {p.name: p for p in binding.phases}
    out: list[Any] = []
    for ph in skill.phases:
        dep = by_name.get(ph.name)
        if dep is None:
            raise StrepInputError(
                f"deployment.yaml: phase '{ph.name}' of the skill is missing from 'phases'"
            )
        if ph.motion is MotionSource.transition:
            out.append(None)
        else:
            out.append(dep.orientation if dep.orientation is not None else ph.orientation)
    return out


@dataclass(frozen=True)
class _Grounded:
    points_obj: np.ndarray
    contact_offset_m: float
    table_z: float


def _ground(scene: Any, binding: Any, T_world_obj0: np.ndarray) -> _Grounded:
    """The deployment object's cloud in T^d(0) and its contact offset; the table height."""
    from strep.grounding.frames import contact_offset, object_cloud, subsample
    from strep.grounding.segment import segment_object
    from strep.grounding.table import table_plane

    cue = binding.grounding.manipulated
    name = f"deployment manipulated.box ({cue.label!r})"
    mask = segment_object(scene, cue.box, point=cue.point, cue=name)
    pts = object_cloud(scene, mask, cue=name)
    local = (pts - T_world_obj0[:3, 3]) @ T_world_obj0[:3, :3]
    plane = table_plane(scene)
    table_z = float(
        plane.point[2]
        - (plane.normal[:2] @ (T_world_obj0[:2, 3] - plane.point[:2])) / plane.normal[2]
    )
    return _Grounded(
        points_obj=subsample(local),
        contact_offset_m=contact_offset(scene, T_world_obj0[:3, 3], pts),
        table_z=table_z,
    )


# --------------------------------------------------------------------------- compile


def compile_skill(
    skill_dir: str | Path,
    scene_dir: str | Path,
    out_dir: str | Path,
    *,
    settings: CompileSettings | Mapping[str, Any] | None = None,
    instruction: str | None = None,
    progress: ProgressFn | None = None,
    force: bool = False,
) -> CompileReport:
    """Compile the skill in ``skill_dir`` for the deployment scene ``scene_dir`` into ``out_dir``.

    ``progress(kind, **info)`` is called with ``kind`` "stage" (``name``), and passed on
    to the optimizer for per-candidate / per-iteration reports. ``force`` lets the output
    replace a directory that is not a strep output, or a good plan with an infeasible
    one. Raises ``StrepInputError`` (exit 2) for bad input and :class:`CompileInfeasible`
    (exit 1) when no candidate is feasible — after writing the explanation.
    """
    from strep import __version__
    from strep.geometry.target import Target, pose_to_matrix
    from strep.optimize.robot import load_panda
    from strep.plan.outputs import check_out_dir
    from strep.scene import load_scene
    from strep.skill import load_binding, load_skill, sha256_file
    from strep.transfer.build import build_reference

    if settings is None:
        s = CompileSettings()
    elif isinstance(settings, CompileSettings):
        s = settings
    else:
        try:
            s = CompileSettings.model_validate(dict(settings))
        except ValidationError as exc:
            raise StrepInputError(f"compile settings: {_settings_errors(exc)}") from None
    skill_dir = Path(skill_dir)
    scene_dir = Path(scene_dir)
    out_dir = Path(out_dir)
    clock = _Clock(progress)
    check_out_dir(out_dir, force=force)

    with clock.stage("load"):
        skill_path = skill_dir / "skill.yaml" if skill_dir.is_dir() else skill_dir
        if not skill_path.is_file():
            raise StrepInputError(f"{skill_path}: no skill.yaml (is {skill_dir} a skill?)")
        loaded = load_skill(skill_path)
        skill = loaded.skill
        skill_dir = loaded.skill_dir
        T_src, fps = _load_source_trajectory(skill_dir)
        if not scene_dir.is_dir():
            raise StrepInputError(f"{scene_dir}: not a scene directory")
        panda = load_panda()
        opt_settings = s.optimizer_settings()

    binding_path = scene_dir / "deployment.yaml"
    adapt_reason: str | None = None
    with clock.stage("adapt"):
        if binding_path.is_file():
            binding = load_binding(binding_path)
            adapt_reason = _binding_is_current(binding, loaded.sha256, instruction)
        else:
            adapt_reason = "the scene has no deployment.yaml"
        if adapt_reason is not None:
            _run_adapt(skill_dir, scene_dir, instruction)
            binding = load_binding(binding_path)
            again = _binding_is_current(binding, loaded.sha256, instruction)
            if again is not None:
                raise StrepInputError(f"{binding_path}: still stale after adapt: {again}")
    if binding.geometry is not skill.geometry:
        raise StrepInputError(
            f"{binding_path}: geometry {binding.geometry.value} differs from the skill's "
            f"{skill.geometry.value}"
        )

    with clock.stage("ground"):
        scene = load_scene(scene_dir)
        T_obj0 = pose_to_matrix(binding.object_pose)
        grounded = _ground(scene, binding, T_obj0)

    with clock.stage("reference"):
        policies = _policies(skill, binding)
        reference = build_reference(
            T_src,
            skill.phases,
            policies,
            skill.geometry,
            Target.from_model(skill.geometry, skill.source.target),
            Target.from_model(binding.geometry, binding.target),
            T_obj0,
            fps=fps,
            contact_offset_m=grounded.contact_offset_m,
            press_depth_m=s.press_depth_m,
        )

    # grasp candidates: the binding's feasible ones go to the optimizer
    records = binding.grasp_candidates
    usable = [i for i, r in enumerate(records) if r.feasible and r.pose is not None]
    grasp_poses = [pose_to_matrix(records[i].pose) for i in usable]  # type: ignore[arg-type]

    selection = None
    with clock.stage("optimize"):
        if grasp_poses:
            from strep.optimize.select import select_grasp

            def on_candidate(i: int, n: int, res: Any) -> None:
                if progress is not None:
                    progress(
                        "candidate",
                        done=i + 1,
                        total=n,
                        feasible=bool(res.feasible),
                        iterations=int(res.iterations),
                        cost=float(res.selection_cost),
                    )

            def on_iteration(i: int, k: int, merit: float, accepted: bool) -> None:
                if progress is not None:
                    progress(
                        "sqp",
                        candidate=i + 1,
                        of=len(grasp_poses),
                        iteration=k,
                        merit=merit,
                        accepted=accepted,
                    )

            selection = select_grasp(
                reference,
                grasp_poses,
                T_obj0,
                object_points_obj=grounded.points_obj,
                table_z=grounded.table_z,
                settings=opt_settings,
                uncertainties=[records[i].uncertainty for i in usable],
                progress=on_candidate,
                on_iteration=on_iteration,
            )

    # complete plans, cheapest feasible candidate first; an approach failure -> the next
    from strep.plan.assemble import ApproachInfeasible, TaskMotion, assemble_plan

    plan = None
    chosen_pos: int | None = None
    plan_failures: dict[int, str] = {}
    with clock.stage("assemble"):
        if selection is not None:
            for k in selection.order:  # feasible candidates, best first
                try:
                    plan = assemble_plan(
                        panda,
                        TaskMotion.from_candidate(selection.candidates[k]),
                        reference,
                        T_obj0,
                        settings=s.plan,
                    )
                    chosen_pos = k
                    break
                except ApproachInfeasible as exc:
                    plan_failures[k] = str(exc)

    # candidate table: every binding candidate, optimized or not
    candidates: list[dict[str, Any]] = []
    opt_pos = {rec_i: k for k, rec_i in enumerate(usable)}
    for i, rec in enumerate(records):
        entry: dict[str, Any] = {
            "index": i,
            "proposal": rec.proposal,
            "flipped": rec.flipped,
            "pose": rec.pose.model_dump() if rec.pose is not None else None,
            "uncertainty": rec.uncertainty.model_dump() if rec.uncertainty is not None else None,
        }
        k_opt = opt_pos.get(i)
        if k_opt is None or selection is None:
            entry.update(
                feasible=False,
                optimized=False,
                violations=[rec.reason or "grasp grounding rejected this candidate"],
            )
        else:
            res = selection.candidates[k_opt]
            d = res.to_dict()
            d.pop("grasp_index", None)
            violations = list(d.pop("violations"))
            if k_opt in plan_failures:
                violations.append(plan_failures[k_opt])
            entry.update(optimized=True, **d)
            entry["feasible"] = bool(res.feasible and k_opt not in plan_failures)
            entry["violations"] = violations
            entry["selection"] = dict(selection.ranking[k_opt]) if selection.ranking else None
            if not s.record_timings:
                for key in ("time_per_iteration_s", "solve_time_s"):
                    entry[key] = None
        candidates.append(entry)
    chosen_index = usable[chosen_pos] if chosen_pos is not None else None
    if selection is not None and chosen_pos is not None and chosen_pos != selection.chosen:
        used = candidates[usable[chosen_pos]].get("selection")
        if used is not None:
            used["verdict"] = (
                "used: the candidates ranked before it have no complete plan (ranked: "
                + str(used["verdict"])
                + ")"
            )

    reasons: list[str] = []
    if plan is None:
        if not records:
            reasons.append("deployment.yaml lists no grasp candidates")
        for c in candidates:
            reasons.append(f"candidate {c['index']}: " + "; ".join(c["violations"]))

    record: dict[str, Any] = {
        "format": 1,
        "status": "ok" if plan is not None else "infeasible",
        "feasible": plan is not None,
        "reasons": reasons,
        "strep_version": __version__,
        "skill": {
            "name": skill.name,
            "version": skill.version,
            "sha256": loaded.sha256,
            "path": str(skill_path),
        },
        "scene": {
            "path": str(scene_dir),
            "deployment_sha256": sha256_file(binding_path),
            "instruction": binding.instruction,
            "adapted": adapt_reason is not None,
            "adapt_reason": adapt_reason,
        },
        "settings": {
            "compile": s.model_dump(exclude={"plan", "optimizer"}),
            "plan": s.plan.model_dump(),
            "optimizer": opt_settings.model_dump(),
        },
        "grounding": {
            "object_pose": binding.object_pose.model_dump(),
            "contact_offset_m": grounded.contact_offset_m,
            "table_z_m": grounded.table_z,
            "object_points": int(grounded.points_obj.shape[0]),
        },
        "reference": {
            "samples": reference.n_samples,
            "fps": reference.fps,
            "duration_s": reference.duration,
            # how far the reference's first sample is from the object's initial pose (a
            # target-relative first phase may start elsewhere; the plan cannot jump there)
            "start_offset_m": float(
                np.linalg.norm(reference.T_world_obj[0, :3, 3] - T_obj0[:3, 3])
            ),
            "phases": [
                {
                    "name": p.name,
                    "motion": p.motion.value,
                    "mode": p.mode.value,
                    "axis_object": p.axis_object,
                    "axis_world": p.axis_world,
                    "relation": p.relation.value if p.relation is not None else None,
                    "fixed_residual": p.fixed_residual,
                }
                for p in reference.phases
            ],
        },
        "candidates": candidates,
        "chosen": chosen_index,
        **_source_motion(skill, opt_settings),
    }

    report = CompileReport(
        status=record["status"],
        out_dir=out_dir,
        skill=skill.name,
        skill_version=skill.version,
        chosen=chosen_index,
        candidates=[
            {
                "index": c["index"],
                "feasible": c["feasible"],
                "selection_cost": c.get("selection_cost"),
                "iterations": c.get("iterations"),
                "violations": c["violations"],
                "proposal": c["proposal"],
                "flipped": c["flipped"],
                "uncertainty": c.get("uncertainty"),
                "selection": c.get("selection"),
                "variant": c.get("variant"),
            }
            for c in candidates
        ],
        reasons=reasons,
        adapted=adapt_reason is not None,
        warnings=list(record["source_motion_warnings"]),
    )

    with clock.stage("write"):
        written = _write(
            out_dir,
            record,
            plan,
            reference,
            binding,
            scene,
            panda,
            selection,
            s,
            clock,
            candidates,
            grounded.points_obj,
            force=force,
        )
    report.out_dir = written
    report.timings = dict(clock.seconds)
    if plan is not None:
        report.duration_s = plan.duration
        report.samples = int(plan.t.shape[0])
        report.limits = plan.limits.as_dict()
        report.retain_position_error_max_m = _retain_max(plan, reference)
        return report
    where = "" if written == out_dir.absolute() else f" (a good plan in {out_dir} was kept)"
    raise CompileInfeasible(
        f"no feasible plan for {skill.name} in {scene_dir}; see {written / 'plan.json'}{where}: "
        + " | ".join(reasons[:6]),
        report,
    )


def _retain_max(plan: Any, reference: Any) -> float | None:
    worst: float | None = None
    for k, spec in enumerate(reference.phases):
        if spec.motion is not MotionSource.retain_video:
            continue
        sel = plan.phase == k
        if np.any(sel):
            e = np.linalg.norm(
                plan.object_achieved[sel, :3, 3] - plan.object_reference[sel, :3, 3], axis=1
            )
            worst = max(worst or 0.0, float(e.max()))
    return worst


def _write(
    out_dir: Path,
    record: dict[str, Any],
    plan: Any,
    reference: Any,
    binding: Any,
    scene: Any,
    panda: Any,
    selection: Any,
    s: CompileSettings,
    clock: _Clock,
    candidates: list[dict[str, Any]],
    object_points: np.ndarray,
    *,
    force: bool,
) -> Path:
    from strep.geometry.target import Target, pose_to_matrix
    from strep.plan import plots
    from strep.plan.outputs import (
        plan_section,
        publish_dir,
        write_json,
        write_trajectory_files,
    )
    from strep.plan.tracking import phase_tracking

    def fill(tmp: Path) -> None:
        warnings: list[str] = list(record["source_motion_warnings"])
        if plan is not None:
            record["plan"] = plan_section(plan)
            record["tracking"] = phase_tracking(
                plan.object_achieved, plan.object_reference, plan.phase, reference.phases
            )
            record["files"] = write_trajectory_files(
                tmp, plan, panda.joint_names, extra={"object_points": object_points}
            )
        else:
            record["plan"] = None
            record["tracking"] = None
            record["files"] = {}
        if s.plots:
            (tmp / "plots").mkdir()
            grasps = [(_pose_or_none(c), bool(c["feasible"])) for c in candidates]
            try:
                plots.plot_grasp_overlay(
                    tmp / "plots" / "grasp.png",
                    scene,
                    grasps,
                    record["chosen"],
                    grounding=binding.grounding,
                    target=Target.from_model(binding.geometry, binding.target),
                    object_pose=pose_to_matrix(binding.object_pose),
                )
                if plan is not None:
                    target = Target.from_model(binding.geometry, binding.target)
                    title = f"{record['skill']['name']}: object path (world frame)"
                    plots.plot_object_path(tmp / "plots" / "object_path.png", plan, target, title)
                    plots.plot_joints(tmp / "plots" / "joints.png", plan, panda)
                    plots.plot_tracking(tmp / "plots" / "tracking.png", plan, reference.phases)
            except Exception as exc:  # a picture must never cost the plan
                warnings.append(f"plots: {type(exc).__name__}: {exc}")
        record["warnings"] = warnings
        record["timings"] = (
            {k: round(v, 6) for k, v in clock.seconds.items()} if s.record_timings else None
        )
        write_json(tmp / "plan.json", record)

    return publish_dir(out_dir, fill, good=plan is not None, force=force)


def _pose_or_none(candidate: dict[str, Any]) -> np.ndarray | None:
    from strep.geometry.target import pose_to_matrix
    from strep.skill.models import Pose

    pose = candidate.get("pose")
    return None if pose is None else pose_to_matrix(Pose.model_validate(pose))


def _source_motion(skill: Any, opt_settings: Any) -> dict[str, Any]:
    """plan.json's ``source_motion`` (the skill's motion diagnosis) and its warnings."""
    from strep.motion.diagnosis import motion_warnings, phase_tolerances

    motion = skill.provenance.motion
    if not motion:
        return {"source_motion": None, "source_motion_warnings": []}
    tol_pos, tol_rot = phase_tolerances(skill.phases, opt_settings)
    warns = motion_warnings(motion, tol_pos_m=tol_pos, tol_rot_deg=tol_rot)
    return {"source_motion": motion, "source_motion_warnings": warns}
