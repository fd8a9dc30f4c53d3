"""``strep batch MANIFEST -o OUT_DIR``: many skill x scene compiles on a process pool or Ray.

Thin command layer over :func:`strep.batch.runner.run_batch`: picks the executor from
the options, shows progress across jobs on stderr (rich), lists the failures with their
reasons, and exits 0 when every plan is feasible, 1 when some are infeasible, 2 for a
bad manifest or bad job input, 3 when a job hit an internal error or its worker kept
dying (3 wins over 2, 2 over 1). numpy, ray and the compiler are imported only when the
command runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add ``strep batch`` to ``app``."""
    app.command("batch")(batch)


def batch(
    manifest: Annotated[
        Path, typer.Argument(help="Batch manifest (YAML): skills, scenes, pairing, settings.")
    ],
    out: Annotated[
        Path, typer.Option("-o", "--out", help="Output folder: one sub-folder per job.")
    ],
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers", "-j", min=1, help="Processes of the local pool (default: the CPU count)."
        ),
    ] = None,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            help="Run on Ray: 'auto' (the running cluster), 'local' (start one) or an address.",
        ),
    ] = None,
    sequential: Annotated[
        bool,
        typer.Option(
            "--sequential", help="Run the jobs one by one in this process (the reference)."
        ),
    ] = False,
    retries: Annotated[
        int, typer.Option("--retries", min=0, help="Reruns of a job whose worker process died.")
    ] = 2,
    force: Annotated[
        bool, typer.Option("--force", help="Rerun jobs that are already done.")
    ] = False,
    probe: Annotated[
        bool,
        typer.Option(
            "--probe",
            help="Run a quick numpy probe per pair instead of compiling (checks an executor).",
        ),
    ] = False,
) -> None:
    """Compile every skill x scene pair of MANIFEST into OUT/<skill>__<scene>/ plus a summary."""
    from rich.console import Console

    from strep.batch.executors import Executor, PoolExecutor, RayExecutor, SequentialExecutor
    from strep.batch.jobs import JobResult
    from strep.batch.plan import PairJob
    from strep.batch.runner import run_batch
    from strep.errors import StrepInputError

    if sum([ray is not None, sequential, workers is not None]) > 1:
        raise StrepInputError("choose one of --ray, --sequential and --workers")
    executor: Executor
    if ray is not None:
        executor = RayExecutor(ray)
    elif sequential:
        executor = SequentialExecutor()
    else:
        executor = PoolExecutor(workers)

    job_fn = None
    if probe:
        from strep.batch.probe import probe_pair_job

        job_fn = probe_pair_job

    console = Console(stderr=True)
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    bar = Progress(
        TextColumn("[bold]batch[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )
    task_id = None

    def on_plan(jobs: list[PairJob], n_todo: int) -> None:
        nonlocal task_id
        done = len(jobs) - n_todo
        console.print(
            f"{len(jobs)} jobs, {done} already done, {n_todo} to run on the "
            f"{executor.name} executor"
        )
        task_id = bar.add_task("", total=n_todo)

    def on_result(result: JobResult) -> None:
        if task_id is not None:
            bar.update(task_id, advance=1, description=f"{result.label}: {result.status}")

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
    raise typer.Exit(report.exit_code)
