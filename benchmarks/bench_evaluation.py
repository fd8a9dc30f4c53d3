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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("skill", type=Path)
    ap.add_argument("scene", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_evaluation_out"))
    args = ap.parse_args()
    from strep.stages.compile import compile_skill

    acc = _install()
    settings = {"optimizer": {"candidate_workers": 1}, "plots": False}
    compile_skill(args.skill, args.scene, args.out, settings=settings, force=True)
    runs = []
    for _ in range(args.repeat):
        acc.update(optimize=0.0, evals=0.0, eval_cpu=0.0)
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
            }
        )
    )


if __name__ == "__main__":
    main()
