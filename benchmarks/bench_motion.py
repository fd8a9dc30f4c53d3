"""Benchmark: motion recovery accuracy and speed, and transfer speed (run on demand).

    .venv/bin/python benchmarks/bench_motion.py [--repeats 7] [--world /tmp/strep_world]

Prints markdown tables: recovery accuracy on synthetic flows (box and cylinder, three
seeds each: 30 % hand tracks, 3 % gross outliers, 2 mm noise, 20 % burst occlusion
plus a 4-frame full occlusion, tracker depth 7 % off plus 3 cm); median run time of
recovery for 200 frames x 2,000 tracks; median run time of ``build_reference`` for a
300-frame trajectory per geometry; with ``--world``, recovery on one source case of
every task of the synthetic world (``strep.world``, cases generated on first use).
BLAS is pinned to one thread (one core).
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
    drift = make_synthetic_flow(
        shape="box", n_tracks=2000, seed=0, depth_drift=0.025, depth_jitter=0.003
    )
    good_guess = make_synthetic_flow(shape="box", n_tracks=2000, seed=0, occluded_noise_m=0.002)
    noisy = make_synthetic_flow(shape="box", n_tracks=150, seed=3, noise_m=0.004)
    base = RecoverySettings()
    variants = [
        ("standard flow: full pipeline", syn, syn.flow, base),
        (
            "standard flow: no outlier rejection (least squares on all tracks)",
            syn,
            syn.flow,
            replace(base, inlier_threshold_m=1e3),
        ),
        (
            "standard flow: no depth alignment (tracker depth used as metric)",
            syn,
            replace(syn.flow, metric=True),
            base,
        ),
        ("+ depth drift 2.5 %, jitter 0.3 %: full pipeline", drift, drift.flow, base),
        (
            "+ depth drift 2.5 %, jitter 0.3 %: no per-frame depth gain",
            drift,
            drift.flow,
            replace(base, per_frame_depth_gain=False),
        ),
        ("good occluded guesses (2 mm): full pipeline", good_guess, good_guess.flow, base),
        (
            "good occluded guesses (2 mm): no occluded-track fallback",
            good_guess,
            good_guess.flow,
            replace(base, use_occluded_tracks=False),
        ),
        ("150 tracks, 4 mm noise: GCV smoothing (default)", noisy, noisy.flow, base),
        (
            "150 tracks, 4 mm noise: 6 Hz Butterworth",
            noisy,
            noisy.flow,
            replace(base, smoothing="butterworth"),
        ),
        (
            "150 tracks, 4 mm noise: no smoothing",
            noisy,
            noisy.flow,
            replace(base, smoothing_cutoff_hz=None),
        ),
    ]
    print("\n| variant | median pos [mm] | p95 pos [mm] | median rot [deg] | p95 rot [deg] |")
    print("|---|---|---|---|---|")
    for name, case, flow, settings in variants:
        rec = recover_object_motion(
            flow, case.object_mask, case.depth_m, case.camera, case.T_world_obj0, settings=settings
        )
        dp, dr = pose_errors(rec.T_world_obj, case.T_world_obj_true)
        dr = np.degrees(dr)
        print(
            f"| {name} | {np.median(dp) * 1e3:.2f} | {np.percentile(dp, 95) * 1e3:.2f} | "
            f"{np.median(dr):.2f} | {np.percentile(dr, 95):.2f} |"
        )


def world_table(root: str) -> None:
    """Recovery on the synthetic world's source cases (strep.world), one per task."""
    import json
    from pathlib import Path

    from strep.grounding import object_frame
    from strep.motion.flow import load_flow
    from strep.scene import load_scene
    from strep.skill.models import SourceReply
    from strep.world.case import TASKS, generate_case

    print(
        "\n| world task | frames | fps | tracks | median pos [mm] | p95 pos [mm] | "
        "median rot [deg] | p95 rot [deg] | occluded-fit frames | bridged |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for task in TASKS:
        case_dir = Path(root) / task
        if not (case_dir / "truth.json").is_file():
            generate_case(task, case_dir)
        truth = json.loads((case_dir / "truth.json").read_text())
        scene = load_scene(case_dir / "source")
        flow = load_flow(case_dir / "source" / "flow.npz")
        reply = SourceReply.model_validate_json((case_dir / "source/vlm/source.json").read_text())
        obj = object_frame(scene, reply.grounding.manipulated)
        rec = recover_object_motion(flow, obj.mask, scene.depth, scene.camera, obj.T_world_obj)
        T_true = np.asarray(truth["trajectory"], dtype=float)
        # compare motions: the grounded frame-0 object frame differs from the truth's by mm
        T_cmp = rec.T_world_obj @ np.linalg.inv(obj.T_world_obj) @ T_true[0]
        dp, dr = pose_errors(T_cmp, T_true)
        dr = np.degrees(dr)
        occl = 0 if rec.from_occluded is None else int(rec.from_occluded.sum())
        print(
            f"| {task} | {flow.n_frames} | {flow.fps:g} | {rec.n_object_tracks} | "
            f"{np.median(dp) * 1e3:.2f} | {np.percentile(dp, 95) * 1e3:.2f} | "
            f"{np.median(dr):.2f} | {np.percentile(dr, 95):.2f} | {occl} | "
            f"{int(rec.bridged.sum())} |"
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
        "point": Target("point", point=np.array([0.6, 0.1, 0.0])),
        "point_normal": Target("point_normal", point=np.zeros(3), normal=n),
        "plane": Target("plane", point=np.zeros(3), normal=n),
        "axis": Target("axis", point=np.zeros(3), direction=n),
        "full_6D_pose": Target("full_6D_pose", pose=make_pose(np.eye(3), [0.6, 0, 0])),
    }
    for g, tgt in targets.items():

        def build(g: Geometry = g, tgt: Target = tgt) -> None:
            build_reference(T_src, phases, [None] * 3, g, tgt, tgt, T0d, fps=30.0)

        print(f"| transfer {g.value}, 300 frames | {_median_time(build, repeats) * 1e3:.2f} ms |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument(
        "--world", metavar="DIR", help="also run on strep.world source cases (generated into DIR)"
    )
    args = ap.parse_args()
    if not args.skip_accuracy:
        accuracy_table()
        ablation_table()
    if args.world is not None:
        world_table(args.world)
    timing(args.repeats)


if __name__ == "__main__":
    main()
