"""The optimizer's slow case, per QP solver: limits that stay active over many knots.

Scenarios (synthetic placement of ``benchmarks/bench_optimizer.py``, T knots, six top
grasps, self-collision and table terms on):

* ``velocity-limited``: the demo is played 3x too fast and ``auto_time_scale`` is off,
  so the joint velocity rows stay active over many knots;
* ``joint-7``: a full_tracking demo turning the object -4 rad about the vertical, which
  pushes panda_joint7 into its limit;
* ``ordinary``: the bench_optimizer placement (direct path only, no active rows).

For each scenario and solver (``osqp``, ``piqp``, ``osqp+piqp``): CPU seconds per candidate
(``time.process_time``, median and max over the candidates and repeats), SQP
iterations, the share of QPs that needed the iterative solver, the share solved by the
dual active-set method (``qp.dual_iterations``; ``--dual-iterations 0`` turns it off, for
a before/after in one tree), and the chosen candidate's cost and retain_video position
error (max, mm).

    .venv/bin/python benchmarks/bench_qp_tail.py [--knots 100] [--repeats 3]
        [--solvers osqp piqp osqp+piqp] [--dual-iterations N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.optimize.synthetic import box_points, placement_reference, top_grasps
from strep.vocab import OrientationMode


def scenarios(n: int) -> dict[str, tuple]:
    T0 = np.eye(4)
    T0[:3, 3] = [0.42, -0.15, 0.05]
    return {
        "ordinary": (T0, placement_reference(T0, n_samples=n, fps=n / 4.0, drop=0.02), {}),
        "velocity-limited": (
            T0,
            placement_reference(T0, n_samples=n, fps=3 * n / 4.0, drop=0.02),
            {"auto_time_scale": False},
        ),
        "joint-7": (
            T0,
            placement_reference(
                T0, n_samples=n, yaw_total=-4.0, place_mode=OrientationMode.full_tracking
            ),
            {},
        ),
    }


def run(name: str, T0, ref, extra: dict, solver: str, repeats: int, dual: int | None) -> dict:
    settings = OptimizerSettings(qp_solver=solver, candidate_workers=1, **extra)
    if dual is not None:
        qp = settings.qp.model_copy(update={"dual_iterations": dual})
        settings = settings.model_copy(update={"qp": qp})
    pts = box_points((0.03, 0.03, 0.05))
    ctx = OptimizerContext.create(ref, settings=settings, object_points_obj=pts, table_z=0.0)
    grasps = top_grasps(T0, 6)
    optimize_candidate(ctx, grasps[0], T0)  # warm-up: imports, sphere model, setups
    cpu, iters, best = [], [], None
    for _ in range(repeats):
        for i, g in enumerate(grasps):
            c = time.process_time()
            r = optimize_candidate(ctx, g, T0, grasp_index=i)
            cpu.append(time.process_time() - c)
            iters.append(r.iterations)
            if r.feasible and (best is None or r.selection_cost < best.selection_cost):
                best = r
    err = None
    if best is not None:
        err = max(p.position_max_m for p in best.phase_tracking.values()) * 1000
    n_dual = getattr(ctx.solver, "n_dual", 0)  # (a tree before the dual method: 0)
    n_qp = ctx.solver.n_direct + n_dual + ctx.solver.n_osqp
    return dict(
        cpu_median=statistics.median(cpu),
        cpu_max=max(cpu),
        iterations=statistics.median(iters),
        iterative_share=ctx.solver.n_osqp / max(n_qp, 1),
        dual_share=n_dual / max(n_qp, 1),
        cost=None if best is None else best.selection_cost,
        err_mm=err,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--knots", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--solvers", nargs="+", default=["osqp", "piqp", "osqp+piqp"], help="QP solvers to run"
    )
    ap.add_argument("--dual-iterations", type=int, default=None, help="qp.dual_iterations")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}; T = {args.knots} knots, CPU seconds")
    print(
        "\n| scenario | solver | median CPU s | max CPU s | SQP it. | QPs iterative "
        "| QPs dual | chosen cost | max pos. error mm |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, (T0, ref, extra) in scenarios(args.knots).items():
        for solver in args.solvers:
            r = run(name, T0, ref, extra, solver, args.repeats, args.dual_iterations)
            cost = "-" if r["cost"] is None else f"{r['cost']:.5g}"
            err = "-" if r["err_mm"] is None else f"{r['err_mm']:.2f}"
            print(
                f"| {name} | {solver} | {r['cpu_median']:.3f} | {r['cpu_max']:.3f} "
                f"| {r['iterations']:.0f} | {r['iterative_share']:.0%} | {r['dual_share']:.0%} "
                f"| {cost} | {err} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
