"""The compile job: one (skill, scene) pair through ``strep.stages.compile.compile_skill``.

:func:`run_compile_job` is the ONE place the batch calls the compiler, so swapping the
compiler means changing this module only. It runs in a worker process and:

1. copies the deployment scene into a private work directory, because ``strep
   compile`` runs *adapt* when the scene has no binding for the skill and adapt writes
   ``deployment.yaml`` into the scene directory: jobs of several skills on one scene
   would race on that file, and the scene's content key would change under the batch;
2. compiles into a fresh temporary directory (``strep.batch.outputs``), exactly as
   ``strep compile`` would, settings passed through unchanged;
3. adds the binding the compile used as ``deployment.yaml`` beside the outputs, puts
   the original scene path back into ``plan.json`` (the compile saw the copy), and
   publishes the directory atomically with its completion marker.

``StrepInputError`` (bad skill, scene or settings) becomes an ``invalid`` result and
writes nothing; an infeasible plan is a finished ``infeasible`` job whose outputs
explain why. ``JobResult.value`` is a JSON-safe dict of the summary columns
(:func:`summarize`).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

from strep.batch.jobs import JobResult
from strep.batch.outputs import run_in_output_dir
from strep.batch.plan import PairJob
from strep.fileio import atomic_write_text


def run_compile_job(job: PairJob) -> JobResult:
    """Compile ``job.skill_dir`` in ``job.scene_dir`` into ``job.out_dir`` (see module doc)."""
    return run_in_output_dir(job, _compile_into)


def _compile_into(job: PairJob, out_dir: Path) -> JobResult:
    from strep.errors import StrepInputError

    work = job.out_dir.with_name(f".{job.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}-scene")
    scene_copy = work / job.scene_dir.name

    def user_paths(text: str) -> str:
        """The user's paths where a message names the private scene copy or output."""
        return text.replace(str(scene_copy), str(job.scene_dir)).replace(
            str(out_dir.absolute()), str(job.out_dir)
        )

    try:
        return _compile_in_copy(job, out_dir, work, scene_copy, user_paths)
    except StrepInputError as exc:
        raise StrepInputError(user_paths(str(exc))) from None


def _compile_in_copy(
    job: PairJob, out_dir: Path, work: Path, scene_copy: Path, user_paths: Any
) -> JobResult:
    from strep.errors import PlanInfeasible
    from strep.stages.compile import compile_skill

    try:
        shutil.copytree(job.scene_dir, scene_copy, symlinks=False)
        infeasible: str | None = None
        try:
            compile_skill(
                job.skill_dir,
                scene_copy,
                out_dir,
                settings=job.settings,
                instruction=job.instruction,
                progress=None,
            )
        except PlanInfeasible as exc:
            infeasible = user_paths(str(exc))
        binding = scene_copy / "deployment.yaml"
        if binding.is_file():
            shutil.copy2(binding, out_dir / "deployment.yaml")
        _restore_scene_path(out_dir / "plan.json", scene_copy, job.scene_dir)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    value = summarize(out_dir)
    if infeasible is not None or value.get("feasible") is False:
        reason = value.get("reason") or infeasible
        return JobResult(status="infeasible", value=value, reason=reason)
    return JobResult(status="ok", value=value)


def _restore_scene_path(plan_path: Path, copy: Path, original: Path) -> None:
    """Write the user's scene path into ``plan.json`` where the compile recorded the copy."""
    try:
        record = json.loads(plan_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    scene = record.get("scene") if isinstance(record, dict) else None
    if isinstance(scene, dict) and scene.get("path") == str(copy):
        scene["path"] = str(original)
        atomic_write_text(plan_path, json.dumps(record, indent=2, allow_nan=False) + "\n")


def _max_of(phases: list[dict[str, Any]], key: str, *, constrained_only: bool) -> float | None:
    worst: float | None = None
    for ph in phases:
        if ph.get("motion") != "retain_video":
            continue
        if constrained_only and not ph.get("orientation_constrained", True):
            continue
        stats = ph.get(key)
        if isinstance(stats, dict) and isinstance(stats.get("max"), int | float):
            worst = max(worst if worst is not None else 0.0, float(stats["max"]))
    return worst


def summarize(out_dir: Path) -> dict[str, Any]:
    """The summary columns of one compile output, read from its ``plan.json``.

    ``feasible``; ``grasp``: index of the chosen candidate; ``cost``: its selection
    cost; ``position_error`` (m) / ``orientation_error`` (rad): the worst per-phase
    maximum over the ``retain_video`` phases (orientation: the constrained ones only);
    ``reason``: the first reasons of an infeasible plan; ``duration_s``: plan length.
    """
    try:
        plan = json.loads((out_dir / "plan.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"feasible": None, "reason": "no readable plan.json"}
    chosen = plan.get("chosen")
    cost = None
    for cand in plan.get("candidates") or []:
        if isinstance(cand, dict) and cand.get("index") == chosen:
            cost = cand.get("selection_cost")
    tracking = plan.get("tracking") or []
    reasons = plan.get("reasons") or []
    section = plan.get("plan") or {}
    return {
        "feasible": plan.get("feasible"),
        "grasp": chosen,
        "cost": cost,
        "position_error": _max_of(tracking, "position_error_m", constrained_only=False),
        "orientation_error": _max_of(tracking, "orientation_error_rad", constrained_only=True),
        "duration_s": section.get("duration_s") if isinstance(section, dict) else None,
        "reason": "; ".join(str(r) for r in reasons[:3]) if len(reasons) > 0 else None,
    }
