"""How many SQP evaluations' Jacobians are used, on one in-process recompile.

    .venv/bin/python benchmarks/jacobian_use.py SKILL SCENE [--out DIR]

Compiles SKILL into SCENE twice (the first warms imports and caches; SCENE should hold a
binding), with ``candidate_workers: 1`` and plots off, and counts over the second the
evaluations (``sqp._evaluate``), those whose residuals ``build_qp`` assembled a QP from
(an accepted point, or the start) and those ``sqp._project`` read (a trial point
before its second-order correction): an evaluation in neither had its Jacobians
computed for nothing. Then replays those evaluations 3 times with and without Jacobians
(kinematics and every term) and reports the CPU ms per evaluation of each (the smallest
of the 3): their difference is what the Jacobians cost. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def _replay(calls: list[tuple[Any, Any, Any]], jacobian: bool, n: int = 3) -> float:
    """CPU ms per evaluation of the kinematics and every term at the recorded points
    (the smallest of ``n`` replays)."""
    import time

    from strep.optimize.kinematics import compute_kinematics

    best = float("inf")
    for _ in range(n):
        c0 = time.process_time()
        for ctx, terms, Q in calls:
            kin = compute_kinematics(ctx.panda, Q, ctx.data)
            for term in terms:
                term.evaluate(kin, jacobian=jacobian)
        best = min(best, time.process_time() - c0)
    return round(1e3 * best / max(len(calls), 1), 4)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("skill", type=Path)
    ap.add_argument("scene", type=Path)
    ap.add_argument("--out", type=Path, default=Path("/tmp/jacobian_use_out"))
    args = ap.parse_args()
    import strep.optimize.sqp as sqp
    from strep.stages.compile import compile_skill

    evaluations: list[Any] = []  # kept alive: their ids stay unique
    qp: set[int] = set()
    project: set[int] = set()
    evaluate, build_qp, project_fn = sqp._evaluate, sqp.build_qp, sqp._project

    calls: list[tuple[Any, Any, Any]] = []

    def counted_evaluate(ctx: Any, terms: Any, Q: Any, *a: Any, **k: Any) -> Any:
        ev = evaluate(ctx, terms, Q, *a, **k)
        evaluations.append(ev)
        calls.append((ctx, terms, Q.copy()))
        return ev

    def counted_build_qp(pattern: Any, residuals: Any, *a: Any, **k: Any) -> Any:
        qp.add(id(residuals))
        return build_qp(pattern, residuals, *a, **k)

    def counted_project(Q: Any, ev: Any, *a: Any, **k: Any) -> Any:
        project.add(id(ev.residuals))
        return project_fn(Q, ev, *a, **k)

    settings = {"optimizer": {"candidate_workers": 1}, "plots": False}
    compile_skill(args.skill, args.scene, args.out, settings=settings, force=True)
    sqp._evaluate, sqp.build_qp, sqp._project = (  # type: ignore[assignment]
        counted_evaluate,
        counted_build_qp,
        counted_project,
    )
    compile_skill(args.skill, args.scene, args.out, settings=settings, force=True)
    ids = {id(ev.residuals) for ev in evaluations}
    print(
        json.dumps(
            {
                "evaluations": len(evaluations),
                "jacobians_in_a_qp": len(qp & ids),
                "jacobians_projected": len(project & ids),
                "jacobians_used": len((qp | project) & ids),
                "jacobians_unused": len(ids - qp - project),
                "ms_per_evaluation_with_jacobians": _replay(calls, True),
                "ms_per_evaluation_without": _replay(calls, False),
            }
        )
    )


if __name__ == "__main__":
    main()
