"""``strep batch MANIFEST -o OUT_DIR``: many skill x scene compiles on a process pool or Ray.

Thin command layer over :func:`strep.batch.runner.run_batch`: picks the executor from
the options, shows progress across jobs on stderr (rich), lists the failures with their
reasons, and exits 0 when every plan is feasible, 1 when some are infeasible, 2 for a
bad manifest or bad job input, 3 when a job hit an internal error or its worker kept
dying (3 wins over 2, 2 over 1). numpy, ray and the compiler are imported only when the
command runs.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress, TaskID

    from strep.batch.executors import Executor
    from strep.batch.jobs import JobResult
    from strep.batch.plan import PairJob
    from strep.batch.runner import BatchReport


def register(app: typer.Typer) -> None:
    """Add ``strep batch`` to ``app``."""
    app.command("batch")(batch)


ManifestArg = Annotated[
    Path, typer.Argument(help="Batch manifest (YAML): skills, scenes, pairing, settings.")
]
OutOpt = Annotated[Path, typer.Option("-o", "--out", help="Output folder: one sub-folder per job.")]
WorkersOpt = Annotated[
    int | None,
    typer.Option(
        "--workers", "-j", min=1, help="Processes of the local pool (default: the CPU count)."
    ),
]
RayOpt = Annotated[
    str | None,
    typer.Option(
        "--ray",
        help="Run on Ray: 'auto' (the running cluster), 'local' (start one) or an address.",
    ),
]
SequentialOpt = Annotated[
    bool,
    typer.Option("--sequential", help="Run the jobs one by one in this process (the reference)."),
]
RetriesOpt = Annotated[
    int, typer.Option("--retries", min=0, help="Reruns of a job whose worker process died.")
]
ForceOpt = Annotated[bool, typer.Option("--force", help="Rerun jobs that are already done.")]
ProbeOpt = Annotated[
    bool,
    typer.Option(
        "--probe",
        help="Run a quick numpy probe per pair instead of compiling (checks an executor).",
    ),
]


def batch(
    manifest: ManifestArg,
    out: OutOpt,
    workers: WorkersOpt = None,
    ray: RayOpt = None,
    sequential: SequentialOpt = False,
    retries: RetriesOpt = 2,
    force: ForceOpt = False,
    probe: ProbeOpt = False,
) -> None:
    """Compile every skill x scene pair of MANIFEST into OUT/<skill>__<scene>/ plus a summary."""
    from rich.console import Console

    from strep.batch.runner import run_batch

    executor = _executor(ray, sequential, workers)
    job_fn = None
    if probe:
        from strep.batch.probe import probe_pair_job

        job_fn = probe_pair_job

    console = Console(stderr=True)
    bar = _progress_bar(console)
    on_plan, on_result = _progress_callbacks(bar, console, executor.name)
    with bar:
        report = run_batch(
            manifest,
            out,
            executor=executor,
            retries=retries,
            job_fn=job_fn,
            force=force,
            on_plan=on_plan,
            progress=on_result,
        )
    _print_outcome(report, console)
    raise typer.Exit(report.exit_code)


def _executor(ray: str | None, sequential: bool, workers: int | None) -> Executor:
    """The executor the options choose (exit 2 when more than one is chosen): Ray, this
    process, or a local pool of ``workers`` processes (default: the CPU count)."""
    from strep.batch.executors import PoolExecutor, RayExecutor, SequentialExecutor
    from strep.errors import StrepInputError

    if sum([ray is not None, sequential, workers is not None]) > 1:
        raise StrepInputError("choose one of --ray, --sequential and --workers")
    if ray is not None:
        return RayExecutor(ray)
    if sequential:
        return SequentialExecutor()
    return PoolExecutor(workers)


def _progress_bar(console: Console) -> Progress:
    """The rich progress bar across jobs (on ``console``): label and status of the last job."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("[bold]batch[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


def _progress_callbacks(
    bar: Progress, console: Console, executor_name: str
) -> tuple[Callable[[list[PairJob], int], None], Callable[[JobResult], None]]:
    """``run_batch``'s ``on_plan`` (prints the job counts, adds the bar's task) and
    ``progress`` (advances the bar by one finished job)."""
    task_id: TaskID | None = None

    def on_plan(jobs: list[PairJob], n_todo: int) -> None:
        nonlocal task_id
        done = len(jobs) - n_todo
        console.print(
            f"{len(jobs)} jobs, {done} already done, {n_todo} to run on the "
            f"{executor_name} executor"
        )
        task_id = bar.add_task("", total=n_todo)

    def on_result(result: JobResult) -> None:
        if task_id is not None:
            bar.update(task_id, advance=1, description=f"{result.label}: {result.status}")

    return on_plan, on_result


def _print_outcome(report: BatchReport, console: Console) -> None:
    """The failures with their reasons (stderr) and the one-line summary (stdout)."""
    counts = {s: report.count(s) for s in ("ok", "infeasible", "invalid", "error", "crashed")}
    failures = report.failures
    if len(failures) > 0:
        console.print(f"[bold]{len(failures)} job(s) not ok:[/]")
        for r in failures:
            console.print(f"  {r.label}: {r.status}: {r.reason or ''}", markup=False)
    parts = ", ".join(f"{n} {s}" for s, n in counts.items() if n > 0)
    typer.echo(
        f"{len(report.results)} jobs ({parts}); ran {report.ran}; summary: {report.summary_md}"
    )
