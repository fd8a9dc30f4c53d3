"""Executors: one seam to run many independent jobs, sequentially, on a process pool or on Ray.

``run_jobs(jobs, job_fn, *, executor, retries, progress)`` is the whole public API that
``strep batch`` and ``strep bench`` use. ``job_fn`` must be a top-level function of an
importable module (workers import it by name) and the jobs picklable values. Results
come back as :class:`~strep.batch.jobs.JobResult` in the order of ``jobs``.

Three executors behind the :class:`Executor` protocol:

- :class:`SequentialExecutor` runs the jobs one after the other in this process: the
  reference the others must agree with bit for bit. A job that kills its process
  kills the caller too, so it has no retries.
- :class:`PoolExecutor` (default) runs them on a ``concurrent.futures``
  ``ProcessPoolExecutor`` with a ``forkserver`` (Linux) or ``spawn`` context, so no
  worker inherits the caller's threads or locks. When a worker dies the standard pool
  breaks and fails every unfinished future (``BrokenProcessPool``); the executor then
  finds which jobs had *started* (each writes a marker file first), charges the crash
  to the job if it ran alone, otherwise reruns the suspects one at a time in a fresh
  pool to find the culprit, and resubmits jobs that never started free of charge.
- :class:`RayExecutor` submits one Ray task per job (``num_cpus=1``, Ray's own retries
  off); a task whose worker dies raises ``WorkerCrashedError`` for that task alone and
  is resubmitted. ``ray`` is imported only here, lazily.

Jobs that raise are not retried (the exception becomes an ``error``/``invalid``
result, see :func:`~strep.batch.jobs.call_job`); only a dead worker is, at most
``retries`` times, after which the job is ``crashed``. Pool workers run with one BLAS /
OpenMP thread each (unless the caller's environment says otherwise), so N workers use
N cores and do not oversubscribe them.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import sys
import tempfile
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from strep.batch.jobs import JobFn, JobResult, call_job, job_label

Progress = Callable[[JobResult], None]

#: Environment variables a pool worker sets (if unset) before any job imports numpy.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class Executor(Protocol):
    """Runs ``job_fn`` over ``jobs``; calls ``on_done`` once per job as it finishes."""

    name: str

    def run(
        self,
        jobs: Sequence[Any],
        job_fn: JobFn,
        *,
        retries: int,
        on_done: Progress,
    ) -> list[JobResult]: ...


def _crashed(job: Any, index: int, attempts: int, reason: str) -> JobResult:
    return JobResult(
        status="crashed", reason=reason, index=index, label=job_label(job, index), attempts=attempts
    )


# --------------------------------------------------------------------------- sequential


class SequentialExecutor:
    """One job after the other in the calling process (the reference; no crash recovery)."""

    name = "sequential"

    def run(
        self, jobs: Sequence[Any], job_fn: JobFn, *, retries: int, on_done: Progress
    ) -> list[JobResult]:
        results = []
        for i, job in enumerate(jobs):
            result = call_job(job_fn, job, i, 1)
            on_done(result)
            results.append(result)
        return results


# --------------------------------------------------------------------------- process pool


def _init_worker() -> None:
    """Pool initializer: one BLAS/OpenMP thread per worker unless the caller chose."""
    for var in THREAD_ENV:
        os.environ.setdefault(var, "1")


def default_context() -> str:
    """``forkserver`` where it exists (Linux), else ``spawn``; never plain ``fork``."""
    methods = multiprocessing.get_all_start_methods()
    return "forkserver" if "forkserver" in methods and sys.platform != "darwin" else "spawn"


class PoolExecutor:
    """A local ``ProcessPoolExecutor`` with ``workers`` processes and crash recovery."""

    name = "process"

    def __init__(self, workers: int | None = None, *, context: str | None = None) -> None:
        n = workers if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise ValueError(f"workers must be at least 1, got {n}")
        self.workers = n
        self.context = context if context is not None else default_context()

    def run(
        self, jobs: Sequence[Any], job_fn: JobFn, *, retries: int, on_done: Progress
    ) -> list[JobResult]:
        n = len(jobs)
        results: list[JobResult | None] = [None] * n
        crashes = [0] * n  # deaths charged to the job (limited by retries)
        runs = [0] * n  # times the job started and did not finish (its worker died)
        pending = list(range(n))  # run together in one pool
        solo: deque[int] = deque()  # crash suspects: run alone until they finish or use up retries
        ctx = multiprocessing.get_context(self.context)
        started_dir = tempfile.mkdtemp(prefix="strep-pool-")
        try:
            while pending or solo:
                if pending:
                    batch, pending = pending, []
                    workers = min(self.workers, len(batch))
                else:
                    batch, workers = [solo.popleft()], 1
                suspects, unstarted = self._round(
                    jobs, job_fn, batch, runs, workers, ctx, started_dir, results, on_done
                )
                if len(suspects) == 0 and len(unstarted) > 0:
                    # the pool broke before any job started (a worker died while starting
                    # or unpickling): blame every unfinished job, so that this terminates
                    suspects, unstarted = unstarted, []
                pending.extend(unstarted)
                for i in suspects:
                    runs[i] += 1
                if len(suspects) == 1:
                    (i,) = suspects
                    crashes[i] += 1
                    if crashes[i] > retries:
                        dead = _crashed(
                            jobs[i], i, runs[i], f"worker process died {runs[i]} time(s)"
                        )
                        results[i] = dead
                        on_done(dead)
                    else:
                        solo.append(i)
                else:
                    # several jobs were running when a worker died: find the culprit alone
                    solo.extend(suspects)
        finally:
            shutil.rmtree(started_dir, ignore_errors=True)
        assert all(r is not None for r in results)
        return [r for r in results if r is not None]

    def _round(
        self,
        jobs: Sequence[Any],
        job_fn: JobFn,
        batch: list[int],
        runs: list[int],
        workers: int,
        ctx: Any,
        started_dir: str,
        results: list[JobResult | None],
        on_done: Progress,
    ) -> tuple[list[int], list[int]]:
        """Run ``batch`` in one pool; return the crash suspects and the jobs never started."""
        for i in batch:  # forget start marks of earlier rounds
            mark = os.path.join(started_dir, str(i))
            if os.path.exists(mark):
                os.remove(mark)
        broken: list[int] = []
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
        try:
            futures: dict[Future[JobResult], int] = {
                pool.submit(call_job, job_fn, jobs[i], i, runs[i] + 1, started_dir): i
                for i in batch
            }
            remaining = set(futures)
            while remaining:
                done, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = futures[fut]
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken.append(i)
                        continue
                    except Exception as exc:  # the job or its value did not pickle
                        result = JobResult(
                            status="error",
                            reason=f"the pool could not run it: {type(exc).__name__}: {exc}",
                            index=i,
                            label=job_label(jobs[i], i),
                            attempts=runs[i] + 1,
                        )
                    results[i] = result
                    on_done(result)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        suspects = [i for i in broken if os.path.exists(os.path.join(started_dir, str(i)))]
        unstarted = [i for i in broken if i not in suspects]
        return suspects, unstarted


# --------------------------------------------------------------------------- Ray


class RayExecutor:
    """One Ray task per job on the cluster at ``address``.

    ``address``: ``None`` uses the Ray instance this process already joined, or starts
    a local one; ``"auto"`` joins the running cluster on this machine; ``"local"``
    starts a new local instance; anything else is a cluster address (``ray://host:10001``
    or ``host:6379``). A Ray instance this executor started is shut down when it ends.
    Every worker must be able to import ``strep`` and the job function's module.
    """

    name = "ray"

    def __init__(self, address: str | None = None, *, num_cpus_per_job: float = 1.0) -> None:
        self.address = address
        self.num_cpus_per_job = num_cpus_per_job

    def _connect(self) -> bool:
        """Join or start Ray; return True when this call started it (and must stop it)."""
        import ray

        if ray.is_initialized():
            return False
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if self.address is not None and self.address != "local":
            kwargs["address"] = self.address
        try:
            ray.init(**kwargs)
        except ConnectionError as exc:
            from strep.errors import StrepInputError

            raise StrepInputError(f"cannot reach the Ray cluster {self.address!r}: {exc}") from None
        return True

    def run(
        self, jobs: Sequence[Any], job_fn: JobFn, *, retries: int, on_done: Progress
    ) -> list[JobResult]:
        import ray
        from ray.exceptions import (
            LocalRayletDiedError,
            NodeDiedError,
            RayTaskError,
            WorkerCrashedError,
        )

        crash_errors = (WorkerCrashedError, NodeDiedError, LocalRayletDiedError)
        started_here = self._connect()
        try:
            remote = ray.remote(num_cpus=self.num_cpus_per_job, max_retries=0)(call_job)
            n = len(jobs)
            results: list[JobResult | None] = [None] * n
            attempts = [1] * n
            refs = {remote.remote(job_fn, jobs[i], i, 1): i for i in range(n)}
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
                for ref in ready:
                    i = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except crash_errors as exc:
                        if attempts[i] > retries:
                            result = _crashed(
                                jobs[i], i, attempts[i], f"Ray worker died: {type(exc).__name__}"
                            )
                        else:
                            attempts[i] += 1
                            refs[remote.remote(job_fn, jobs[i], i, attempts[i])] = i
                            continue
                    except RayTaskError as exc:  # e.g. the job or its value did not pickle
                        result = JobResult(
                            status="error",
                            reason=f"Ray task failed: {str(exc).splitlines()[0]}",
                            index=i,
                            label=job_label(jobs[i], i),
                            attempts=attempts[i],
                        )
                    results[i] = result
                    on_done(result)
        finally:
            if started_here:
                ray.shutdown()
        return [r for r in results if r is not None]


# --------------------------------------------------------------------------- API


def make_executor(
    kind: str = "process", *, workers: int | None = None, ray_address: str | None = None
) -> Executor:
    """Build an executor by name: ``sequential``, ``process`` (default) or ``ray``."""
    if kind == "sequential":
        return SequentialExecutor()
    if kind == "process":
        return PoolExecutor(workers)
    if kind == "ray":
        return RayExecutor(ray_address)
    raise ValueError(f"unknown executor {kind!r} (sequential, process or ray)")


def run_jobs(
    jobs: Sequence[Any],
    job_fn: JobFn,
    *,
    executor: Executor | str = "process",
    retries: int = 2,
    progress: Progress | None = None,
) -> list[JobResult]:
    """Run ``job_fn(job)`` for every job and return their results in the order of ``jobs``.

    ``job_fn``: a picklable top-level function; ``executor``: an :class:`Executor` or its
    name; ``retries``: how many times a job whose worker process died is run again;
    ``progress``: called with each :class:`JobResult` as it arrives (in completion order).
    """
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    ex = make_executor(executor) if isinstance(executor, str) else executor
    if len(jobs) == 0:
        return []
    results = ex.run(
        jobs,
        job_fn,
        retries=retries,
        on_done=progress if progress is not None else (lambda _r: None),
    )
    if len(results) != len(jobs):
        raise RuntimeError(f"{ex.name} executor returned {len(results)} results for {len(jobs)}")
    return results
