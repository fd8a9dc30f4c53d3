"""``strep batch`` without the command line: manifest -> jobs -> executor -> outputs + summary.

:func:`run_batch` plans the jobs of a manifest, serves the ones already done (same key)
from their markers, runs the rest through :func:`~strep.batch.executors.run_jobs`, and
writes ``summary.csv`` / ``summary.md``. The job function is a parameter so the same
machinery runs the real compile (:func:`~strep.batch.compile_job.run_compile_job`, the
default) or a probe (:func:`~strep.batch.probe.probe_pair_job`).

Exit code of a batch (:attr:`BatchReport.exit_code`): 3 if any job raised an internal
error or its worker kept dying, else 2 if any job had bad input, else 1 if any plan is
infeasible, else 0.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from strep.batch.executors import Executor, run_jobs
from strep.batch.jobs import JobFn, JobResult
from strep.batch.manifest import load_manifest
from strep.batch.outputs import batch_lock, cached_result, clean_stale
from strep.batch.plan import PairJob, plan_jobs
from strep.batch.summary import write_summary


@dataclass(frozen=True)
class BatchReport:
    """The jobs of a batch and their results (same order), and where the summary went."""

    jobs: Sequence[PairJob]
    results: Sequence[JobResult]
    summary_csv: Path
    summary_md: Path

    def count(self, status: str) -> int:
        return sum(1 for r in self.results if r.status == status)

    @property
    def ran(self) -> int:
        """How many jobs ran in this batch (the others were done already)."""
        return sum(1 for r in self.results if not r.cached)

    @property
    def failures(self) -> list[JobResult]:
        """Every result that is not ``ok``, in job order."""
        return [r for r in self.results if r.status != "ok"]

    @property
    def exit_code(self) -> int:
        if self.count("error") > 0 or self.count("crashed") > 0:
            return 3  # a bug or a dying worker outranks bad input: it must not hide
        if self.count("invalid") > 0:
            return 2
        if self.count("infeasible") > 0:
            return 1
        return 0


def default_job_fn() -> JobFn:
    from strep.batch.compile_job import run_compile_job

    return run_compile_job


def plan_batch(manifest_path: str | Path, out_root: str | Path) -> list[PairJob]:
    """Load a manifest and return its jobs (raises ``StrepInputError`` for a bad one)."""
    manifest_path = Path(manifest_path)
    manifest = load_manifest(manifest_path)
    return plan_jobs(manifest, manifest_path.parent, Path(out_root))


def run_batch(
    manifest_path: str | Path,
    out_root: str | Path,
    *,
    executor: Executor | str = "process",
    retries: int = 2,
    job_fn: JobFn | None = None,
    force: bool = False,
    on_plan: Callable[[list[PairJob], int], None] | None = None,
    progress: Callable[[JobResult], None] | None = None,
) -> BatchReport:
    """Run every job of a manifest whose output is not already complete; write the summary.

    ``force``: rerun every job even when done. ``on_plan(jobs, n_to_run)`` is called once
    the jobs are known; ``progress(result)`` once per job that ran, as it finishes.
    """
    from strep.fileio import check_output_location

    out_root = Path(out_root)
    jobs = plan_batch(manifest_path, out_root)
    check_output_location(out_root, what="batch output folder", inside=True)
    fn = job_fn if job_fn is not None else default_job_fn()
    with batch_lock(out_root):
        clean_stale(out_root)
        results: list[JobResult | None] = [
            None if force else cached_result(job, i) for i, job in enumerate(jobs)
        ]
        todo = [i for i, r in enumerate(results) if r is None]
        if on_plan is not None:
            on_plan(jobs, len(todo))

        def remap(r: JobResult) -> JobResult:
            return replace(r, index=todo[r.index])

        ran = run_jobs(
            [jobs[i] for i in todo],
            fn,
            executor=executor,
            retries=retries,
            progress=(lambda r: progress(remap(r))) if progress is not None else None,
        )
        for r in ran:
            results[todo[r.index]] = remap(r)
        clean_stale(out_root)
        final = [r for r in results if r is not None]
        csv_path, md_path = write_summary(out_root, jobs, final)
    return BatchReport(jobs=jobs, results=final, summary_csv=csv_path, summary_md=md_path)
