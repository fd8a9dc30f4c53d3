"""Job output directories: written atomically, marked complete, recognised on a rerun.

A job writes into a fresh temporary directory beside its final one
(``OUT_DIR/.<name>.tmp-<pid>-<rand>``). When it finished, feasible or not, a marker
``.strep-job.json`` holding the job key and its result goes in last, and the directory
is swapped into place atomically (:func:`strep.fileio.replace_dir`). So
``OUT_DIR/<name>/`` is always either absent, an old complete output, or a new complete
output; a crash leaves only a temporary directory, removed by the next batch. An
infeasible result never replaces a feasible one: it goes to ``<name>.infeasible/``.
A job is *done* when its directory holds a marker with the same key.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from strep.batch.jobs import DONE_STATUSES, JobResult
from strep.batch.plan import PairJob
from strep.errors import StrepInputError
from strep.fileio import replace_dir

MARKER = ".strep-job.json"
LOCK = ".strep-batch.lock"


def read_marker(out_dir: Path) -> dict[str, Any] | None:
    """The marker of a job output directory, or None if absent or unreadable."""
    try:
        data = json.loads((out_dir / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def cached_result(job: PairJob, index: int = -1) -> JobResult | None:
    """The stored result of ``job`` when its output is complete for the same key, else None."""
    marker = read_marker(job.out_dir)
    if marker is None or marker.get("key") != job.key or marker.get("status") not in DONE_STATUSES:
        return None
    return JobResult(
        status=marker["status"],
        value=marker.get("value"),
        reason=marker.get("reason"),
        index=index,
        label=job.name,
        attempts=0,
        seconds=float(marker.get("seconds", 0.0)),
        worker=str(marker.get("worker", "")),
        cached=True,
    )


def run_in_output_dir(job: PairJob, work: Callable[[PairJob, Path], JobResult]) -> JobResult:
    """Run ``work(job, tmp_dir)`` and publish ``tmp_dir`` as ``job.out_dir`` if it finished.

    ``work`` writes its files into ``tmp_dir`` (which exists and is empty) and returns a
    result; an ``ok`` or ``infeasible`` result gets the marker and is renamed into place,
    any other result or exception leaves the existing output untouched.
    """
    import time

    final = job.out_dir
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    t0 = time.perf_counter()
    try:
        result = work(job, tmp)
        if result.status in DONE_STATUSES:
            marker = {
                "key": job.key,
                "job": job.name,
                "skill": str(job.skill_dir),
                "scene": str(job.scene_dir),
                "status": result.status,
                "reason": result.reason,
                "value": result.value,
                "seconds": time.perf_counter() - t0,
                "worker": f"{os.uname().nodename}:{os.getpid()}",
                "finished": datetime.now(UTC).isoformat(timespec="seconds"),
            }
            target = final
            if result.status == "infeasible" and _holds_good_plan(final):
                # as strep compile: a failed result never replaces a good plan
                target = final.with_name(final.name + ".infeasible")
                result = dataclasses.replace(
                    result,
                    reason=f"{result.reason or 'infeasible'} (the good plan in {final} "
                    f"was kept; this result is in {target})",
                )
                marker["reason"] = result.reason
            (tmp / MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")
            replace_dir(tmp, target)
            if target == final and result.status == "ok":
                shutil.rmtree(final.with_name(final.name + ".infeasible"), ignore_errors=True)
        return result
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _holds_good_plan(out_dir: Path) -> bool:
    """True when ``out_dir`` is a finished job output with a feasible plan."""
    marker = read_marker(out_dir)
    return marker is not None and marker.get("status") == "ok"


def clean_stale(out_root: Path) -> list[Path]:
    """Remove temporary and moved-aside directories left by killed jobs; return them.

    Called under the batch lock, so no job of another batch is writing. A moved-aside
    ``.<name>.old-...`` whose ``<name>`` is missing (killed between the two renames of
    the fallback publish) is put back instead: a good output is never lost.
    """
    removed = []
    if out_root.is_dir():
        for entry in sorted(out_root.iterdir()):
            if not entry.name.startswith(".") or not entry.is_dir():
                continue
            if ".old-" in entry.name:
                final = out_root / entry.name[1:].rsplit(".old-", 1)[0]
                if not final.exists():
                    os.rename(entry, final)
                    removed.append(entry)
                    continue
            if ".tmp-" in entry.name or ".old-" in entry.name:
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry)
    return removed


@contextlib.contextmanager
def batch_lock(out_root: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out_root`` (one batch writes into a folder at a time)."""
    import fcntl

    out_root.mkdir(parents=True, exist_ok=True)
    with open(out_root / LOCK, "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StrepInputError(
                f"{out_root}: another strep batch is writing into this folder"
            ) from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
