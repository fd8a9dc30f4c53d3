"""Benchmark of the sequential-QP trajectory optimizer (strep.optimize).

Reference: a realistic placement built synthetically with ObjectReference — lift the
object 12 cm, carry it 30 cm, lower it onto a 2 cm plate, upright axis constraint in the
placing phase — sampled so the optimizer uses T knots; self-collision and table terms on.

Reports, on one core (medians over repeats):
  - one candidate solve (T = 100): time, SQP iterations, time per iteration
  - a 6-candidate grasp selection (T = 100)
  - the scaling curve over T = 50, 100, 200, 400
  - a cProfile breakdown of one candidate solve

Run:  .venv/bin/python benchmarks/bench_optimizer.py [--repeats 7] [--no-profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np

from strep.optimize.select import select_grasp
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.optimize.synthetic import box_points, placement_reference, top_grasps

PLATE = 0.02


def scenario(n_knots: int):
    T0 = np.eye(4)
    T0[:3, 3] = [0.42, -0.15, 0.05]
    ref = placement_reference(T0, n_samples=n_knots, fps=n_knots / 4.0, drop=PLATE)
    return T0, ref, top_grasps(T0, 6), box_points((0.03, 0.03, 0.05))


def one_candidate(n_knots: int, repeats: int, settings: OptimizerSettings) -> dict:
    """Median wall/cpu time, SQP iterations and time per iteration of one candidate."""
    T0, ref, grasps, pts = scenario(n_knots)
    ctx = OptimizerContext.create(ref, settings=settings, object_points_obj=pts, table_z=0.0)
    optimize_candidate(ctx, grasps[0], T0)  # warm-up: model, sphere model, OSQP setup
    wall, cpu, iters, per_iter, feasible = [], [], [], [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        r = optimize_candidate(ctx, grasps[0], T0)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        iters.append(r.iterations)
        per_iter.append(r.time_per_iteration_s)
        feasible.append(r.feasible)
    return dict(
        wall=statistics.median(wall),
        cpu=statistics.median(cpu),
        iterations=statistics.median(iters),
        per_iteration=statistics.median(per_iter),
        feasible=all(feasible),
        result=r,
    )


def selection(repeats: int, settings: OptimizerSettings) -> dict:
    """Median wall/cpu time of a 6-candidate grasp selection at T = 100."""
    T0, ref, grasps, pts = scenario(100)
    select_grasp(ref, grasps, T0, object_points_obj=pts, settings=settings)  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        sel = select_grasp(ref, grasps, T0, object_points_obj=pts, settings=settings)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return dict(wall=statistics.median(wall), cpu=statistics.median(cpu), selection=sel)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-profile", action="store_true")
    args = ap.parse_args()
    settings = OptimizerSettings()
    print(f"load average: {os.getloadavg()[0]:.2f} (wall = elapsed, cpu = process time)")

    one = one_candidate(100, args.repeats, settings)
    r = one["result"]
    print(
        f"one candidate, T=100: median wall {one['wall'] * 1000:.1f} ms, "
        f"cpu {one['cpu'] * 1000:.1f} ms, {one['iterations']} SQP iterations, "
        f"{one['per_iteration'] * 1000:.2f} ms/iteration, feasible={one['feasible']}, "
        f"status={r.status}"
    )
    print(f"  OSQP iterations per QP: {r.qp_iterations}")
    pt = r.phase_tracking["place"]
    print(
        f"  place: position max {pt.position_max_m * 1000:.4f} mm, "
        f"axis max {pt.orientation_max_deg:.4f} deg"
    )

    six = selection(max(3, args.repeats // 2), settings)
    sel = six["selection"]
    print(
        f"6-candidate selection, T=100: median wall {six['wall'] * 1000:.1f} ms, "
        f"cpu {six['cpu'] * 1000:.1f} ms, chosen {sel.chosen}, "
        f"feasible {[c.feasible for c in sel.candidates]}, "
        f"iterations {[c.iterations for c in sel.candidates]}"
    )

    print("scaling (one candidate):")
    for n in (50, 100, 200, 400):
        s = settings.model_copy(update={"max_knots": n})
        m = one_candidate(n, max(3, args.repeats // 2), s)
        print(
            f"  T={n:4d}: wall {m['wall'] * 1000:7.1f} ms  cpu {m['cpu'] * 1000:7.1f} ms  "
            f"{m['iterations']:3.0f} it  {m['per_iteration'] * 1000:6.2f} ms/it  "
            f"{m['per_iteration'] / n * 1e6:6.1f} us/it/knot  feasible={m['feasible']}"
        )

    if not args.no_profile:
        T0, ref, grasps, pts = scenario(100)
        ctx = OptimizerContext.create(ref, settings=settings, object_points_obj=pts, table_z=0.0)
        optimize_candidate(ctx, grasps[0], T0)
        prof = cProfile.Profile()
        prof.enable()
        for _ in range(10):
            optimize_candidate(ctx, grasps[0], T0)
        prof.disable()
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(20)
        print("cProfile, 10 candidate solves (T=100), by own time:")
        print("\n".join(buf.getvalue().splitlines()[:48]))


if __name__ == "__main__":
    main()
