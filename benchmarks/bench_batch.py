"""Benchmark of ``strep batch``: the same jobs sequentially, on a 2-worker pool and on Ray.

Default workload (needs the synthetic world and the compiler): six tasks x ten
deployment scenes = 60 compiles, generated with ``strep.world.generate_case``. With
``--probe`` the jobs are the numpy probe (``strep.batch.probe.probe_pair_job``) on
generated dummy folders instead, which measures the executors' own overhead.

For every executor it runs the whole batch with ``force`` (nothing cached), then once
more without (every job cached), and reports:

- wall (s) and throughput (jobs/s) of the forced run;
- busy (s): the sum of the jobs' in-worker wall times;
- overhead per job (s) = (wall x workers - busy) / jobs: worker-seconds per job not spent
  inside a job (process start, imports, pickling, scheduling, idle tails, hashing);
- speed-up against sequential; rerun (s): the all-cached second run;
- Ray's cluster start time, measured separately (it is paid once per session).

    .venv/bin/python benchmarks/bench_batch.py [--probe] [--scenes 10] [--tasks a,b]
        [--executors sequential,process,ray] [--workers 2] [--work DIR] [--repeat 1]

Results go to stdout (a markdown table) and ``<work>/bench_batch.json``. Every
executor runs its jobs with one BLAS/OpenMP thread (set here before numpy loads, as the
pool workers do), so the sequential reference is not slowed or sped by threading.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402


def _write_manifest(
    path: Path,
    skills: list[Path],
    scenes_by_skill: dict[Path, list[Path]],
    settings: dict[str, Any],
) -> None:
    lines = ["strep: 1", "pairing: explicit", "pairs:"]
    for skill in skills:
        for scene in scenes_by_skill[skill]:
            lines.append(f"  - {{skill: '{skill}', scene: '{scene}'}}")
    lines.append(f"settings: {json.dumps(settings)}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def make_probe_cases(root: Path, tasks: list[str], n_scenes: int) -> dict[Path, list[Path]]:
    """Dummy skill and scene folders (a few bytes each) for the probe workload."""
    out: dict[Path, list[Path]] = {}
    for task in tasks:
        skill = root / "skills" / task
        skill.mkdir(parents=True, exist_ok=True)
        (skill / "skill.yaml").write_text(f"name: {task}\n", encoding="utf-8")
        scenes = []
        for i in range(n_scenes):
            scene = root / "scenes" / f"{task}_{i:02d}"
            scene.mkdir(parents=True, exist_ok=True)
            (scene / "camera.yaml").write_text(f"seed: {i}\n", encoding="utf-8")
            scenes.append(scene)
        out[skill] = scenes
    return out


def _generate(spec: tuple[str, str, int, int]) -> str:
    """Pool job: one synthetic-world case (task, out_dir, variant, seed)."""
    from strep.world import generate_case

    task, out_dir, variant, seed = spec
    if not (Path(out_dir) / "deploy" / "camera.yaml").is_file():
        generate_case(task, Path(out_dir), variant=variant, demo=0, seed=seed)
    return out_dir


def _acquire(spec: tuple[str, str]) -> str:
    """Pool job: acquire the skill of one task from its first case's source scene."""
    from strep.stages.acquire import acquire

    source, skill_dir = spec
    if not (Path(skill_dir) / "skill.yaml").is_file():
        acquire(Path(source), Path(skill_dir))
    return skill_dir


