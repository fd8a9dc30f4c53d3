"""Evaluation: motion recovery per tracker profile x depth error model on the synthetic world.

    nice -n 10 .venv/bin/python benchmarks/eval_depth.py --root /tmp/strep_depth_eval -j 2

For every tracker profile (dense, object-only, metric) and depth error model (scale,
affine, inverse-affine, drift; metric flows have none), six tasks x ``--seeds`` seeds:
generate the world case (cached under ``--root``), ground the source object with
strep's own grounding on the recorded reply, recover the motion, and compare the
relative object motion A_t = T(t) T(0)^-1 with the truth's (position of the object
centroid and rotation angle, every frame). Prints one markdown table row per profile x
model (median and p95 over all frames of all cases, the worst case's median, how
often the warning fired, and whether the printed bound covered the actual error) and a
per-case CSV to ``--csv``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

CELLS: list[tuple[str, str | None]] = [
    ("dense", "scale"),
    ("dense", "affine"),
    ("dense", "inverse-affine"),
    ("dense", "drift"),
    ("object-only", "scale"),
    ("object-only", "affine"),
    ("object-only", "inverse-affine"),
    ("object-only", "drift"),
    ("metric", None),
]


def motion_errors(T: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame errors of the relative motion: centroid position [m], rotation angle [deg]."""
    from strep.geometry.se3 import pose_errors

    A = T @ np.linalg.inv(T[0])
    A_true = T_true @ np.linalg.inv(T_true[0])
    # the motion applied to the true frame-0 object frame: compares the centroid path
    dp, dr = pose_errors(A @ T_true[0], A_true @ T_true[0])
    return dp, np.degrees(dr)


def run_case(args: tuple[str, str, str | None, int]) -> dict[str, Any]:
    root, profile, model, task_seed = args[0], args[1], args[2], args[3]
    task_index, seed = divmod(task_seed, 100)
    from strep.grounding import object_frame
    from strep.motion.diagnosis import motion_warnings
    from strep.motion.flow import load_flow
    from strep.motion.recovery import recover_object_motion
    from strep.scene import load_scene
    from strep.skill.models import SourceReply
    from strep.world import TASKS, generate_case, world_noise

    task = TASKS[task_index]
    case_dir = Path(root) / f"{profile}_{model or 'none'}" / f"{task}_s{seed}"
    if not (case_dir / "truth.json").is_file():
        generate_case(task, case_dir, seed=seed, noise=world_noise(profile, model))
    truth = json.loads((case_dir / "truth.json").read_text())
    scene = load_scene(case_dir / "source")
    flow = load_flow(case_dir / "source" / "flow.npz")
    reply = SourceReply.model_validate_json((case_dir / "source/vlm/source.json").read_text())
    obj = object_frame(scene, reply.grounding.manipulated)
    rec = recover_object_motion(flow, obj.mask, scene.depth, scene.camera, obj.T_world_obj)
    T_true = np.asarray(truth["trajectory"], dtype=float)
    dp, dr = motion_errors(rec.T_world_obj, T_true)
    d = rec.diagnosis
    assert d is not None
    return {
        "profile": profile,
        "model": model or "none",
        "task": task,
        "seed": seed,
        "dp": dp.tolist(),
        "dr": dr.tolist(),
        "fitted": d.model,
        "bound_pos": d.bound_pos_m.tolist(),
        "bound_rot": d.bound_rot_deg.tolist(),
        "warn": bool(motion_warnings(d.record(), tol_pos_m=0.02, tol_rot_deg=5.0)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default="/tmp/strep_depth_eval")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("-j", "--jobs", type=int, default=1)
    ap.add_argument("--csv", default=None)
    ap.add_argument("--cells", default=None, help="comma list of profile:model to run")
    ap.add_argument(
        "--jsonl", default=None, help="append each case's result here as it finishes (resumable)"
    )
    args = ap.parse_args()
    cells = CELLS
    if args.cells:
        want = set(args.cells.split(","))
        cells = [c for c in CELLS if f"{c[0]}:{c[1] or 'none'}" in want]
    jobs = [
        (args.root, p, m, ti * 100 + s)
        for p, m in cells
        for ti in range(6)
        for s in range(args.seeds)
    ]
    done: dict[tuple[str, str, str, int], dict[str, Any]] = {}
    if args.jsonl and Path(args.jsonl).is_file():
        for line in Path(args.jsonl).read_text().splitlines():
            r = json.loads(line)
            done[(r["profile"], r["model"], r["task"], r["seed"])] = r
    from strep.world import TASKS

    todo = [j for j in jobs if (j[1], j[2] or "none", TASKS[j[3] // 100], j[3] % 100) not in done]
    if args.jobs > 1:
        from multiprocessing import get_context

        with get_context("spawn").Pool(args.jobs) as pool:
            new = pool.map(run_case, todo, chunksize=1)
    else:
        new = []
        for j in todo:
            new.append(run_case(j))
            if args.jsonl:
                with open(args.jsonl, "a") as fh:
                    fh.write(json.dumps(new[-1]) + "\n")
    for r in new:
        done[(r["profile"], r["model"], r["task"], r["seed"])] = r
    results = list(done.values())
    cells = [
        c
        for c in cells
        if any(r["profile"] == c[0] and r["model"] == (c[1] or "none") for r in results)
    ]
    print(
        "| tracker | depth model | cases | median pos [mm] | p95 pos [mm] | median rot [deg] | "
        "p95 rot [deg] | worst case median pos [mm] | models chosen | warned | bound covers |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for p, m in cells:
        rs = [r for r in results if r["profile"] == p and r["model"] == (m or "none")]
        dp = np.concatenate([r["dp"] for r in rs]) * 1e3
        dr = np.concatenate([r["dr"] for r in rs])
        worst = max(float(np.median(r["dp"])) for r in rs) * 1e3
        chosen: dict[str, int] = {}
        for r in rs:
            chosen[r["fitted"]] = chosen.get(r["fitted"], 0) + 1
        warned = [r for r in rs if r["warn"]]
        covered = sum(
            bool(
                np.all(np.asarray(r["dp"]) <= np.asarray(r["bound_pos"]) + 1e-9)
                and np.all(np.asarray(r["dr"]) <= np.asarray(r["bound_rot"]) + 1e-9)
            )
            for r in rs
        )
        print(
            f"| {p} | {m or '-'} | {len(rs)} | {np.median(dp):.2f} | {np.percentile(dp, 95):.2f} "
            f"| {np.median(dr):.2f} | {np.percentile(dr, 95):.2f} | {worst:.2f} | "
            + ", ".join(f"{k} {v}" for k, v in sorted(chosen.items()))
            + f" | {len(warned)} | {covered}/{len(rs)} |"
        )
    if args.csv:
        with open(args.csv, "w") as fh:
            fh.write(
                "tracker,depth_model,task,seed,fitted,median_mm,p95_mm,median_deg,p95_deg,max_bound_mm,warned\n"
            )
            for r in results:
                fh.write(
                    f"{r['profile']},{r['model']},{r['task']},{r['seed']},{r['fitted']},"
                    f"{np.median(r['dp']) * 1e3:.3f},{np.percentile(r['dp'], 95) * 1e3:.3f},"
                    f"{np.median(r['dr']):.3f},{np.percentile(r['dr'], 95):.3f},"
                    f"{max(r['bound_pos']) * 1e3:.2f},{int(r['warn'])}\n"
                )


if __name__ == "__main__":
    main()
