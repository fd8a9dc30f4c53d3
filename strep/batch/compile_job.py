"""The compile job: one (skill, scene) pair through ``strep.stages.compile.compile_skill``.

:func:`run_compile_job` is the ONE place the batch calls the compiler, so swapping the
compiler means changing this module only. It runs in a worker process and
compiles into a fresh temporary directory (``strep.batch.outputs``), exactly as ``strep
compile`` would, settings passed through unchanged, then publishes the directory
atomically with its completion marker. The compile reads the scene in place: it never
writes into it (when the scene has no binding for the skill, adapt runs in memory and
the binding the compile used is written beside its outputs as ``deployment.yaml``), so
jobs of several skills on one scene do not race and the scene's content key is stable.

``StrepInputError`` (bad skill, scene or settings) becomes an ``invalid`` result and
writes nothing; an infeasible plan is a finished ``infeasible`` job whose outputs
explain why. ``JobResult.value`` is a JSON-safe dict of the summary columns
(:func:`summarize`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from strep.batch.jobs import JobResult
from strep.batch.outputs import run_in_output_dir
from strep.batch.plan import PairJob


def run_compile_job(job: PairJob) -> JobResult:
    """Compile ``job.skill_dir`` in ``job.scene_dir`` into ``job.out_dir`` (see module doc)."""
    return run_in_output_dir(job, _compile_into)


def _compile_into(job: PairJob, out_dir: Path) -> JobResult:
    from strep.errors import PlanInfeasible, StrepInputError
    from strep.stages.compile import compile_skill

    def user_paths(text: str) -> str:
        """The user's output path where a message names the private output directory."""
        return text.replace(str(out_dir.absolute()), str(job.out_dir))

    infeasible: str | None = None
    try:
        compile_skill(
            job.skill_dir,
            job.scene_dir,
            out_dir,
            settings=job.settings,
            instruction=job.instruction,
            progress=None,
        )
    except PlanInfeasible as exc:
        infeasible = user_paths(str(exc))
    except StrepInputError as exc:
        raise StrepInputError(user_paths(str(exc))) from None
    value = summarize(out_dir)
    if infeasible is not None or value.get("feasible") is False:
        reason = value.get("reason") or infeasible
        return JobResult(status="infeasible", value=value, reason=reason)
    return JobResult(status="ok", value=value)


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
