"""The batch summary table: one row per job, written as CSV and as markdown.

Columns: job, skill, scene, status, feasible, grasp (index of the chosen candidate),
cost (its selection cost), position_error (m) and orientation_error (rad) (the worst
per-phase tracking errors), seconds (compile wall time), attempts (worker processes
used; 0 = taken from a previous run), cached, reason (why not ok, on one line). Values a job did not
report stay empty.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from strep.batch.jobs import JobResult
from strep.batch.plan import PairJob
from strep.fileio import atomic_write_text

COLUMNS = (
    "job",
    "skill",
    "scene",
    "status",
    "feasible",
    "grasp",
    "cost",
    "position_error",
    "orientation_error",
    "seconds",
    "attempts",
    "cached",
    "reason",
)


def row(job: PairJob, result: JobResult) -> dict[str, Any]:
    """The summary row of one job."""
    value = result.value if isinstance(result.value, dict) else {}
    feasible = value.get("feasible")
    if feasible is None and result.status in ("ok", "infeasible"):
        feasible = result.status == "ok"
    return {
        "job": job.name,
        "skill": job.skill_name,
        "scene": job.scene_name,
        "status": result.status,
        "feasible": feasible,
        "grasp": value.get("grasp"),
        "cost": value.get("cost"),
        "position_error": value.get("position_error"),
        "orientation_error": value.get("orientation_error"),
        "seconds": result.seconds,
        "attempts": result.attempts,
        "cached": result.cached,
        "reason": one_line(result.reason),
    }


def one_line(text: str | None) -> str | None:
    """A multi-line message (a YAML error, a list of violations) as one line."""
    if text is None:
        return None
    return " / ".join(line.strip() for line in text.splitlines() if line.strip() != "")


def _fmt(value: Any, column: str) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if column == "seconds":
            return f"{value:.2f}"
        return f"{value:.4g}"
    return str(value)


def to_csv(rows: Sequence[dict[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow(["" if r[c] is None else r[c] for c in COLUMNS])
    return buf.getvalue()


def to_markdown(rows: Sequence[dict[str, Any]]) -> str:
    def cell(r: dict[str, Any], c: str) -> str:
        return _fmt(r[c], c).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "|".join("---" for _ in COLUMNS) + "|"]
    lines += ["| " + " | ".join(cell(r, c) for c in COLUMNS) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write_summary(
    out_root: Path, jobs: Sequence[PairJob], results: Sequence[JobResult]
) -> tuple[Path, Path]:
    """Write ``summary.csv`` and ``summary.md`` into ``out_root``; return their paths."""
    rows = [row(j, r) for j, r in zip(jobs, results, strict=True)]
    csv_path, md_path = out_root / "summary.csv", out_root / "summary.md"
    atomic_write_text(csv_path, to_csv(rows))
    atomic_write_text(md_path, to_markdown(rows))
    return csv_path, md_path