def make_world_cases(
    root: Path, tasks: list[str], n_scenes: int, workers: int
) -> dict[Path, list[Path]]:
    """One skill per task and ``n_scenes`` deployment scenes from the synthetic world.

    Scene i of a task is ``generate_case(task, ..., variant=i % N_VARIANTS, demo=0,
    seed=i // N_VARIANTS)``'s ``deploy/`` (distinct for every i); the skill is acquired
    from case 0's ``source/``. Generated on a process pool through ``run_jobs``.
    """
    from strep.batch.executors import PoolExecutor, run_jobs
    from strep.world.case import N_VARIANTS

    specs = [
        (task, str(root / "cases" / f"{task}_{i:02d}"), i % N_VARIANTS, i // N_VARIANTS)
        for task in tasks
        for i in range(n_scenes)
    ]
    for r in run_jobs(specs, _generate, executor=PoolExecutor(workers), retries=1):
        if r.status != "ok":
            raise SystemExit(f"case {r.index}: {r.status}: {r.reason}")
    acq = [(str(root / "cases" / f"{t}_00" / "source"), str(root / "skills" / t)) for t in tasks]
    for r in run_jobs(acq, _acquire, executor=PoolExecutor(workers), retries=1):
        if r.status != "ok":
            raise SystemExit(f"acquire {tasks[r.index]}: {r.status}: {r.reason}")
    out: dict[Path, list[Path]] = {}
    for task in tasks:
        scenes = []
        for i in range(n_scenes):
            scene = root / "scenes" / f"{task}_{i:02d}"
            if not scene.is_dir():
                shutil.copytree(root / "cases" / f"{task}_{i:02d}" / "deploy", scene)
            scenes.append(scene)
        out[root / "skills" / task] = scenes
    return out


def _digest(path: Path) -> str | None:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None


def _executor(kind: str, workers: int) -> Any:
    from strep.batch.executors import PoolExecutor, RayExecutor, SequentialExecutor

    if kind == "sequential":
        return SequentialExecutor(), 1
    if kind == "process":
        return PoolExecutor(workers), workers
    if kind == "ray":
        return RayExecutor(), workers
    raise SystemExit(f"unknown executor {kind}")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from strep.batch.runner import run_batch

    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    tasks = args.tasks.split(",")
    if args.probe:
        from strep.batch.probe import probe_pair_job

        job_fn: Any = probe_pair_job
        cases = make_probe_cases(work / "inputs", tasks, args.scenes)
        settings: dict[str, Any] = {"probe_size": args.probe_size}
    else:
        from strep.batch.compile_job import run_compile_job

        job_fn = run_compile_job
        t0 = time.perf_counter()
        cases = make_world_cases(work / "inputs", tasks, args.scenes, args.workers)
        print(f"cases ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        settings = {"plots": False}
    manifest = work / "batch.yaml"
    _write_manifest(manifest, list(cases), cases, settings)

    ray_start = None
    rows = []
    for kind in args.executors.split(","):
        if kind == "ray":
            import ray

            t0 = time.perf_counter()
            ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
            ray_start = time.perf_counter() - t0
        try:
            executor, width = _executor(kind, args.workers)
            walls, busys = [], []
            report = None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                report = run_batch(
                    manifest, work / f"out_{kind}", executor=executor, job_fn=job_fn, force=True
                )
                walls.append(time.perf_counter() - t0)
                busys.append(sum(r.seconds for r in report.results))
            assert report is not None
            t0 = time.perf_counter()
            again = run_batch(manifest, work / f"out_{kind}", executor=executor, job_fn=job_fn)
            rerun = time.perf_counter() - t0
            assert again.ran == 0, "a rerun did work"
        finally:
            if kind == "ray":
                ray.shutdown()
        n = len(report.results)
        digests = {
            j.name: _digest(j.out_dir / ("probe.npz" if args.probe else "trajectory.npz"))
            for j in report.jobs
        }
        wall, busy = statistics.median(walls), statistics.median(busys)
        rows.append(
            {
                "executor": kind,
                "workers": width,
                "jobs": n,
                "statuses": {
                    s: report.count(s)
                    for s in ("ok", "infeasible", "invalid", "error", "crashed")
                    if report.count(s) > 0
                },
                "wall_s": wall,
                "throughput_jobs_per_s": n / wall,
                "busy_s": busy,
                "mean_job_s": busy / n,
                "overhead_per_job_s": (wall * width - busy) / n,
                "rerun_s": rerun,
                "walls": walls,
                "digests": digests,
            }
        )
    seq = next((r for r in rows if r["executor"] == "sequential"), None)
    for r in rows:
        r["speedup"] = seq["wall_s"] / r["wall_s"] if seq is not None else None
        if seq is not None:
            same = [k for k, d in r["digests"].items() if d is not None and d == seq["digests"][k]]
            r["identical_to_sequential"] = f"{len(same)}/{len(r['digests'])}"
        else:
            r["identical_to_sequential"] = ""
    return {
        "workload": "probe" if args.probe else "compile",
        "tasks": tasks,
        "scenes_per_task": args.scenes,
        "ray_start_s": ray_start,
        "rows": rows,
    }


def table(result: dict[str, Any]) -> str:
    head = (
        "executor",
        "workers",
        "jobs",
        "wall s",
        "jobs/s",
        "mean job s",
        "overhead/job s",
        "speed-up",
        "rerun s",
        "same bits",
        "statuses",
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in result["rows"]:
        sp = f"{r['speedup']:.2f}" if r["speedup"] is not None else ""
        lines.append(
            f"| {r['executor']} | {r['workers']} | {r['jobs']} | {r['wall_s']:.2f} | "
            f"{r['throughput_jobs_per_s']:.3f} | {r['mean_job_s']:.3f} | "
            f"{r['overhead_per_job_s']:.3f} | {sp} | {r['rerun_s']:.2f} | "
            f"{r['identical_to_sequential']} | {r['statuses']} |"
        )
    if result["ray_start_s"] is not None:
        lines.append(f"\nRay local cluster start: {result['ray_start_s']:.2f} s (not in wall).")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--probe", action="store_true", help="numpy probe jobs instead of compiles")
    p.add_argument("--probe-size", type=int, default=160, help="probe matrix size")
    p.add_argument(
        "--tasks",
        default="apple_placement,bottle_placement,table_wiping,"
        "bar_tapping,drawer_matching,microwave_opening",
    )
    p.add_argument("--scenes", type=int, default=10, help="deployment scenes per task")
    p.add_argument("--executors", default="sequential,process,ray")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--repeat", type=int, default=1, help="forced runs per executor (median)")
    p.add_argument(
        "--work",
        type=Path,
        default=Path(tempfile.gettempdir()) / "strep-bench-batch",
        help="inputs and outputs (cases are reused from an earlier run)",
    )
    args = p.parse_args()
    result = run(args)
    (args.work / "bench_batch.json").write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"workload: {result['workload']}, {len(result['tasks'])} tasks x "
        f"{result['scenes_per_task']} scenes\n"
    )
    print(table(result))


if __name__ == "__main__":
    main()
