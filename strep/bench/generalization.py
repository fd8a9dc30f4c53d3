"""The generalization protocol: strep over the world's axes, not over its own fixed cases.

Every trial samples, with a fixed seed, one point of each axis of the generator:

- task: the paper's six and the new tasks (``strep.world.NEW_TASKS``), in turn;
- camera: a mount sampled per scene (``strep.world.cameras``; the source and the
  deployment are filmed from different mounts);
- poses: the source layout and the deployment layout drawn from the task's whole range;
- demonstration: one of the five, and the deployment variant's seed stream;
- tracker profile and depth error model, when the flow generator offers them
  (``strep.world.flow`` ``TRACKER_PROFILES`` / ``DEPTH_MODELS``, made into the world's
  noise by ``strep.world.case.world_noise``; the ``metric`` profile has no depth model);
  otherwise the world's default flow (recorded as ``dense`` / ``default``).

A trial runs the whole pipeline (acquire, adapt with grasp selection, compile) and
succeeds when the task check (:mod:`strep.bench.checks`, the new tasks' checks in
:mod:`strep.bench.new_task_checks`) and the robot checks pass. Failure reasons are
kept per trial. Frames: world = Panda base, metres.
"""

from __future__ import annotations

import itertools
import shutil
import time
import traceback
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: default number of trials (four per task over the eleven tasks)
N_TRIALS = 44
BASE_SEED = 1000


