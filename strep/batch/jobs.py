"""What a job is to the executors: any picklable value, a top-level function, a ``JobResult``.

The executors (``strep.batch.executors``) run ``job_fn(job)`` for many jobs, in this
process, on a local process pool or on Ray. This module holds the parts every executor
shares: the result record and :func:`call_job`, the wrapper that runs one job inside a
worker, times it and turns a raised exception into a failed result, so that one job's
error never disturbs the others. A worker process that *dies* (``os._exit``, a
segfault, the OOM killer) cannot report anything; the executors detect that and retry.

A ``job_fn`` may return a :class:`JobResult` itself (to report ``infeasible`` or
``invalid`` with a reason, as the compile job does) or any other picklable value, which
becomes ``JobResult(status="ok", value=...)``.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

#: ``ok`` done and feasible; ``infeasible`` done, the plan is infeasible (outputs explain
#: why); ``invalid`` bad input (StrepInputError); ``error`` the job raised another
#: exception (a bug); ``crashed`` its worker process died more often than retries allow.
Status = Literal["ok", "infeasible", "invalid", "error", "crashed"]

#: Statuses after which a job counts as done and is not rerun.
DONE_STATUSES: frozenset[str] = frozenset({"ok", "infeasible"})

JobFn = Callable[[Any], Any]


@dataclass(frozen=True)
class JobResult:
    """The outcome of one job.

    ``index`` is the job's position in the list given to ``run_jobs`` (results come back
    in that order); ``attempts`` counts the worker processes the job needed (1 unless
    a worker died, 0 for a job served from a previous run: ``cached=True``);
    ``seconds`` is the wall time of its last attempt inside the worker (for a cached
    job, the time the run that made it took); ``value`` is whatever
    the job function produced (JSON-safe for the compile job, any picklable value
    otherwise).
    """

    status: Status
    value: Any = None
    reason: str | None = None
    index: int = -1
    label: str = ""
    attempts: int = 1
    seconds: float = 0.0
    worker: str = ""
    cached: bool = False

    @property
    def done(self) -> bool:
        """True when the job finished (feasible or not) and need not run again."""
        return self.status in DONE_STATUSES


def job_label(job: Any, index: int) -> str:
    """A short human name of a job: its ``label`` or ``name`` attribute, else ``#index``."""
    for attr in ("label", "name"):
        value = getattr(job, attr, None)
        if isinstance(value, str) and value != "":
            return value
    return f"#{index}"


def call_job(
    job_fn: JobFn, job: Any, index: int, attempt: int, started_dir: str | None = None
) -> JobResult:
    """Run ``job_fn(job)`` inside a worker and return its :class:`JobResult`.

    ``started_dir``: if given, an empty file ``<started_dir>/<index>`` is created before
    the job runs, so that the process-pool executor can tell which jobs were running
    when a worker died. Exceptions become ``invalid`` (``StrepInputError``) or ``error``
    results; ``BaseException``s that are not ``Exception`` (KeyboardInterrupt,
    SystemExit) propagate.
    """
    from strep.errors import StrepInputError

    if started_dir is not None:
        Path(started_dir, str(index)).touch()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        value = job_fn(job)
    except StrepInputError as exc:
        result = JobResult(status="invalid", reason=str(exc))
    except Exception as exc:
        result = JobResult(status="error", reason=f"{type(exc).__name__}: {exc}")
    else:
        result = value if isinstance(value, JobResult) else JobResult(status="ok", value=value)
    return dataclasses.replace(
        result,
        index=index,
        label=job_label(job, index),
        attempts=attempt,
        seconds=time.perf_counter() - t0,
        worker=worker,
        cached=False,
    )
