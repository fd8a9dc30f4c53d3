"""``strep bench``: the paper's evaluation in the synthetic world (see docs/benchmark.md)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add ``strep bench`` to ``app``."""

    @app.command("bench")
    def bench(
        out: Annotated[Path, typer.Option("-o", "--out", help="output directory")] = Path(
            "bench_out"
        ),
        quick: Annotated[
            bool, typer.Option("--quick", help="a subset: one demo and one deployment per task")
        ] = False,
        protocol: Annotated[
            list[str] | None,
            typer.Option(
                "--protocol",
                "-p",
                help="protocols to run: I, II, III (default all three)",
            ),
        ] = None,
        task: Annotated[
            list[str] | None, typer.Option("--task", "-t", help="limit to these tasks")
        ] = None,
        workers: Annotated[
            int, typer.Option("--workers", "-w", min=1, help="local worker processes")
        ] = 2,
        ray: Annotated[
            str | None, typer.Option("--ray", help="run on Ray: 'auto' or an address")
        ] = None,
        physics: Annotated[
            bool,
            typer.Option("--physics", help="also execute every plan on the simulated Panda"),
        ] = False,
        tracker: Annotated[
            str,
            typer.Option(
                "--tracker", help="source flows' tracker profile: dense | object-only | metric"
            ),
        ] = "dense",
        depth_model: Annotated[
            str | None,
            typer.Option(
                "--depth-model",
                help="source flows' depth error: scale | affine | inverse-affine | drift",
            ),
        ] = None,
        ablation: Annotated[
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
        ] = None,
        vlm_level: Annotated[
            list[str] | None,
            typer.Option(
                "--vlm-level",
                help="protocols I and II again with an imperfect VLM: mild, moderate, severe, "
                "or one kind of a level's errors alone: LEVEL-windows, LEVEL-cues, "
                "LEVEL-policy, LEVEL-grasp (e.g. severe-windows)",
            ),
        ] = None,
        vlm_only: Annotated[
            bool,
            typer.Option(
                "--vlm-only",
                help="run only the --vlm-level runs, not the exact protocols themselves",
            ),
        ] = False,
        method: Annotated[
            list[str] | None,
            typer.Option(
                "--method",
                "-m",
                help="protocol I: run only these methods: strep, novaflow, dream2flow",
            ),
        ] = None,
        demos: Annotated[
            int | None,
            typer.Option(
                "--demos", min=1, max=5, help="protocol I: the first N demonstrations per task"
            ),
        ] = None,
        generalization: Annotated[
            bool,
            typer.Option(
                "--generalization",
                help="the generalization protocol instead: sampled cameras, layouts, tracker "
                "profiles, depth models and the new tasks (docs/benchmark.md)",
            ),
        ] = False,
        n_trials: Annotated[
            int, typer.Option("--trials", min=1, help="generalization: number of trials")
        ] = 44,
        seed: Annotated[int, typer.Option("--seed", help="generalization: base seed")] = 1000,
        trial_index: Annotated[
            list[int] | None,
            typer.Option(
                "--trial-index",
                help="generalization: run only this trial of the protocol (as in the full "
                "run: same seed and axes; repeatable)",
            ),
        ] = None,
        flow: Annotated[
            str,
            typer.Option(
                "--flow",
                help="source flows: synthetic (the world's tracker error model) or tracked "
                "(the classical tracker on the rendered video, docs/track.md)",
            ),
        ] = "synthetic",
        from_results: Annotated[
            list[Path] | None,
            typer.Option(
                "--from-results",
                help="run nothing: write the report in -o from these results.json / "
                "trials.partial.jsonl files of earlier runs, merged (repeatable)",
            ),
        ] = None,
    ) -> None:
        """Run the simulated six-task benchmark against NovaFlow- and Dream2Flow-style
        baselines and write tables, charts and failure reasons to OUT."""
        from rich.console import Console

        from strep.batch.executors import PoolExecutor, RayExecutor, SequentialExecutor
        from strep.bench.report import write_report
        from strep.bench.runner import ABLATIONS, TASKS, run_bench
        from strep.errors import StrepInputError

        if flow not in ("synthetic", "tracked"):
            raise StrepInputError(f"unknown --flow {flow!r}: choose synthetic or tracked")
        if flow != "synthetic" and generalization:
            raise StrepInputError("--flow tracked applies to protocols I-III, not --generalization")
        protocol = protocol if protocol is not None else ["I", "II", "III"]
        task = task or []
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
        from strep.world import world_noise

        world_noise(tracker, depth_model)  # a bad name is an input error before any work
        ablation = ablation or []
        if "all" in ablation:
            ablation = list(ABLATIONS)
        bad_ab = [a for a in ablation if a not in ABLATIONS]
        if bad_ab:
            raise StrepInputError(
                f"unknown ablation {bad_ab[0]!r}: choose from {', '.join(ABLATIONS)}"
            )
        from strep.world.vlm_errors import VLM_LEVELS

        vlm_level = vlm_level or []
        bad_vlm = [v for v in vlm_level if v not in VLM_LEVELS]
        if bad_vlm:
            raise StrepInputError(
                f"unknown VLM error level {bad_vlm[0]!r}: choose from {', '.join(VLM_LEVELS)}"
            )
        if vlm_only and not vlm_level:
            raise StrepInputError("--vlm-only needs at least one --vlm-level")
        from strep.bench.runner import ALL_METHODS

        bad_m = [m for m in method or [] if m not in ALL_METHODS]
        if bad_m:
            raise StrepInputError(
                f"unknown method {bad_m[0]!r}: choose from {', '.join(ALL_METHODS)}"
            )
        console = Console(stderr=True)
        command = "strep bench " + " ".join(sys.argv[2:])
        if from_results:
            from strep.bench.report import load_trials

            merged = load_trials(from_results)
            report = write_report(out, merged, command=command.strip())
            ok = sum(bool(t["success"]) for t in merged)
            console.print(f"{ok}/{len(merged)} trials (merged); report: {report}")
            if any(t.get("physics") for t in merged):  # a --physics run's trials
                from strep.sim.report import write_physics_report

                path = write_physics_report(out, merged, command.strip())
                console.print(f"under physics: {path}")
            return
        out.mkdir(parents=True, exist_ok=True)
        partial = out / "trials.partial.jsonl"
        partial.write_text("", encoding="utf-8")
        executor: object
        if ray is not None:
            executor = RayExecutor(None if ray == "auto" else ray)
        elif workers == 1:
            executor = SequentialExecutor()
        else:
            executor = PoolExecutor(workers)
        done = {"n": 0}

        def progress(result: object) -> None:
            done["n"] += 1
            value = getattr(result, "value", None) or []
            with partial.open("a", encoding="utf-8") as fh:  # a stopped run keeps its trials
                for t in value:
                    fh.write(json.dumps(t) + "\n")
            ok = ", ".join(
                f"{t['method']}{'/' + t['ablation'] if t.get('ablation') else ''}: "
                f"{'ok' if t['success'] else 'fail'}"
                + (
                    f" (physics {'ok' if t['physics']['success'] else 'fail'})"
                    if t.get("physics")
                    else ""
                )
                for t in value
            )
            console.print(f"[{done['n']}] {getattr(result, 'label', '')} {ok}")

        if generalization:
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
            command = "strep bench " + " ".join(sys.argv[2:])
            report = write_generalization(out, records, command=command.strip())
            ok = sum(bool(t["success"]) for t in records)
            console.print(f"{ok}/{len(records)} trials succeeded; report: {report}")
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
        report = write_report(out, trials, command=command.strip())
        ok = sum(bool(t["success"]) for t in trials)
        console.print(f"{ok}/{len(trials)} trials succeeded; report: {report}")
        if physics:
            from strep.sim.report import write_physics_report

            path = write_physics_report(out, trials, command.strip())
            ok = sum(bool((t.get("physics") or {}).get("success")) for t in trials)
            console.print(f"under physics {ok}/{len(trials)} succeeded; report: {path}")