def flow_axes() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(tracker profiles, depth error models) the flow generator offers, if any."""
    from strep.world import case, flow

    if not hasattr(case, "world_noise"):
        return (), ()
    profiles = tuple(getattr(flow, "TRACKER_PROFILES", ()) or ())
    models = tuple(getattr(flow, "DEPTH_MODELS", ()) or ())
    return profiles, models


@dataclass(frozen=True)
class GenJob:
    """One generalization trial: which point of every axis it samples."""

    index: int
    task: str
    seed: int
    demo: int
    variant: int
    work_dir: str
    camera: str = "random"
    poses: str = "random"
    tracker: str | None = None
    depth_model: str | None = None

    @property
    def name(self) -> str:
        return f"G{self.index:03d}_{self.task}_s{self.seed}"


@dataclass
class GenTrial:
    """The outcome of strep on one generalization trial, with the axes it sampled."""

    protocol: str
    index: int
    task: str
    geometry: str
    new_task: bool
    seed: int
    demo: int
    variant: int
    tracker: str
    depth_model: str
    camera: dict[str, Any] = field(default_factory=dict)
    method: str = "strep"
    success: bool = False
    reasons: list[str] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0


def generalization_jobs(
    work_dir: Path,
    *,
    n: int = N_TRIALS,
    seed: int = BASE_SEED,
    tasks: Sequence[str] | None = None,
    indices: Sequence[int] | None = None,
) -> list[GenJob]:
    """``n`` trials, tasks in turn, every other axis fixed by ``seed`` (deterministic).

    ``indices``: only these trials of the ``n`` (each exactly as in the full protocol: a
    failing trial is re-run by its index); an index outside ``0..n-1`` is an input error.
    """
    from strep.world import ALL_TASKS

    tasks = tuple(tasks or ALL_TASKS)
    profiles, models = flow_axes()
    rng = np.random.default_rng(np.random.SeedSequence([seed, 13]))
    jobs = []
    flat = 0  # trials with a non-metric profile so far: they cycle through the depth models
    for i in range(n):
        task = tasks[i % len(tasks)]
        # stratified: profiles in turn (coprime with the task count, so every task meets
        # several), depth models in turn over the non-metric trials (metric depth has none);
        # the error magnitudes are drawn by the flow generator from the trial's seed
        tracker = profiles[i % len(profiles)] if profiles else None
        depth_model = None
        if models and tracker != "metric":
            depth_model = models[(flat // 2 + flat) % len(models)]  # crossed with profiles
            flat += 1
        jobs.append(
            GenJob(
                index=i,
                task=task,
                seed=seed + i,
                demo=int(rng.integers(0, 5)),
                variant=int(rng.integers(1, 6)),
                work_dir=str(work_dir),
                tracker=tracker,
                depth_model=depth_model,
            )
        )
    if indices is not None:
        from strep.errors import StrepInputError

        bad = [i for i in indices if not 0 <= i < n]
        if bad:
            raise StrepInputError(
                f"--trial-index {bad[0]}: the protocol has trials 0..{n - 1} (--trials {n})"
            )
        wanted = set(indices)
        jobs = [j for j in jobs if j.index in wanted]
    return jobs


def _generate(job: GenJob, root: Path) -> None:
    from strep.world import case as world_case
    from strep.world import generate_case

    noise = None
    if job.tracker is not None:  # the flow generator's axes (strep.world.case.world_noise)
        noise = world_case.world_noise(job.tracker, job.depth_model)  # type: ignore[attr-defined]
    generate_case(
        job.task,
        root,
        variant=job.variant,
        demo=job.demo,
        seed=job.seed,
        camera=job.camera,
        poses=job.poses,
        noise=noise,
    )


def run_generalization_job(job: GenJob, *, keep: bool = False) -> list[dict[str, Any]]:
    """Generate the case, run strep on it, check it: ``[record]``, a JSON-safe
    :class:`GenTrial` (a list, like the other protocols' jobs, one per method).

    ``keep``: leave the trial's case and strep's output in ``work_dir/name`` (to inspect
    a failure) instead of removing them."""
    from strep.bench.checks import check_task
    from strep.bench.methods import CaseDirs, MethodFailed, run_method
    from strep.bench.robot_checks import check_robot
    from strep.stages.acquire import acquire
    from strep.world import NEW_TASKS, load_truth
    from strep.world.tasks import ALL_TASK_DEFS

    root = Path(job.work_dir) / job.name
    shutil.rmtree(root, ignore_errors=True)
    trial = GenTrial(
        protocol="G",
        index=job.index,
        task=job.task,
        geometry=ALL_TASK_DEFS[job.task].geometry,
        new_task=job.task in NEW_TASKS,
        seed=job.seed,
        demo=job.demo,
        variant=job.variant,
        tracker=job.tracker or "dense",
        depth_model=job.depth_model or "default",
    )
    start = time.perf_counter()
    try:
        _generate(job, root)
        truth = load_truth(root)
        trial.camera = {
            k: truth.axes[k] for k in ("source_mount", "deploy_mount") if k in truth.axes
        }
        skill = root / "skill"
        acquire(root / "source", skill, force=True)
        case = CaseDirs(root=root, source=root / "source", deploy=root / "deploy", skill=skill)
    except Exception as exc:
        trial.reasons = [f"case preparation failed: {type(exc).__name__}: {exc}"]
        trial.seconds = time.perf_counter() - start
        if not keep:
            shutil.rmtree(root, ignore_errors=True)
        return [asdict(trial)]
    try:
        ex = run_method("strep", case, root / "out_strep", grasp=None)
        outcome = check_task(truth, ex)
        robot = check_robot(ex.t, ex.q)
        trial.success = outcome.success and robot.ok
        trial.reasons = outcome.reasons + robot.violations
        trial.metrics = dict(outcome.metrics)
        trial.metrics["max_velocity_ratio"] = robot.max_velocity_ratio
    except MethodFailed as exc:
        trial.reasons = [str(exc)]
    except Exception as exc:
        trial.reasons = [
            f"error: {type(exc).__name__}: {exc}",
            traceback.format_exc(limit=3).splitlines()[-1],
        ]
    trial.seconds = time.perf_counter() - start
    if not keep:
        shutil.rmtree(root, ignore_errors=True)
    return [asdict(trial)]


def run_generalization(
    out_dir: Path,
    *,
    n: int = N_TRIALS,
    seed: int = BASE_SEED,
    tasks: Sequence[str] | None = None,
    indices: Sequence[int] | None = None,
    executor: Any = "process",
    progress: Any = None,
) -> list[dict[str, Any]]:
    """Run the protocol's trials (see the module docstring) and return their records;
    ``indices`` only those trials (:func:`generalization_jobs`)."""
    from strep.batch.executors import run_jobs

    work = out_dir / "work_generalization"
    jobs = generalization_jobs(work, n=n, seed=seed, tasks=tasks, indices=indices)
    work.mkdir(parents=True, exist_ok=True)
    results = run_jobs(
        jobs, run_generalization_job, executor=executor, retries=1, progress=progress
    )
    trials = []
    for job, res in zip(jobs, results, strict=True):
        if res.value is not None:
            trials.extend(res.value)
        else:
            trial = GenTrial(
                "G",
                job.index,
                job.task,
                "",
                False,
                job.seed,
                job.demo,
                job.variant,
                job.tracker or "dense",
                job.depth_model or "default",
            )
            trial.reasons = [f"job failed: {res.reason}"]
            trials.append(asdict(trial))
    shutil.rmtree(work, ignore_errors=True)
    return trials


# ------------------------------------------------------------------------ report


def _rate(rows: Sequence[dict[str, Any]]) -> str:
    ok = sum(bool(r["success"]) for r in rows)
    return f"{ok}/{len(rows)} ({100.0 * ok / len(rows):.0f} %)" if rows else "–"


def _bin(value: float, edges: Sequence[float]) -> str:
    for a, b in itertools.pairwise(edges):
        if a <= value < b:
            return f"{a:g}..{b:g}"
    return f">= {edges[-1]:g}" if value >= edges[-1] else f"< {edges[0]:g}"


def axis_tables(trials: Sequence[dict[str, Any]]) -> str:
    """Markdown: overall rate, then one table per axis (rows = values of that axis)."""

    def mount(t: dict[str, Any], key: str) -> float | None:
        m = t.get("camera", {}).get("deploy_mount")
        return None if m is None else float(m[key])

    axes: list[tuple[str, Any]] = [
        ("task", lambda t: t["task"] + (" (new)" if t["new_task"] else "")),
        ("geometry", lambda t: t["geometry"]),
        ("tracker profile", lambda t: t["tracker"]),
        ("depth error model", lambda t: t["depth_model"]),
        (
            "deployment camera azimuth [deg]",
            lambda t: (
                None
                if mount(t, "azimuth_deg") is None
                else _bin(mount(t, "azimuth_deg") or 0.0, [-150, -90, -30, 30, 90, 150])
            ),
        ),
        (
            "deployment camera elevation [deg]",
            lambda t: (
                None
                if mount(t, "elevation_deg") is None
                else _bin(mount(t, "elevation_deg") or 0.0, [22, 37, 52, 68])
            ),
        ),
        (
            "deployment camera distance [m]",
            lambda t: (
                None
                if mount(t, "distance_m") is None
                else _bin(mount(t, "distance_m") or 0.0, [0.75, 0.95, 1.15, 1.35])
            ),
        ),
    ]
    lines = [f"**strep: {_rate(trials)}** over {len(trials)} trials", ""]
    for title, key in axes:
        groups: dict[str, list[dict[str, Any]]] = {}
        for t in trials:
            k = key(t)
            if k is not None:
                groups.setdefault(str(k), []).append(t)
        if not groups:
            continue
        lines += [f"| {title} | strep success |", "| --- | --- |"]
        lines += [f"| {k} | {_rate(v)} |" for k, v in sorted(groups.items())]
        lines.append("")
    failed = [t for t in trials if not t["success"]]
    if failed:
        lines += ["Failures:", ""]
        for t in failed:
            lines.append(
                f"- #{t['index']} {t['task']} (seed {t['seed']}, demo {t['demo']}, "
                f"{t['tracker']}/{t['depth_model']}): " + "; ".join(t["reasons"][:2])
            )
    return "\n".join(lines) + "\n"


def write_generalization(out_dir: Path, trials: Sequence[dict[str, Any]], *, command: str) -> Path:
    """``generalization.md`` (the per-axis tables) and ``generalization.json`` in ``out_dir``."""
    import json

    from strep.fileio import atomic_write_text

    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(
        out_dir / "generalization.json", json.dumps(list(trials), indent=1, default=str) + "\n"
    )
    text = f"# Generalization protocol\n\nCommand: `{command}`\n\n" + axis_tables(trials)
    path = out_dir / "generalization.md"
    atomic_write_text(path, text)
    return path
