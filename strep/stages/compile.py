"""Stage 3, compile: skill + deployment binding + deployment scene -> a Panda plan (SPEC 1, 7).

``compile_skill`` is a sequence of stage calls, each timed (``STAGES``):

1. ``load``: the skill (``strep.skill``), its source object trajectory tau^s
   (``trajectory.npz``), the Panda model and the optimizer settings (:func:`load_inputs`);
2. ``adapt``: the deployment binding (:func:`resolve_binding`): the scene's
   ``deployment.yaml`` when it was made for this skill file (sha256) and instruction,
   else the binding the previous compile into ``OUT_DIR`` made for the same scene
   content, else a fresh one from the adapt stage (``strep.stages.adapt.bind``, in
   memory). The binding used is always written to ``OUT_DIR/deployment.yaml``; compile
   never writes into its input scene directory;
3. ``ground``: the deployment object's cloud in T^d(0) and the table plane (read back
   from the previous output when it was made from the same scene content and binding);
4. ``reference``: tau-hat^d with the binding's orientation policies (``strep.transfer``);
5. ``optimize``: every feasible grasp candidate, and the selection
   (``strep.optimize.select``);
6. ``assemble``: the chosen task motion completed into a timed plan (``strep.plan``);
7. ``write``: the output directory, published atomically (``strep.plan.outputs``);
8. ``plots``: after the plan is published, ``OUT_DIR/plots/`` is rendered from the
   published files (``strep.plan.plots.render_plots``, also ``strep plot OUT_DIR``);
   its time is reported separately and a picture never costs the plan.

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
from strep.interrupts import raise_if_interrupted
from strep.plan import physics_needs
from strep.plan.assemble import PlanSettings
from strep.vocab import MotionSource

#: Stage names in order, as they appear in ``timings`` and in progress reports.
STAGES = ("load", "adapt", "ground", "reference", "optimize", "assemble", "write")
#: Rendered after the plan is published; its time is reported beside the stages.
PLOT_STAGE = "plots"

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
        description="overrides of strep.optimize.settings.OptimizerSettings, by part "
        "(terms, limits, problem, sqp, qp, tolerances) or by the earlier flat keys",
    )
    press_depth_m: float | None = Field(
        None,
        ge=0.0,
        le=0.02,
        description="plane rule: press the contact face this far, m (None: decided by "
        "strep.plan.physics_needs from the object's compliance)",
    )
    robot: str = Field(
        "panda", min_length=1, description="robot: a shipped name (strep.robots) or a YAML file"
    )
    plots: bool = Field(True, description="write plots/")
    record_timings: bool = Field(True, description="wall-clock timings in plan.json")

    @field_validator("optimizer")
    @classmethod
    def _known_optimizer_settings(cls, value: dict[str, Any]) -> dict[str, Any]:
        """Unknown or ill-typed optimizer settings are bad input, named (exit 2)."""
        try:
            _optimizer_settings_type().model_validate(value)  # unknown keys are named there
        except ValidationError as exc:
            raise ValueError("; ".join(_error_line(e) for e in exc.errors())) from None
        return value

    def optimizer_settings(self) -> Any:
        return _optimizer_settings_type()(**self.optimizer)


def _error_line(e: Any) -> str:
    """``loc: message`` of one pydantic error (a model-level error: its message)."""
    msg = str(e["msg"]).removeprefix("Value error, ")
    loc = ".".join(str(p) for p in e["loc"])
    return f"{loc}: {msg}" if loc else msg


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
    cpu_timings: dict[str, float] = field(default_factory=dict)
    #: the source motion's self-diagnosis repeated (strep.motion.diagnosis), plot failures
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
            "cpu_timings": self.cpu_timings,
            "warnings": self.warnings,
        }


class _Clock:
    """Per-stage wall-clock and CPU seconds of this process (only ever written to timing
    fields: ``plan.json`` gets the wall clock, the report both)."""

    def __init__(self, progress: ProgressFn | None) -> None:
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self.progress = progress

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        raise_if_interrupted()  # a Ctrl-C that Python swallowed stops the compile here
        if self.progress is not None:
            self.progress("stage", name=name)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0
            cpu = time.process_time() - c0
            self.cpu_seconds[name] = self.cpu_seconds.get(name, 0.0) + cpu


# --------------------------------------------------------------------------- inputs


@dataclass(frozen=True)
class CompileInputs:
    """What the ``load`` stage hands on: the skill, tau^s (N, 4, 4) at ``fps``, the robot."""

    skill: Any
    loaded: Any
    skill_path: Path
    skill_dir: Path
    scene_dir: Path
    T_src: np.ndarray
    fps: float
    panda: Any
    optimizer: Any


def _settings(settings: CompileSettings | Mapping[str, Any] | None) -> CompileSettings:
    if settings is None:
        return CompileSettings()
    if isinstance(settings, CompileSettings):
        return settings
    try:
        return CompileSettings.model_validate(dict(settings))
    except ValidationError as exc:
        raise StrepInputError(f"compile settings: {_settings_errors(exc)}") from None


def _load_source_trajectory(skill_dir: Path) -> tuple[np.ndarray, float]:
    from strep.skill.trajectory import load_trajectory

    path = skill_dir / "trajectory.npz"
    if not path.is_file():
        raise StrepInputError(f"{path}: missing (the skill's source object trajectory)")
    return load_trajectory(path)


def load_inputs(skill_dir: Path, scene_dir: Path, s: CompileSettings) -> CompileInputs:
    """Stage ``load``: the validated skill, its source trajectory, the robot, the settings."""
    from strep.optimize.robot import load_robot
    from strep.skill import load_skill

    skill_path = skill_dir / "skill.yaml" if skill_dir.is_dir() else skill_dir
    if not skill_path.is_file():
        raise StrepInputError(f"{skill_path}: no skill.yaml (is {skill_dir} a skill?)")
    loaded = load_skill(skill_path)
    T_src, fps = _load_source_trajectory(loaded.skill_dir)
    if not scene_dir.is_dir():
        raise StrepInputError(f"{scene_dir}: not a scene directory")
    robot = load_robot(s.robot)
    return CompileInputs(
        skill=loaded.skill,
        loaded=loaded,
        skill_path=skill_path,
        skill_dir=loaded.skill_dir,
        scene_dir=scene_dir,
        T_src=T_src,
        fps=fps,
        panda=robot,
        optimizer=_robot_optimizer_settings(s.optimizer_settings(), robot),
    )


def _robot_optimizer_settings(opt: Any, robot: Any) -> Any:
    """The optimizer settings with the robot's floor on the grasp rotation tolerance (a
    5-joint arm meets a 6D grasp pose only up to the tilt its wrist cannot produce)."""
    desc = robot.description
    floor = desc.ik_rotation_tolerance_rad if desc is not None else 0.0
    if floor > opt.terms.grasp.tol_rot_rad:
        return opt.updated(terms={"grasp": {"tol_rot_rad": floor}})
    return opt


# --------------------------------------------------------------------------- binding


@dataclass(frozen=True)
class ResolvedBinding:
    """The binding a compile uses and where it came from.

    ``origin``: "scene" (the scene's ``deployment.yaml``), "output" (the one the previous
    compile into OUT_DIR made for the same scene content) or "adapt" (made now, in
    memory); ``text`` its ``deployment.yaml`` text (the file's as read, or the new
    binding's dump); ``reason`` why adapt ran (None otherwise); ``scene_sha256`` the
    scene's content without its binding (:func:`scene_digest`).
    """

    binding: Any
    text: str
    origin: str
    reason: str | None
    scene_sha256: str

    @property
    def adapted(self) -> bool:
        return self.origin == "adapt"


def scene_digest(scene_dir: Path) -> str:
    """sha256 over the relative paths and bytes of the scene's files, its binding excluded."""
    import hashlib

    from strep.batch.plan import dir_files
    from strep.skill.loader import BINDING_FILE, sha256_file

    h = hashlib.sha256()
    for path in dir_files(scene_dir):
        rel = path.relative_to(scene_dir).as_posix()
        if rel != BINDING_FILE:
            h.update(rel.encode("utf-8") + b"\0" + bytes.fromhex(sha256_file(path)))
    return h.hexdigest()


def _binding_is_current(binding: Any, sha256: str, instruction: str | None) -> str | None:
    """None when the binding can be used; otherwise why adapt must run again."""
    if binding.skill.sha256 != sha256:
        return "deployment.yaml was made for another skill file (sha256 differs)"
    if instruction is not None and instruction.strip() != binding.instruction.strip():
        return "deployment.yaml was made for another instruction"
    return None


def _read_binding(path: Path) -> tuple[Any, str]:
    """(binding, file text) of a ``deployment.yaml``."""
    from strep.skill.loader import load_binding_bytes

    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise StrepInputError(f"{path}: cannot read: {exc}") from None
    return load_binding_bytes(raw, origin=str(path)), raw.decode("utf-8")


def _previous_binding(out_dir: Path, scene_sha256: str) -> tuple[Any, str] | None:
    """The binding of the previous compile into ``out_dir``, if made for this scene content."""
    import json

    try:
        record = json.loads((out_dir / "plan.json").read_text(encoding="utf-8"))
        if record["scene"]["scene_sha256"] != scene_sha256:
            return None
        return _read_binding(out_dir / "deployment.yaml")
    except (OSError, ValueError, KeyError, TypeError, StrepInputError):
        return None


def resolve_binding(
    inputs: CompileInputs, out_dir: Path, instruction: str | None
) -> ResolvedBinding:
    """Stage ``adapt``: the scene's binding, the previous output's, or a fresh one (in memory)."""
    from strep.skill.loader import BINDING_FILE

    digest = scene_digest(inputs.scene_dir)
    sha = inputs.loaded.sha256
    scene_file = inputs.scene_dir / BINDING_FILE
    reason = "the scene has no deployment.yaml"
    if scene_file.is_file():
        binding, text = _read_binding(scene_file)
        reason = _binding_is_current(binding, sha, instruction) or ""
        if not reason:
            return ResolvedBinding(binding, text, "scene", None, digest)
    previous = _previous_binding(out_dir, digest)
    if previous is not None and _binding_is_current(previous[0], sha, instruction) is None:
        return ResolvedBinding(previous[0], previous[1], "output", None, digest)
    from strep.skill.loader import binding_text
    from strep.stages.adapt import bind

    binding = bind(
        inputs.skill_dir, inputs.scene_dir, instruction=instruction, prefetch=True
    ).binding
    again = _binding_is_current(binding, sha, instruction)
    if again is not None:
        raise StrepInputError(f"{scene_file}: the new binding is stale: {again}")
    return ResolvedBinding(binding, binding_text(binding), "adapt", reason, digest)


def _check_geometry(inputs: CompileInputs, binding: Any) -> None:
    if binding.geometry != inputs.skill.geometry:
        raise StrepInputError(
            f"{inputs.scene_dir / 'deployment.yaml'}: geometry {binding.geometry} "
            f"differs from the skill's {inputs.skill.geometry}"
        )


def _fit_jaws(bound: ResolvedBinding, robot: Any) -> ResolvedBinding:
    """The binding with grasp candidates wider than the robot's jaws marked infeasible
    (grounding measures widths against the widest supported gripper, the Panda's)."""
    from dataclasses import replace

    jaw = float(robot.gripper_max_opening)
    records = list(bound.binding.grasp_candidates)
    changed = False
    for i, rec in enumerate(records):
        width = rec.uncertainty.width_m if rec.uncertainty is not None else None
        if rec.feasible and width is not None and width > jaw:
            why = (
                f"the object is {width * 1000:.0f} mm wide across the opening direction, "
                f"beyond the {robot.name}'s {jaw * 1000:.0f} mm jaws"
            )
            records[i] = rec.model_copy(update={"feasible": False, "reason": why})
            changed = True
    if not changed:
        return bound
    return replace(bound, binding=bound.binding.model_copy(update={"grasp_candidates": records}))


def _check_orientation_dof(inputs: CompileInputs, binding: Any) -> None:
    """Refuse (exit 1) phases whose orientation policy the arm cannot satisfy, by name."""
    from strep.errors import PlanInfeasible
    from strep.robots.reachability import unreachable_phases

    robot = inputs.panda
    why = unreachable_phases(
        inputs.skill.phases, _policies(inputs.skill, binding), robot.nq, robot.name
    )
    if why:
        raise PlanInfeasible(f"{inputs.skill.name} cannot run on {robot.name}: " + "; ".join(why))


# --------------------------------------------------------------------------- ground, reference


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
class Grounded:
    """T^d(0) (4, 4), the object's cloud in T^d(0) (K, 3) m, the contact offset m and the
    table height m under the object; ``reused``: read from the previous output."""

    T_obj0: np.ndarray
    points_obj: np.ndarray
    contact_offset_m: float
    table_z: float
    reused: bool = False
    #: the deployment scene's occupancy from depth (the scene-collision term), or None
    occupancy: Any = None


def ground(scene_dir: Path, bound: ResolvedBinding, out_dir: Path) -> Grounded:
    """Stage ``ground``: the deployment object's cloud in T^d(0), contact offset, table.

    Deterministic in the scene content and the binding, so when the previous output in
    ``out_dir`` was compiled from the same scene content (``scene_sha256``) and binding
    bytes (``deployment_sha256``) and holds its cloud, that result is read back exactly
    (JSON floats and npz arrays round-trip bit for bit) instead of segmenting again.
    """
    from strep.geometry.target import pose_to_matrix

    T0 = pose_to_matrix(bound.binding.object_pose)
    key = occupancy_key(bound)
    previous = _previous_grounding(out_dir, bound, T0)
    if previous is not None:
        from dataclasses import replace

        occupancy = _cached_occupancy(key)
        if occupancy is None:
            occupancy = _ground_scene(scene_dir, bound.binding, T0, key).occupancy
        return replace(previous, occupancy=occupancy)
    return _ground_scene(scene_dir, bound.binding, T0, key)


def _previous_grounding(out_dir: Path, bound: ResolvedBinding, T0: np.ndarray) -> Grounded | None:
    import hashlib
    import json

    try:
        record = json.loads((out_dir / "plan.json").read_text(encoding="utf-8"))
        scene, g = record["scene"], record["grounding"]
        if scene["scene_sha256"] != bound.scene_sha256 or scene["deployment_sha256"] != (
            hashlib.sha256(bound.text.encode("utf-8")).hexdigest()
        ):
            return None
        with np.load(out_dir / "trajectory.npz", allow_pickle=False) as z:
            points = np.asarray(z["object_points"], dtype=float)
        if points.shape != (int(g["object_points"]), 3):
            return None
        return Grounded(
            T_obj0=T0,
            points_obj=points,
            contact_offset_m=float(g["contact_offset_m"]),
            table_z=float(g["table_z_m"]),
            reused=True,
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _ground_scene(scene_dir: Path, binding: Any, T0: np.ndarray, key: str) -> Grounded:
    from strep.grounding.frames import contact_offset, object_cloud, subsample
    from strep.grounding.occupancy import contact_planes
    from strep.grounding.prefetch import cancel, occupancy
    from strep.grounding.segment import segment_object
    from strep.grounding.table import table_plane
    from strep.scene import load_scene

    scene = load_scene(scene_dir)
    cue = binding.grounding.manipulated
    name = f"deployment manipulated.box ({cue.label!r})"
    mask = segment_object(scene, cue.box, point=cue.point, cue=name)
    pts = object_cloud(scene, mask, cue=name)
    local = (pts - T0[:3, 3]) @ T0[:3, :3]
    plane = table_plane(scene)
    occ = _cached_occupancy(key)
    if occ is None:  # adapt's prefetch of the same inputs when one runs (a first compile)
        planes = contact_planes(binding.geometry, binding.target, plane)
        occ = occupancy(scene, exclude=mask, table=plane, contact_planes=planes)
        _store_occupancy(key, occ)
    else:
        cancel()
    table_z = float(
        plane.point[2] - (plane.normal[:2] @ (T0[:2, 3] - plane.point[:2])) / plane.normal[2]
    )
    return Grounded(
        T_obj0=T0,
        points_obj=subsample(local),
        contact_offset_m=contact_offset(scene, T0[:3, 3], pts),
        table_z=table_z,
        occupancy=occ,
    )


#: What the occupancy is computed by (:func:`occupancy_key`): strep's modules on that path
#: (scene loading, segmentation, table plane, the occupancy, this module's contact planes)
#: and the libraries whose release could change it.
_OCCUPANCY_CODE = (
    ("grounding", "scene", "geometry", "skill/geometries", "stages/compile.py"),
    ("numpy", "scipy", "cv2"),
)


def occupancy_key(bound: ResolvedBinding) -> str:
    """The cache key of the deployment scene's occupancy (``strep.cache``, kind
    ``occupancy``): sha256 over the scene's content (``scene_sha256``), the binding's
    bytes (the manipulated object's cue is excluded, the target's plane may be) and
    the fingerprint of the code that computes it."""
    import hashlib

    from strep.cache import code_fingerprint

    h = hashlib.sha256()
    for part in (bound.scene_sha256, bound.text, code_fingerprint(*_OCCUPANCY_CODE)):
        h.update(part.encode("utf-8") + b"\0")
    return h.hexdigest()


def _cached_occupancy(key: str) -> Any:
    """The occupancy stored under ``key``, bit for bit as computed, or None."""
    from dataclasses import fields

    from strep.cache import load_arrays
    from strep.grounding.occupancy import SceneOccupancy

    z = load_arrays("occupancy", key)
    names = [f.name for f in fields(SceneOccupancy)]
    if z is None or set(z) != set(names):
        return None
    values: dict[str, Any] = {n: z[n].item() if z[n].ndim == 0 else z[n] for n in names}
    return SceneOccupancy(**values)


def _store_occupancy(key: str, occupancy: Any) -> None:
    """Store ``occupancy`` (a ``SceneOccupancy``) under ``key``."""
    from dataclasses import fields

    from strep.cache import store_arrays

    store_arrays("occupancy", key, {f.name: getattr(occupancy, f.name) for f in fields(occupancy)})


def make_reference(
    inputs: CompileInputs, binding: Any, grounded: Grounded, s: CompileSettings
) -> Any:
    """Stage ``reference``: tau-hat^d (``strep.transfer.build.build_reference``)."""
    from strep.geometry.target import Target
    from strep.transfer.build import build_reference

    skill = inputs.skill
    return build_reference(
        inputs.T_src,
        skill.phases,
        _policies(skill, binding),
        skill.geometry,
        Target.from_model(skill.geometry, skill.source.target),
        Target.from_model(binding.geometry, binding.target),
        grounded.T_obj0,
        fps=inputs.fps,
        contact_offset_m=grounded.contact_offset_m,
        press_depth_m=s.press_depth_m or 0.0,
    )


# --------------------------------------------------------------------------- optimize, assemble


def usable_candidates(binding: Any) -> list[int]:
    """Indices of the binding's grasp candidates that go to the optimizer."""
    return [i for i, r in enumerate(binding.grasp_candidates) if r.feasible and r.pose is not None]


def _progress_hooks(progress: ProgressFn | None, n: int) -> tuple[Any, Any]:
    """(per-candidate, per-SQP-iteration) callbacks forwarding to ``progress``."""
    if progress is None:
        return None, None

    def on_candidate(i: int, total: int, res: Any) -> None:
        progress(
            "candidate",
            done=i + 1,
            total=total,
            feasible=bool(res.feasible),
            iterations=int(res.iterations),
            cost=float(res.selection_cost),
        )

    def on_iteration(i: int, k: int, merit: float, accepted: bool) -> None:
        progress("sqp", candidate=i + 1, of=n, iteration=k, merit=merit, accepted=accepted)

    return on_candidate, on_iteration


def optimize(
    reference: Any,
    binding: Any,
    grounded: Grounded,
    inputs: CompileInputs,
    progress: ProgressFn | None,
) -> Any:
    """Stage ``optimize``: one trajectory per usable grasp candidate and the selection
    (``strep.optimize.select.Selection``), or None when there is no usable candidate."""
    from strep.geometry.target import pose_to_matrix

    records = binding.grasp_candidates
    poses = [pose_to_matrix(records[i].pose) for i in usable_candidates(binding)]
    if not poses:
        return None
    from strep.optimize.select import select_grasp

    on_candidate, on_iteration = _progress_hooks(progress, len(poses))
    _warm_scene_field(grounded.occupancy, inputs.optimizer)
    selection = select_grasp(
        reference,
        poses,
        grounded.T_obj0,
        object_points_obj=grounded.points_obj,
        table_z=grounded.table_z,
        occupancy=grounded.occupancy,
        settings=inputs.optimizer,
        uncertainties=[records[i].uncertainty for i in usable_candidates(binding)],
        check_gripper_fit=True,
        progress=on_candidate,
        on_iteration=on_iteration,
        robot=inputs.panda,
    )
    from strep.robots.explain import explain_selection  # why each failed candidate fails

    return explain_selection(
        selection,
        reference,
        robot=inputs.panda,
        table_z=grounded.table_z,
        tolerances=inputs.optimizer.tolerances,
    )


def _warm_scene_field(occupancy: Any, opt: Any) -> None:
    """Build the occupancy's near-surface field (``strep.optimize.scene_distance``: its
    k-d tree, 0.04 s CPU for the bottle's scene) here, before the candidates' processes
    fork: they inherit it instead of each building the same one, and the approach and
    retreat line check (stage ``assemble``) finds it built. The field of the same
    occupancy and margin as the scene term's (``opt``: the optimizer settings)."""
    if occupancy is None or not opt.scene_exact_near:
        return
    from strep.optimize.scene_distance import near_surface_field

    near_surface_field(occupancy, margin_m=opt.scene_exact_margin_m)


def optimize_held(
    reference: Any,
    bound: ResolvedBinding,
    grounded: Grounded,
    inputs: CompileInputs,
    progress: ProgressFn | None,
) -> tuple[Any, Any, list[str]]:
    """Stage ``optimize`` (:func:`optimize`) with the reach check of articulated skills:
    (reference, selection, warnings).

    An ``axis`` skill whose chosen candidate cannot follow the end of its last phase
    (``strep.optimize.reach_tail``) is optimized once more with the reference held where
    the arm still follows (that reference is returned, with the warning); the first
    result is kept when that finds no feasible candidate. The candidate examined is the
    chosen one, else the cheapest that fails on its tracking alone.
    """
    binding = bound.binding
    selection = optimize(reference, binding, grounded, inputs, progress)
    if selection is None or inputs.skill.geometry != "axis":
        return reference, selection, []
    from strep.optimize.reach_tail import hold_from, tail_candidate, unreachable_tail

    examined = tail_candidate(selection)
    cut = unreachable_tail(examined, reference, inputs.panda) if examined else None
    if cut is None:
        return reference, selection, []
    held = hold_from(reference, cut.sample)
    again = optimize(held, binding, grounded, inputs, progress)
    if again is None or again.best is None:
        return reference, selection, []
    return held, again, [cut.warning()]


@dataclass
class Assembled:
    """The plan (None when no candidate completes), its position among the optimized
    candidates, and why the candidates tried before it could not be completed."""

    plan: Any = None
    position: int | None = None
    failures: dict[int, str] = field(default_factory=dict)


def first_complete_plan(order: Any, build: Callable[[int], tuple[Any, str | None]]) -> Assembled:
    """The plan of the first candidate of ``order`` that ``build`` completes.

    ``build(k)`` returns (plan, None) or (None, why candidate k has no plan). A plan whose
    open gripper sweeps into the released object with every retreat tried
    (``plan.lines["retreat"]["released_object_link"]`` set, :mod:`strep.plan.release_clearance`)
    is set aside for the next candidate and used only when no later candidate completes
    (its contact then stays reported in ``plan.lines["retreat"]``): the other 180-deg twin
    of a grasp often leaves a door it has let go of with the hand on the open side.
    """
    out = Assembled()
    swept: tuple[int, Any] | None = None  # the first plan that does not clear the release
    for k in order:  # feasible candidates, best first
        plan, why = build(k)
        if plan is None:
            out.failures[k] = str(why)
            continue
        retreat = plan.lines.get("retreat", {})
        if retreat.get("released_object_link") is not None:
            if swept is None:
                swept = (k, plan)
            note = retreat.get("released_object_note", "the open gripper enters the object")
            out.failures[k] = f"retreat: {note}"
            continue
        out.plan, out.position = plan, k
        return out
    if swept is not None:  # none clears the released object: the first such plan
        out.position, out.plan = swept
        out.failures.pop(swept[0], None)
    return out


def assemble(
    selection: Any,
    reference: Any,
    grounded: Grounded,
    inputs: CompileInputs,
    s: CompileSettings,
    press: Any = None,
) -> Assembled:
    """Stage ``assemble``: the complete plan of the cheapest feasible candidate whose
    approach and retreat are reachable and whose open gripper clears the released object
    (chosen one first, then by selection cost; :func:`first_complete_plan`)."""
    from strep.plan.assemble import ApproachInfeasible, TaskMotion, assemble_plan
    from strep.plan.release_clearance import clear_release_of
    from strep.robots.explain import line_note

    if selection is None:
        return Assembled()
    cands = selection.candidates

    def build(k: int) -> tuple[Any, str | None]:
        plan_settings = s.plan.for_robot(inputs.panda)
        if s.plan.gripper_open_m is None and cands[k].gripper_open_m is not None:
            # the widest opening at which the open gripper fits (strep.optimize.gripper_fit)
            plan_settings = plan_settings.model_copy(
                update={"gripper_open_m": cands[k].gripper_open_m}
            )
        try:
            plan = assemble_plan(
                inputs.panda,
                TaskMotion.from_candidate(cands[k]),
                reference,
                grounded.T_obj0,
                settings=plan_settings,
            )
        except ApproachInfeasible as exc:  # + the joints at a bound at the line's fixed end
            if str(exc).startswith("retreat"):
                note = line_note(
                    inputs.panda, cands[k].q[-1], "release", plan_settings.retreat_offset_m
                )
            else:
                note = line_note(inputs.panda, cands[k].q[0], "grasp")
            return None, str(exc) + note
        plan = clear_release_of(  # the open hand past the released object
            plan,
            inputs.panda,
            TaskMotion.from_candidate(cands[k]),
            reference,
            grounded.T_obj0,
            plan_settings,
            grounded.points_obj,
        )
        refusal = _physics(plan, inputs, None, grounded, s, press)["infeasible"]
        if refusal:  # physics refuses it (strep.plan.physics_needs): try the next candidate
            return None, "; ".join(refusal)
        return plan, None

    out = first_complete_plan(selection.order, build)
    if out.plan is not None and grounded.occupancy is not None:
        _report_lines_in_scene(out.plan, grounded.occupancy, inputs)
    return out


def _report_lines_in_scene(plan: Any, occupancy: Any, inputs: CompileInputs) -> None:
    """The approach and retreat lines against the scene's occupancy, into ``plan.lines``
    (reported, not optimized: ``strep.optimize.scene_collision.line_penetrations``)."""
    from strep.optimize.scene_collision import line_penetrations

    spans = {"approach": (0, plan.grasp_index + 1), "retreat": (plan.release_index, len(plan.q))}
    found = line_penetrations(
        inputs.panda, occupancy, plan.q, plan.tcp, spans, settings=inputs.optimizer
    )
    for name, rec in found.items():
        plan.lines.setdefault(name, {}).update(rec)


# --------------------------------------------------------------------------- record


def candidate_table(
    binding: Any, selection: Any, assembled: Assembled, s: CompileSettings
) -> list[dict[str, Any]]:
    """Every binding candidate, optimized or not, for ``plan.json: candidates``."""
    opt_pos = {rec_i: k for k, rec_i in enumerate(usable_candidates(binding))}
    candidates: list[dict[str, Any]] = []
    for i, rec in enumerate(binding.grasp_candidates):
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
            if k_opt in assembled.failures:
                violations.append(assembled.failures[k_opt])
            entry.update(optimized=True, **d)
            entry["feasible"] = bool(res.feasible and k_opt not in assembled.failures)
            entry["violations"] = violations
            entry["selection"] = dict(selection.ranking[k_opt]) if selection.ranking else None
            if not s.record_timings:
                for key in ("time_per_iteration_s", "solve_time_s", "solve_cpu_s"):
                    entry[key] = None
        candidates.append(entry)
    _note_fallback(candidates, binding, selection, assembled)
    return candidates


def _note_fallback(
    candidates: list[dict[str, Any]], binding: Any, selection: Any, assembled: Assembled
) -> None:
    """The verdict of a candidate used because those ranked before it had no plan."""
    pos = assembled.position
    if selection is None or pos is None or pos == selection.chosen:
        return
    used = candidates[usable_candidates(binding)[pos]].get("selection")
    if used is not None:
        used["verdict"] = (
            "used: the candidates ranked before it have no complete plan (ranked: "
            + str(used["verdict"])
            + ")"
        )


def _reasons(plan: Any, binding: Any, candidates: list[dict[str, Any]]) -> list[str]:
    if plan is not None:
        return []
    reasons = [] if binding.grasp_candidates else ["deployment.yaml lists no grasp candidates"]
    return reasons + [f"candidate {c['index']}: " + "; ".join(c["violations"]) for c in candidates]


def _reference_section(reference: Any, T_obj0: np.ndarray) -> dict[str, Any]:
    return {
        "samples": reference.n_samples,
        "fps": reference.fps,
        "duration_s": reference.duration,
        # how far the reference's first sample is from the object's initial pose (a
        # target-relative first phase may start elsewhere; the plan cannot jump there)
        "start_offset_m": float(np.linalg.norm(reference.T_world_obj[0, :3, 3] - T_obj0[:3, 3])),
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
    }


def plan_record(
    inputs: CompileInputs,
    bound: ResolvedBinding,
    grounded: Grounded,
    reference: Any,
    s: CompileSettings,
    candidates: list[dict[str, Any]],
    chosen: int | None,
    reasons: list[str],
) -> dict[str, Any]:
    """``plan.json`` without the parts the ``write`` stage adds (plan, tracking, files)."""
    import hashlib

    from strep import __version__

    binding = bound.binding
    return {
        "format": 1,
        "status": "ok" if chosen is not None else "infeasible",
        "feasible": chosen is not None,
        "reasons": reasons,
        "strep_version": __version__,
        "skill": {
            "name": inputs.skill.name,
            "version": inputs.skill.version,
            "sha256": inputs.loaded.sha256,
            "path": str(inputs.skill_path),
        },
        "scene": {
            "path": str(inputs.scene_dir),
            "deployment_sha256": hashlib.sha256(bound.text.encode("utf-8")).hexdigest(),
            "instruction": binding.instruction,
            "adapted": bound.adapted,
            "adapt_reason": bound.reason,
            "binding_origin": bound.origin,
            "scene_sha256": bound.scene_sha256,
        },
        "settings": {
            "compile": s.model_dump(exclude={"plan", "optimizer"}),
            "plan": s.plan.for_robot(inputs.panda).model_dump(),
            "optimizer": inputs.optimizer.model_dump(),
        },
        "grounding": {
            "object_pose": binding.object_pose.model_dump(),
            "contact_offset_m": grounded.contact_offset_m,
            "table_z_m": grounded.table_z,
            "object_points": int(grounded.points_obj.shape[0]),
            "reused": grounded.reused,
            **(
                {"checks": list(binding.provenance.grounding)}
                if binding.provenance.grounding
                else {}
            ),
        },
        "reference": _reference_section(reference, grounded.T_obj0),
        "robot": _robot_section(inputs.panda, s.robot),
        "candidates": candidates,
        "chosen": chosen,
        **_source_motion(inputs.skill, inputs.optimizer),
    }


def _robot_section(robot: Any, name_or_file: str) -> dict[str, Any]:
    """``plan.json``'s robot: name, description file, joints, TCP frame, jaw range."""
    from strep.robots.description import description_path

    return {
        "name": robot.name,
        "description": str(description_path(name_or_file).resolve()),
        "joints": list(robot.joint_names),
        "tcp_frame": str(robot.model.frames[robot.tcp_frame_id].name),
        "jaw_max_m": robot.gripper_max_opening,
    }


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
    (exit 1) when no candidate is feasible — after writing the explanation. Nothing is
    written outside ``out_dir`` (and its ``.infeasible`` sibling).
    """
    from strep.plan.outputs import check_out_dir

    s = _settings(settings)
    out_dir = Path(out_dir)
    clock = _Clock(progress)
    check_out_dir(out_dir, force=force)
    with clock.stage("load"):
        inputs = load_inputs(Path(skill_dir), Path(scene_dir), s)
    with clock.stage("adapt"):
        bound = resolve_binding(inputs, out_dir, instruction)
    _check_geometry(inputs, bound.binding)
    _check_orientation_dof(inputs, bound.binding)
    bound = _fit_jaws(bound, inputs.panda)
    with clock.stage("ground"):
        grounded = ground(inputs.scene_dir, bound, out_dir)
    with clock.stage("reference"):
        press = physics_needs.press_depth(
            bound.binding.grounding.manipulated.label, inputs.skill.geometry, s.press_depth_m
        )
        s_ref = s.model_copy(update={"press_depth_m": press.values["depth_m"]})
        reference = make_reference(inputs, bound.binding, grounded, s_ref)
    with clock.stage("optimize"):
        reference, selection, reach = optimize_held(reference, bound, grounded, inputs, progress)
    with clock.stage("assemble"):
        assembled = assemble(selection, reference, grounded, inputs, s, press)
    candidates = candidate_table(bound.binding, selection, assembled, s)
    pos = assembled.position
    chosen = usable_candidates(bound.binding)[pos] if pos is not None else None
    reasons = _reasons(assembled.plan, bound.binding, candidates)
    record = plan_record(inputs, bound, grounded, reference, s, candidates, chosen, reasons)
    record["physics"] = _physics(assembled.plan, inputs, bound, grounded, s, press)
    record["reference_warnings"] = reach
    with clock.stage("write"):
        written = write_outputs(
            out_dir,
            record,
            assembled.plan,
            reference,
            bound,
            inputs,
            grounded,
            s,
            clock,
            force=force,
        )
    report = _report(record, written, inputs, bound, assembled.plan, reference)
    if s.plots:
        with clock.stage(PLOT_STAGE):
            report.warnings += _render_plots(written)
    report.timings = dict(clock.seconds)
    report.cpu_timings = dict(clock.cpu_seconds)
    if assembled.plan is not None:
        return report
    where = "" if written == out_dir.absolute() else f" (a good plan in {out_dir} was kept)"
    raise CompileInfeasible(
        f"no feasible plan for {inputs.skill.name} in {inputs.scene_dir}; see "
        f"{written / 'plan.json'}{where}: " + " | ".join(reasons[:6]),
        report,
    )


def _report(
    record: dict[str, Any],
    written: Path,
    inputs: CompileInputs,
    bound: ResolvedBinding,
    plan: Any,
    reference: Any,
) -> CompileReport:
    report = CompileReport(
        status=record["status"],
        out_dir=written,
        skill=inputs.skill.name,
        skill_version=inputs.skill.version,
        chosen=record["chosen"],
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
            for c in record["candidates"]
        ],
        reasons=record["reasons"],
        adapted=bound.adapted,
        warnings=list(record["source_motion_warnings"])
        + list((record.get("grounding") or {}).get("checks", []))
        + list(record.get("reference_warnings", []))
        + record["physics"]["warnings"],
    )
    if plan is not None:
        report.duration_s = plan.duration
        report.samples = int(plan.t.shape[0])
        report.limits = plan.limits.as_dict()
        report.retain_position_error_max_m = _retain_max(plan, reference)
    return report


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


def _physics(
    plan: Any,
    inputs: CompileInputs,
    bound: ResolvedBinding | None,
    grounded: Grounded,
    s: CompileSettings,
    press: Any,
) -> dict[str, Any]:
    """plan.json's ``physics`` (strep.plan.physics_needs): grasp, press, compliance."""
    label = bound.binding.grounding.manipulated.label if bound is not None else "object"
    geometry = inputs.skill.geometry
    sections: dict[str, Any] = {}
    if press is not None:
        sections["press"] = press
    if plan is not None:
        T0 = grounded.T_obj0
        pts = grounded.points_obj @ T0[:3, :3].T + T0[:3, 3]
        held = slice(plan.grasp_index, plan.release_index + 1)
        sections["grasp"] = physics_needs.grasp_needs(
            pts,
            grounded.table_z,
            plan.grasp,
            plan.tcp[held, :3, 3],
            1.0 / plan.rate_hz,
            open_m=(
                s.plan.gripper_open_m
                if s.plan.gripper_open_m is not None
                else inputs.panda.gripper_max_opening
            ),
            label=label,
            carried=not physics_needs.is_articulated(label, geometry),
        )
        dev = plan.object_achieved[held, :3, 3] - plan.object_reference[held, :3, 3]
        residual = float(np.linalg.norm(dev, axis=1).max()) if dev.size else 0.0
        sections["compliance"] = physics_needs.compliance_needs(residual, geometry)
    return physics_needs.as_record(**sections)


# --------------------------------------------------------------------------- write, plots


def write_outputs(
    out_dir: Path,
    record: dict[str, Any],
    plan: Any,
    reference: Any,
    bound: ResolvedBinding,
    inputs: CompileInputs,
    grounded: Grounded,
    s: CompileSettings,
    clock: _Clock,
    *,
    force: bool,
) -> Path:
    """Stage ``write``: plan.json, the trajectory files and the binding used, atomically."""
    from strep.fileio import atomic_write_text
    from strep.plan.outputs import plan_section, publish_dir, write_json, write_trajectory_files
    from strep.plan.tracking import phase_tracking

    def fill(tmp: Path) -> None:
        if plan is not None:
            record["plan"] = plan_section(plan)
            record["tracking"] = phase_tracking(
                plan.object_achieved, plan.object_reference, plan.phase, reference.phases
            )
            record["files"] = write_trajectory_files(
                tmp,
                plan,
                inputs.panda.joint_names,
                extra={"object_points": grounded.points_obj},
            )
        else:
            record["plan"] = None
            record["tracking"] = None
            record["files"] = {}
        atomic_write_text(tmp / "deployment.yaml", bound.text)
        record["warnings"] = (
            list(record["source_motion_warnings"])
            + list((record.get("grounding") or {}).get("checks", []))
            + list(record.get("reference_warnings", []))
            + list(record.get("physics", {}).get("warnings", []))
        )
        record["timings"] = (
            {k: round(v, 6) for k, v in clock.seconds.items()} if s.record_timings else None
        )
        write_json(tmp / "plan.json", record)

    return publish_dir(out_dir, fill, good=plan is not None, force=force)


def _render_plots(out_dir: Path) -> list[str]:
    """Render ``out_dir/plots/`` from the published output; warnings instead of failures."""
    from strep.plan.plots import render_plots

    try:
        return render_plots(out_dir)
    except Exception as exc:  # a picture must never cost the plan
        return [f"plots: {type(exc).__name__}: {exc}"]


def _source_motion(skill: Any, opt_settings: Any) -> dict[str, Any]:
    """plan.json's ``source_motion`` (the skill's motion diagnosis) and its warnings."""
    from strep.motion.diagnosis import motion_warnings, phase_rotation_axis, phase_tolerances

    motion = skill.provenance.motion
    if not motion:
        return {"source_motion": None, "source_motion_warnings": []}
    tol_pos, tol_rot = phase_tolerances(skill.phases, opt_settings)
    axis = phase_rotation_axis(skill.phases)
    warns = motion_warnings(motion, tol_pos_m=tol_pos, tol_rot_deg=tol_rot, rot_axis=axis)
    return {"source_motion": motion, "source_motion_warnings": warns}
