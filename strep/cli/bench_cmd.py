"""``strep bench``: the paper's evaluation in the synthetic world (see docs/benchmark.md)."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:
    from rich.console import Console


def register(app: typer.Typer) -> None:
    """Add ``strep bench`` to ``app``."""
    app.command("bench")(bench)


OutOpt = Annotated[Path, typer.Option("-o", "--out", help="output directory")]
QuickOpt = Annotated[
    bool, typer.Option("--quick", help="a subset: one demo and one deployment per task")
]
ProtocolOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--protocol",
        "-p",
        help="protocols to run: I, II, III (default all three)",
    ),
]
TaskOpt = Annotated[list[str] | None, typer.Option("--task", "-t", help="limit to these tasks")]
WorkersOpt = Annotated[int, typer.Option("--workers", "-w", min=1, help="local worker processes")]
RayOpt = Annotated[str | None, typer.Option("--ray", help="run on Ray: 'auto' or an address")]
PhysicsOpt = Annotated[
    bool,
    typer.Option("--physics", help="also execute every plan on the simulated Panda"),
]
TrackerOpt = Annotated[
    str,
    typer.Option("--tracker", help="source flows' tracker profile: dense | object-only | metric"),
]
DepthModelOpt = Annotated[
    str | None,
    typer.Option(
        "--depth-model",
        help="source flows' depth error: scale | affine | inverse-affine | drift",
    ),
]
AblationOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--ablation",
        "-a",
        help="ablations to add (each runs in its protocols, on the same cases): "
        "twin-plain, twin-flipped, no-joint-retreat, phases-merged, target-ref-off, "
        "orientation-full, orientation-free, scene-term-off, d2f-per-particle, "
        "d2f-orientation, d2f-smooth-low, d2f-full-rate, d2f-orientation-dense; "
        "'all' for every one",
    ),
]
VlmLevelOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--vlm-level",
        help="protocols I and II again with an imperfect VLM: mild, moderate, severe, "
        "or one kind of a level's errors alone: LEVEL-windows, LEVEL-cues, "
        "LEVEL-policy, LEVEL-grasp (e.g. severe-windows)",
    ),
]
VlmOnlyOpt = Annotated[
    bool,
    typer.Option(
        "--vlm-only",
        help="run only the --vlm-level runs, not the exact protocols themselves",
    ),
]
MethodOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--method",
        "-m",
        help="protocol I: run only these methods: strep, novaflow, dream2flow",
    ),
]
DemosOpt = Annotated[
    int | None,
    typer.Option("--demos", min=1, max=5, help="protocol I: the first N demonstrations per task"),
]
GeneralizationOpt = Annotated[
    bool,
    typer.Option(
        "--generalization",
        help="the generalization protocol instead: sampled cameras, layouts, tracker "
        "profiles, depth models and the new tasks (docs/benchmark.md)",
    ),
]
TrialsOpt = Annotated[int, typer.Option("--trials", min=1, help="generalization: number of trials")]
SeedOpt = Annotated[int, typer.Option("--seed", help="generalization: base seed")]
TrialIndexOpt = Annotated[
    list[int] | None,
    typer.Option(
        "--trial-index",
        help="generalization: run only this trial of the protocol (as in the full "
        "run: same seed and axes; repeatable)",
    ),
]
FlowOpt = Annotated[
    str,
    typer.Option(
        "--flow",
        help="source flows: synthetic (the world's tracker error model) or tracked "
        "(the classical tracker on the rendered video, docs/track.md)",
    ),
]
FromResultsOpt = Annotated[
    list[Path] | None,
    typer.Option(
        "--from-results",
        help="run nothing: write the report in -o from these results.json / "
        "trials.partial.jsonl files of earlier runs, merged (repeatable)",
    ),
]


def bench(
    out: OutOpt = Path("bench_out"),
    quick: QuickOpt = False,
    protocol: ProtocolOpt = None,
    task: TaskOpt = None,
    workers: WorkersOpt = 2,
    ray: RayOpt = None,
    physics: PhysicsOpt = False,
    tracker: TrackerOpt = "dense",
    depth_model: DepthModelOpt = None,
    ablation: AblationOpt = None,
    vlm_level: VlmLevelOpt = None,
    vlm_only: VlmOnlyOpt = False,
    method: MethodOpt = None,
    demos: DemosOpt = None,
    generalization: GeneralizationOpt = False,
    n_trials: TrialsOpt = 44,
    seed: SeedOpt = 1000,
    trial_index: TrialIndexOpt = None,
    flow: FlowOpt = "synthetic",
    from_results: FromResultsOpt = None,
) -> None:
    """Run the simulated six-task benchmark against NovaFlow- and Dream2Flow-style
    baselines and write tables, charts and failure reasons to OUT."""
    from rich.console import Console

    from strep.bench.runner import TASKS, run_bench

    protocol = protocol if protocol is not None else ["I", "II", "III"]
    task = task or []
    _check_selection(flow, generalization, protocol, task, trial_index, n_trials)
    ablation, vlm_level = _check_variants(tracker, depth_model, ablation, vlm_level, vlm_only)
    _check_methods(method)
    console = Console(stderr=True)
    command = ("strep bench " + " ".join(sys.argv[2:])).strip()
    if from_results:
        _report_merged(out, from_results, command, console)
        return
    out.mkdir(parents=True, exist_ok=True)
    partial = out / "trials.partial.jsonl"
    partial.write_text("", encoding="utf-8")
    executor = _executor(ray, workers)
    progress = _progress_printer(partial, console)
    if generalization:
        _run_generalization(
            out, n_trials, seed, task, trial_index, executor, progress, command, console
        )
        return
    trials = run_bench(
        out,
        quick=quick,
        protocols=tuple(protocol),
        executor=executor,
        tasks=tuple(task) if task else TASKS,
        progress=progress,
        physics=physics,
        tracker=tracker,
        depth_model=depth_model,
        ablations=tuple(ablation),
        flow=flow,
        vlm_levels=tuple(vlm_level),
        vlm_only=vlm_only,
        methods=tuple(method) if method else None,
        demos=demos,
    )
    _report_trials(out, trials, command, physics, console)


def _check_selection(
    flow: str,
    generalization: bool,
    protocol: list[str],
    task: list[str],
    trial_index: list[int] | None,
    n_trials: int,
) -> None:
    """Exit 2 on a bad --flow, --protocol, --task or --trial-index (before any work)."""
    from strep.bench.runner import TASKS
    from strep.errors import StrepInputError

    if flow not in ("synthetic", "tracked"):
        raise StrepInputError(f"unknown --flow {flow!r}: choose synthetic or tracked")
    if flow != "synthetic" and generalization:
        raise StrepInputError("--flow tracked applies to protocols I-III, not --generalization")
    bad = [p for p in protocol if p not in ("I", "II", "III")]
    if bad:
        raise StrepInputError(f"unknown protocol {bad[0]!r}: choose from I, II, III")
    known = TASKS
    if generalization:  # the protocol also samples the world's new tasks
        from strep.world import ALL_TASKS as known
    unknown = [t for t in task if t not in known]
    if unknown:
        raise StrepInputError(f"unknown task {unknown[0]!r}: choose from {', '.join(known)}")
    if trial_index and not generalization:
        raise StrepInputError("--trial-index selects trials of --generalization only")
    bad_i = [i for i in trial_index or [] if not 0 <= i < n_trials]
    if bad_i:
        raise StrepInputError(
            f"--trial-index {bad_i[0]}: the protocol has trials 0..{n_trials - 1} "
            f"(--trials {n_trials})"
        )


def _check_variants(
    tracker: str,
    depth_model: str | None,
    ablation: list[str] | None,
    vlm_level: list[str] | None,
    vlm_only: bool,
) -> tuple[list[str], list[str]]:
    """Exit 2 on a bad tracker profile, depth model, --ablation or --vlm-level; returns the
    ablations ('all' expanded) and the VLM error levels to run."""
    from strep.bench.runner import ABLATIONS
    from strep.errors import StrepInputError
    from strep.world import world_noise
    from strep.world.vlm_errors import VLM_LEVELS

    world_noise(tracker, depth_model)  # a bad name is an input error before any work
    ablation = ablation or []
    if "all" in ablation:
        ablation = list(ABLATIONS)
    bad_ab = [a for a in ablation if a not in ABLATIONS]
    if bad_ab:
        raise StrepInputError(f"unknown ablation {bad_ab[0]!r}: choose from {', '.join(ABLATIONS)}")
    vlm_level = vlm_level or []
    bad_vlm = [v for v in vlm_level if v not in VLM_LEVELS]
    if bad_vlm:
        raise StrepInputError(
            f"unknown VLM error level {bad_vlm[0]!r}: choose from {', '.join(VLM_LEVELS)}"
        )
    if vlm_only and not vlm_level:
        raise StrepInputError("--vlm-only needs at least one --vlm-level")
    return ablation, vlm_level


def _check_methods(method: list[str] | None) -> None:
    """Exit 2 on a --method that is not one of the protocol I methods."""
    from strep.bench.runner import ALL_METHODS
    from strep.errors import StrepInputError

    bad_m = [m for m in method or [] if m not in ALL_METHODS]
    if bad_m:
        raise StrepInputError(f"unknown method {bad_m[0]!r}: choose from {', '.join(ALL_METHODS)}")


def _report_merged(out: Path, from_results: list[Path], command: str, console: Console) -> None:
    """--from-results: write the report (and the physics report of a --physics run's
    trials) in ``out`` from earlier runs' trials, merged, running nothing."""
    from strep.bench.report import load_trials, write_report

    merged = load_trials(from_results)
    report = write_report(out, merged, command=command)
    ok = sum(bool(t["success"]) for t in merged)
    console.print(f"{ok}/{len(merged)} trials (merged); report: {report}")
    if any(t.get("physics") for t in merged):  # a --physics run's trials
        from strep.sim.report import write_physics_report

        path = write_physics_report(out, merged, command)
        console.print(f"under physics: {path}")


