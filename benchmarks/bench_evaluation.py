"""CPU of one optimizer evaluation and of the optimize stage, on in-process recompiles.

    .venv/bin/python benchmarks/bench_evaluation.py SKILL SCENE [--repeat 3] [--out DIR]

Compiles SKILL into SCENE once (warm: imports, caches, the scene's binding), then
``--repeat`` more times with ``candidate_workers: 1`` and plots off, and prints one JSON
line with the medians over those: CPU seconds of the whole compile, of the optimize stage
(``select_grasp``), the number of SQP evaluations (``sqp._evaluate``: the kinematics and
every term's residuals and Jacobians at one trajectory) and their CPU per call in ms, and
the optimize CPU per optimized candidate in ms. For before/after comparisons run it with
each tree on ``PYTHONPATH``, interleaved (the numbers are CPU seconds, but a loaded
machine still slows them). SCENE must hold a binding (``deployment.yaml``) or adapt runs
in the warm compile and writes one.

``--replay N``: also record every evaluation of the last compile and replay them all N
times, printing each term's CPU per evaluation in ms (the smallest of the N replays) and
a digest of every term's residual rows, Jacobians, weights and bounds (equal digests on
two trees: the same evaluations, bit for bit).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any


def _install() -> dict[str, float]:
    """Wrap ``select_grasp`` and ``sqp._evaluate`` to sum their CPU; returns the sums."""
    import strep.optimize.select as sel
    import strep.optimize.sqp as sqp

    acc = {"optimize": 0.0, "evals": 0.0, "eval_cpu": 0.0}
    select, evaluate = sel.select_grasp, sqp._evaluate

    def timed_select(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        try:
            return select(*a, **k)
        finally:
            acc["optimize"] += time.process_time() - c0

    def timed_evaluate(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        try:
            return evaluate(*a, **k)
        finally:
            acc["evals"] += 1
            acc["eval_cpu"] += time.process_time() - c0

    sel.select_grasp = timed_select  # type: ignore[assignment]
    sqp._evaluate = timed_evaluate  # type: ignore[assignment]
    return acc


def _record() -> list[tuple[Any, Any, Any, bool]]:
    """Wrap ``sqp._evaluate`` (again) to keep (context, terms, Q, jacobian) of each call."""
    import numpy as np

    import strep.optimize.sqp as sqp

    calls: list[tuple[Any, Any, Any, bool]] = []
    inner = sqp._evaluate

    def recording(ctx: Any, terms: Any, Q: Any, v_step: Any, *, jacobian: bool = True) -> Any:
        calls.append((ctx, terms, np.array(Q), jacobian))
        return inner(ctx, terms, Q, v_step, jacobian=jacobian)

    sqp._evaluate = recording  # type: ignore[assignment]
    return calls


def _replay(calls: list[tuple[Any, Any, Any, bool]], n: int) -> dict[str, Any]:
    """Per term kind, the CPU ms per evaluation (smallest of ``n`` replays), and the
    digest of every residual."""
    import hashlib

    import numpy as np

    from strep.optimize.kinematics import compute_kinematics

    h = hashlib.sha256()
    for ctx, terms, Q, jac in calls:
        kin = compute_kinematics(ctx.panda, Q, ctx.data)
        for term in terms:
            r = term.evaluate(kin, jacobian=jac)
            for a in (r.knots, r.r, r.J, r.weight, r.lower, r.upper):
                if a is not None:
                    h.update(np.ascontiguousarray(a).tobytes() + str(a.shape).encode())
    best: dict[str, float] = {}
    for _ in range(n):
        acc: dict[str, float] = {}
        for ctx, terms, Q, jac in calls:
            c0 = time.process_time()
            kin = compute_kinematics(ctx.panda, Q, ctx.data)
            acc["kinematics"] = acc.get("kinematics", 0.0) + time.process_time() - c0
            for term in terms:
                c0 = time.process_time()
                term.evaluate(kin, jacobian=jac)
                key = type(term).__name__
                acc[key] = acc.get(key, 0.0) + time.process_time() - c0
        for k, v in acc.items():
            best[k] = min(best.get(k, np.inf), v)
    per = {k: round(1e3 * v / max(len(calls), 1), 4) for k, v in best.items()}
    return {"digest": h.hexdigest()[:16], "ms_per_evaluation_by_term": per}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("skill", type=Path)
    ap.add_argument("scene", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_evaluation_out"))
    ap.add_argument("--replay", type=int, default=0)
    args = ap.parse_args()
    from strep.stages.compile import compile_skill

    acc = _install()
    calls = _record()
    settings = {"optimizer": {"candidate_workers": 1}, "plots": False}
    compile_skill(args.skill, args.scene, args.out, settings=settings, force=True)
    runs = []
    for _ in range(args.repeat):
        acc.update(optimize=0.0, evals=0.0, eval_cpu=0.0)
        calls.clear()
        c0 = time.process_time()
        compile_skill(args.skill, args.scene, args.out, settings=settings, force=True)
        cpu = time.process_time() - c0
        plan = json.loads((args.out / "plan.json").read_text())
        n_cand = sum(1 for c in plan.get("candidates", []) if c.get("optimized"))
        runs.append((cpu, acc["optimize"], int(acc["evals"]), acc["eval_cpu"], n_cand))

    def med(values: list[float]) -> float:
        return float(statistics.median(values))

    print(
        json.dumps(
            {
                "compile_cpu_s": med([r[0] for r in runs]),
                "optimize_cpu_s": med([r[1] for r in runs]),
                "evaluations": runs[0][2],
                "ms_per_evaluation": med([1e3 * r[3] / max(r[2], 1) for r in runs]),
                "candidates": runs[0][4],
                "ms_per_candidate": med([1e3 * r[1] / max(r[4], 1) for r in runs]),
                "runs": runs,
                **(_replay(calls, args.replay) if args.replay > 0 else {}),
            }
        )
    )


if __name__ == "__main__":
    main()
