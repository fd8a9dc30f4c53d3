"""The stages of a coarse-to-fine solve against the direct one, per candidate of a capture.

    .venv/bin/python benchmarks/bench_coarse_stages.py CAPTURE.pkl [--knots 34] [--repeat 2]

``CAPTURE.pkl``: one trial's ``select_grasp`` inputs as ``replay_candidates.py capture``
keeps them. Per grasp candidate (at its reachable variant, no gripper-fit search): CPU
ms, SQP iterations and term evaluations of the direct solve, of the coarse stage on at
most ``--knots`` knots (from the direct solve's guess and time scale, as
:func:`strep.optimize.coarse.optimize_coarse_to_fine` does) and of the fine SQP from its
interpolated solution; the smallest CPU of ``--repeat`` passes. Then the CPU of one
evaluation of every term (and the kinematics) at the direct and at the coarse solution
of the last candidate, fine against coarse knots. ``--trace``: the fine stage's merit
per iteration. One BLAS thread.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _contexts(capture: Path, knots: int) -> tuple[Any, Any, list[Any], Any]:
    """(fine context, coarse context, grasp poses, T^d(0)) of a captured trial."""
    sys.path.insert(0, str(Path(__file__).parent))
    import replay_candidates as rc

    from strep.optimize.coarse import coarse_context
    from strep.optimize.sqp import OptimizerContext

    with open(capture, "rb") as f:
        a, k = pickle.load(f)
    settings = rc._settings(k["settings"], [f"problem.coarse_knots={knots}"])
    ctx = OptimizerContext.create(
        a[0],
        settings=settings,
        object_points_obj=k.get("object_points_obj"),
        table_z=k.get("table_z", 0.0),
        occupancy=k.get("occupancy"),
    )
    coarse = coarse_context(ctx)
    if coarse is None:
        raise SystemExit(f"{capture}: {ctx.schedule.n_knots} knots, no coarse schedule")
    return ctx, coarse, list(a[1]), a[2]


def _counted(run: Any) -> tuple[Any, float, int]:
    """(result, CPU s, sqp._evaluate calls) of ``run()``."""
    import strep.optimize.sqp as sqp

    inner, count = sqp._evaluate, [0]

    def counted(*a: Any, **k: Any) -> Any:
        count[0] += 1
        return inner(*a, **k)

    sqp._evaluate = counted  # type: ignore[assignment]
    try:
        c0 = time.process_time()
        res = run()
        return res, time.process_time() - c0, count[0]
    finally:
        sqp._evaluate = inner  # type: ignore[assignment]


def _stages(
    ctx: Any, coarse: Any, pose: Any, q: Any, T0: Any, trace: list[Any] | None = None
) -> list[tuple[Any, float, int]]:
    """The direct solve, the coarse stage and the fine SQP from it (each counted; the
    fine stage's iterations appended to ``trace`` when given)."""
    from strep.optimize.coarse import _direct_guess, _resample_linear, interpolate_knots
    from strep.optimize.sqp import optimize_candidate

    direct = _counted(lambda: optimize_candidate(ctx, pose, T0, q_grasp=q))
    guess = _direct_guess(ctx, pose, T0, q)
    assert guess is not None
    Qg, scale, _, _ = guess
    Qc0 = _resample_linear(Qg, ctx.schedule.time_s, coarse.schedule.time_s)
    c = _counted(
        lambda: optimize_candidate(coarse, pose, T0, q_grasp=q, q_init=Qc0, time_scale=scale)
    )
    Q0 = interpolate_knots(
        c[0].q, coarse.schedule.time_s, ctx.schedule.time_s, ctx.panda.q_lower, ctx.panda.q_upper
    )
    fine = _counted(
        lambda: optimize_candidate(
            ctx, pose, T0, q_grasp=q, q_init=Q0, time_scale=scale, trace=trace
        )
    )
    return [direct, c, fine]


def _term_cpu(c: Any, res: Any, pose: Any, T0: Any, repeat: int = 30) -> dict[str, float]:
    """CPU ms of one evaluation at ``res.q`` on context ``c``: all of ``_evaluate``, the
    kinematics, each term (by class)."""
    import strep.optimize.sqp as sqp
    from strep.optimize.kinematics import compute_kinematics
    from strep.optimize.linear_terms import velocity_step_bounds
    from strep.optimize.problem import grasp_transform

    dt = c.schedule.dt * res.time_scale
    terms = sqp._candidate_terms(c, grasp_transform(pose, T0), pose, dt)
    v = velocity_step_bounds(dt, c.panda.v_max, c.settings.limits.velocity_limit_fraction)

    def ms(f: Any) -> float:
        c0 = time.process_time()
        for _ in range(repeat):
            f()
        return 1000.0 * (time.process_time() - c0) / repeat

    out = {"evaluate": ms(lambda: sqp._evaluate(c, terms, res.q, v))}
    out["kinematics"] = ms(lambda: compute_kinematics(c.panda, res.q, c.data))
    kin = compute_kinematics(c.panda, res.q, c.data)
    for t in terms:
        out[type(t).__name__] = out.get(type(t).__name__, 0.0) + ms(lambda t=t: t.evaluate(kin))
    return out


def _line(name: str, r: tuple[Any, float, int]) -> str:
    res, cpu, n = r
    ok = "feasible" if res.feasible else "infeasible"
    return (
        f"{name} {res.iterations:2d} it {n:3d} ev {1000 * cpu:4.0f} ms "
        f"{res.selection_cost:.4g} {ok}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("--knots", type=int, default=34)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--trace", action="store_true", help="the fine stage's merit per iteration")
    args = ap.parse_args()
    import numpy as np

    from strep.optimize.variants import search_variant

    ctx, coarse, poses, T0 = _contexts(args.capture, args.knots)
    print(f"{args.capture.stem}: {ctx.schedule.n_knots} knots, coarse {coarse.schedule.n_knots}")
    last: Any = None
    for i, p in enumerate(poses):
        found = search_variant(ctx.panda, np.asarray(p, float), None)
        if found.pose is None:
            continue
        trace: list[Any] = []
        runs = [_stages(ctx, coarse, found.pose, found.q, T0) for _ in range(args.repeat - 1)]
        runs.append(_stages(ctx, coarse, found.pose, found.q, T0, trace))
        best = [min((r[s] for r in runs), key=lambda x: x[1]) for s in range(3)]
        total = 1000 * (best[1][1] + best[2][1])
        print(
            f"  candidate {i}: {_line('direct', best[0])} | {_line('coarse', best[1])} | "
            f"{_line('fine', best[2])} | coarse + fine {total:.0f} ms"
        )
        last = (found.pose, best[0][0], best[1][0])
        if args.trace:
            print(
                f"    fine stage from merit {trace[0]['merit']:.4g} (coarse optimum "
                f"{best[1][0].selection_cost:.4g}): "
                + ", ".join(
                    f"{e['merit_new']:.3g}{'' if e['accepted'] else ' rejected'}" for e in trace
                )
            )
    if last is not None:
        pose, direct, c = last
        for name, cx, res in (("fine", ctx, direct), ("coarse", coarse, c)):
            per = _term_cpu(cx, res, pose, T0)
            print(
                f"  one evaluation, {name} ({cx.schedule.n_knots} knots), ms: "
                + ", ".join(f"{k} {v:.2f}" for k, v in per.items())
            )


if __name__ == "__main__":
    main()