def _executor(ray: str | None, workers: int) -> object:
    """The jobs' executor: Ray (``ray`` 'auto' or an address), in-process for one worker,
    else a local pool of ``workers`` processes."""
    from strep.batch.executors import PoolExecutor, RayExecutor, SequentialExecutor

    if ray is not None:
        return RayExecutor(None if ray == "auto" else ray)
    if workers == 1:
        return SequentialExecutor()
    return PoolExecutor(workers)


def _progress_printer(partial: Path, console: Console) -> Callable[[object], None]:
    """A progress callback per finished job: appends its trials to ``partial`` (so a
    stopped run keeps them) and prints one line of outcomes to ``console``."""
    done = {"n": 0}

    def progress(result: object) -> None:
        done["n"] += 1
        value = getattr(result, "value", None) or []
        with partial.open("a", encoding="utf-8") as fh:  # a stopped run keeps its trials
            for t in value:
                fh.write(json.dumps(t) + "\n")
        ok = ", ".join(_outcome(t) for t in value)
        console.print(f"[{done['n']}] {getattr(result, 'label', '')} {ok}")

    return progress


def _outcome(t: dict[str, Any]) -> str:
    """'method[/ablation]: ok|fail[ (physics ok|fail)]' of one trial record."""
    return (
        f"{t['method']}{'/' + t['ablation'] if t.get('ablation') else ''}: "
        f"{'ok' if t['success'] else 'fail'}"
        + (f" (physics {'ok' if t['physics']['success'] else 'fail'})" if t.get("physics") else "")
    )


