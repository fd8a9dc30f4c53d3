"""Per-candidate optimizer time over every grasp candidate of the bench's cases, per QP solver.

The cases are exactly ``strep bench``'s (``strep.bench.runner.protocol_jobs``: protocol I
with 5 demonstrations, II with 5 deployment configurations, III's reuse cases; ``--quick``:
the quick subset), prepared as the bench prepares them (acquire, adapt; protocol I's
shared grasp). Each case is compiled once per solver (``--solvers``), the solvers
interleaved case by case so that both see the same machine load, with the bench's own
optimizer settings (tracking acceptance lifted). Every call of
``strep.optimize.sqp.optimize_candidate`` is timed: CPU seconds (``time.process_time``,
robust to other processes on a shared machine) and wall seconds.

Printed: per solver, p50 / p95 / max of the candidate time (CPU and wall), the SQP
iterations, how many candidates were feasible, and per case the chosen candidate's
largest retain_video position error (solver B against solver A: no worse?).

    .venv/bin/python benchmarks/bench_candidates.py [--quick] [--solvers osqp piqp]
        [--tasks bottle_placement ...] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any


def _percentile(values: list[float], p: float) -> float:
    s = sorted(values)
    k = (len(s) - 1) * p / 100.0
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


class _Timer:
    """Wraps ``optimize_candidate`` where ``select_grasp`` calls it; records each call."""

    def __init__(self) -> None:
        import strep.optimize.select as select

        self.rows: list[dict[str, Any]] = []
        self._select = select
        self._inner = select.optimize_candidate
        select.optimize_candidate = self  # type: ignore[assignment]

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        c0, w0 = time.process_time(), time.perf_counter()
        res = self._inner(*args, **kwargs)
        self.rows.append(
            {
                "cpu_s": time.process_time() - c0,
                "wall_s": time.perf_counter() - w0,
                "iterations": int(res.iterations),
                "feasible": bool(res.feasible),
                "knots": int(res.q.shape[0]) if res.q is not None else None,
            }
        )
        return res


def _chosen_error(out: Path) -> float | None:
    try:
        plan = json.loads((out / "plan.json").read_text())
    except OSError:
        return None
    errs = [
        p["position_error_m"]["max"]
        for p in plan.get("tracking") or []
        if p.get("motion") == "retain_video" and p["position_error_m"]["max"] is not None
    ]
    return max(errs) if errs else None


def run(args: argparse.Namespace) -> dict[str, Any]:
    from strep.bench.methods import EXECUTE_ANYWAY, adapt_scene, keep_only_grasp, prepare_case
    from strep.bench.methods import shared_grasp as first_feasible
    from strep.bench.runner import protocol_jobs
    from strep.errors import PlanInfeasible, StrepError
    from strep.stages.compile import compile_skill
    from strep.world import TASKS

    work = Path(tempfile.mkdtemp(prefix="strep-bench-cand-"))
    tasks = tuple(args.tasks) if args.tasks else TASKS
    n = 1 if args.quick else 5
    jobs = [
        j
        for j in protocol_jobs(("I", "II", "III"), work, demos=n, variants=n, tasks=tasks)
        if "strep" in j.methods
    ]
    timer = _Timer()
    rows: list[dict[str, Any]] = []
    cases: list[dict[str, Any]] = []
    for job in jobs:
        root = work / job.name
        case = prepare_case(
            root, job.task, variant=job.variant, demo=job.demo, seed=job.seed, reuse=job.reuse
        )
        grasp = first_feasible(adapt_scene(case, "shared")) if job.shared_grasp else None
        scene = adapt_scene(case, "strep")
        if grasp is not None:
            keep_only_grasp(scene, grasp)
        entry: dict[str, Any] = {"case": job.name}
        for solver in args.solvers:
            out = root / f"out_{solver}"
            opt = {**EXECUTE_ANYWAY, "qp_solver": solver, "candidate_workers": 1}
            settings = {"plots": False, "optimizer": opt}
            start = len(timer.rows)
            try:
                compile_skill(case.skill, scene, out, settings=settings, force=True)
                entry[solver] = _chosen_error(out)
            except (PlanInfeasible, StrepError) as exc:
                entry[solver] = f"failed: {str(exc)[:120]}"
            for r in timer.rows[start:]:
                rows.append({**r, "case": job.name, "solver": solver})
        cases.append(entry)
        print(json.dumps(entry), flush=True)
        shutil.rmtree(root, ignore_errors=True)
    shutil.rmtree(work, ignore_errors=True)
    return {"candidates": rows, "cases": cases}


def report(data: dict[str, Any], solvers: list[str]) -> None:
    print(f"\nload average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(
        "\n| solver | candidates | feasible | p50 CPU ms | p95 CPU ms | max CPU ms "
        "| p50 wall ms | p95 wall ms | max wall ms | median SQP it. | max SQP it. |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for solver in solvers:
        rows = [r for r in data["candidates"] if r["solver"] == solver]
        if not rows:
            continue
        cpu = [1000 * r["cpu_s"] for r in rows]
        wall = [1000 * r["wall_s"] for r in rows]
        it = [r["iterations"] for r in rows]
        print(
            f"| {solver} | {len(rows)} | {sum(r['feasible'] for r in rows)} "
            f"| {_percentile(cpu, 50):.0f} | {_percentile(cpu, 95):.0f} | {max(cpu):.0f} "
            f"| {_percentile(wall, 50):.0f} | {_percentile(wall, 95):.0f} | {max(wall):.0f} "
            f"| {statistics.median(it):.0f} | {max(it)} |"
        )
    if len(solvers) >= 2:
        a, b = solvers[0], solvers[1]
        worse = []
        for c in data["cases"]:
            ea, eb = c.get(a), c.get(b)
            if isinstance(ea, float) and isinstance(eb, float) and eb > ea + 1e-4:
                worse.append((c["case"], round(1000 * ea, 2), round(1000 * eb, 2)))
            elif isinstance(ea, float) != isinstance(eb, float):
                worse.append((c["case"], ea, eb))
        print(
            f"\ncases where {b}'s chosen plan tracks worse than {a}'s by > 0.1 mm "
            f"(retain_video max position error, mm), or only one solver has a plan: "
            f"{worse if worse else 'none'}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the bench's --quick subset")
    ap.add_argument("--solvers", nargs="+", default=["osqp", "piqp"])
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--json", type=Path, default=None, help="write every row here")
    args = ap.parse_args()
    data = run(args)
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=1))
    report(data, args.solvers)


if __name__ == "__main__":
    main()
