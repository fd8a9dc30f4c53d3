"""The compile job: one (skill, scene) pair through ``strep.stages.compile.compile_skill``.

:func:`run_compile_job` is the ONE place the batch calls the compiler, so swapping the
compiler means changing this module only. It runs in a worker process, writes into a
temporary directory and publishes it atomically (``strep.batch.outputs``); its
``JobResult.value`` is a JSON-safe dict of the summary columns.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from strep.batch.jobs import JobResult
from strep.batch.outputs import run_in_output_dir
from strep.batch.plan import PairJob


def run_compile_job(job: PairJob) -> JobResult:
    """Compile ``job.skill_dir`` in ``job.scene_dir`` into ``job.out_dir`` (see module doc)."""
    return run_in_output_dir(job, _compile_into)


def _compile_into(job: PairJob, out_dir: Path) -> JobResult:
    from strep.errors import PlanInfeasible
    from strep.stages.compile import compile_skill

    try:
        report = compile_skill(
            job.skill_dir,
            job.scene_dir,
            out_dir,
            settings=job.settings,
            instruction=job.instruction,
        )
    except PlanInfeasible as exc:
        return JobResult(status="infeasible", value=summarize(None, out_dir), reason=str(exc))
    value = summarize(report, out_dir)
    if value.get("feasible") is False:
        return JobResult(status="infeasible", value=value, reason=value.get("reason"))
    return JobResult(status="ok", value=value)


def summarize(report: Any, out_dir: Path) -> dict[str, Any]:
    """The summary columns of one compile, from ``plan.json`` in ``out_dir``."""
    import json

    value: dict[str, Any] = {}
    try:
        plan = json.loads((out_dir / "plan.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return value
    value["feasible"] = plan.get("feasible")
    return value