def _run_generalization(
    out: Path,
    n_trials: int,
    seed: int,
    task: list[str],
    trial_index: list[int] | None,
    executor: object,
    progress: Callable[[object], None],
    command: str,
    console: Console,
) -> None:
    """--generalization: run the protocol's trials and write its report in ``out``."""
    from strep.bench.generalization import run_generalization, write_generalization

    records = run_generalization(
        out,
        n=n_trials,
        seed=seed,
        tasks=tuple(task) or None,
        indices=trial_index,
        executor=executor,
        progress=progress,
    )
    report = write_generalization(out, records, command=command)
    ok = sum(bool(t["success"]) for t in records)
    console.print(f"{ok}/{len(records)} trials succeeded; report: {report}")


def _report_trials(
    out: Path, trials: list[dict[str, Any]], command: str, physics: bool, console: Console
) -> None:
    """Write the protocols' report (and with ``physics`` the physics report) in ``out``."""
    from strep.bench.report import write_report

    report = write_report(out, trials, command=command)
    ok = sum(bool(t["success"]) for t in trials)
    console.print(f"{ok}/{len(trials)} trials succeeded; report: {report}")
    if physics:
        from strep.sim.report import write_physics_report

        path = write_physics_report(out, trials, command)
        ok = sum(bool((t.get("physics") or {}).get("success")) for t in trials)
        console.print(f"under physics {ok}/{len(trials)} succeeded; report: {path}")
