"""Benchmark: motion recovery accuracy and speed, and transfer speed (run on demand).

    .venv/bin/python benchmarks/bench_motion.py [--repeats 7]

Prints markdown tables: recovery accuracy on synthetic flows (box and cylinder, three
seeds each: 30 % hand tracks, 3 % gross outliers, 2 mm noise, 20 % burst occlusion
plus a 4-frame full occlusion, tracker depth 7 % off plus 3 cm); median run time of
recovery for 200 frames x 2,000 tracks; median run time of ``build_reference`` for a
300-frame trajectory per geometry. BLAS is pinned to one thread (one core).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from strep.geometry.se3 import make_pose, pose_errors, rotation_about  # noqa: E402
from strep.geometry.target import Target  # noqa: E402
from strep.motion.recovery import recover_object_motion  # noqa: E402
from strep.motion.synthetic import make_synthetic_flow, scripted_motion  # noqa: E402
from strep.skill.models import Phase  # noqa: E402
from strep.transfer.build import build_reference  # noqa: E402
from strep.vocab import Geometry, MotionSource, Reference  # noqa: E402


def accuracy_table() -> None:
    print(
        "| shape | seed | tracks | median pos [mm] | p95 pos [mm] | median rot [deg] | "
        "p95 rot [deg] | bridged | depth s, b [m] |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    all_dp, all_dr = [], []
    for shape in ("box", "cylinder"):
        for seed in range(3):
            syn = make_synthetic_flow(shape=shape, n_tracks=2000, seed=seed)  # type: ignore[arg-type]
            rec = recover_object_motion(
                syn.flow, syn.object_mask, syn.depth_m, syn.camera, syn.T_world_obj0
            )
            dp, dr = pose_errors(rec.T_world_obj, syn.T_world_obj_true)
            dr = np.degrees(dr)
            all_dp.append(dp)
            all_dr.append(dr)
            print(
                f"| {shape} | {seed} | {rec.n_object_tracks} | {np.median(dp) * 1e3:.2f} | "
                f"{np.percentile(dp, 95) * 1e3:.2f} | {np.median(dr):.2f} | "
                f"{np.percentile(dr, 95):.2f} | {int(rec.bridged.sum())} | "
                f"{rec.depth_scale:.4f}, {rec.depth_shift_m:+.4f} |"
            )
    dp_all, dr_all = np.concatenate(all_dp), np.concatenate(all_dr)
    print(
        f"| all | | | {np.median(dp_all) * 1e3:.2f} | {np.percentile(dp_all, 95) * 1e3:.2f} | "
        f"{np.median(dr_all):.2f} | {np.percentile(dr_all, 95):.2f} | | truth 0.9346, -0.0280 |"
    )


def ablation_table() -> None:
    """What each step buys, on the box flow of seed 0 (2,000 tracks)."""
    from dataclasses import replace

    from strep.motion.recovery import RecoverySettings

    syn = make_synthetic_flow(shape="box", n_tracks=2000, seed=0)
    base = RecoverySettings()
    variants = {
        "full pipeline": (syn.flow, base),
        "no outlier rejection (least squares on all tracks)": (
            syn.flow,
            replace(base, inlier_threshold_m=1e3),
        ),
        "no depth alignment (tracker depth used as metric)": (replace(syn.flow, metric=True), base),
        "no temporal smoothing": (syn.flow, replace(base, smoothing_cutoff_hz=None)),
    }
    print("\n| variant | median pos [mm] | p95 pos [mm] | median rot [deg] | p95 rot [deg] |")
    print("|---|---|---|---|---|")
    for name, (flow, settings) in variants.items():
        rec = recover_object_motion(
            flow, syn.object_mask, syn.depth_m, syn.camera, syn.T_world_obj0, settings=settings
        )
        dp, dr = pose_errors(rec.T_world_obj, syn.T_world_obj_true)
        dr = np.degrees(dr)
        print(
            f"| {name} | {np.median(dp) * 1e3:.2f} | {np.percentile(dp, 95) * 1e3:.2f} | "
            f"{np.median(dr):.2f} | {np.percentile(dr, 95):.2f} |"
        )


def _median_time(fn, repeats: int) -> float:  # type: ignore[no-untyped-def]
    fn()  # warm-up (imports, caches)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def timing(repeats: int) -> None:
    syn = make_synthetic_flow(n_frames=200, n_tracks=2000, seed=0)

    def run() -> None:
        recover_object_motion(syn.flow, syn.object_mask, syn.depth_m, syn.camera, syn.T_world_obj0)

    t = _median_time(run, repeats)
    print(f"\n| task | median [s] |\n|---|---|\n| recovery, 200 frames x 2000 tracks | {t:.3f} |")

    T0 = make_pose(np.eye(3), [0.5, 0.05, 0.06])
    T_src = T0 @ scripted_motion(300, 30.0)
    phases = [
        Phase(name="approach", frames=[0, 59], motion=MotionSource.transition),
        Phase(
            name="act",
            frames=[60, 239],
            motion=MotionSource.retain_video,
            reference=Reference.target,
        ),
        Phase(
            name="after",
            frames=[240, 299],
            motion=MotionSource.retain_video,
            reference=Reference.phase_initial,
        ),
    ]
    T0d = make_pose(rotation_about([0, 0, 1.0], 0.4), [0.45, -0.1, 0.06])
    n = np.array([0.0, 0.1, 1.0]) / np.linalg.norm([0.0, 0.1, 1.0])
    targets = {
        Geometry.point: Target(Geometry.point, point=np.array([0.6, 0.1, 0.0])),
        Geometry.point_normal: Target(Geometry.point_normal, point=np.zeros(3), normal=n),
        Geometry.plane: Target(Geometry.plane, point=np.zeros(3), normal=n),
        Geometry.axis: Target(Geometry.axis, point=np.zeros(3), direction=n),
        Geometry.full_6D_pose: Target(
            Geometry.full_6D_pose, pose=make_pose(np.eye(3), [0.6, 0, 0])
        ),
    }
    for g, tgt in targets.items():

        def build(g: Geometry = g, tgt: Target = tgt) -> None:
            build_reference(T_src, phases, [None] * 3, g, tgt, tgt, T0d, fps=30.0)

        print(f"| transfer {g.value}, 300 frames | {_median_time(build, repeats) * 1e3:.2f} ms |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip-accuracy", action="store_true")
    args = ap.parse_args()
    if not args.skip_accuracy:
        accuracy_table()
        ablation_table()
    timing(args.repeats)


if __name__ == "__main__":
    main()
