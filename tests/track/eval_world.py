"""Accuracy of ``strep track`` on the world's rendered videos, against the world's truth.

Run from the repository root (not collected by pytest)::

    python tests/track/eval_world.py [--task T ...] [--demo 0] [--seed 0] [--out DIR]

For each task: a case with the whole video rendered (``strep world --video``), then
``strep track`` on it (``track_scene``: the classical tracker seeded in the segment of the
oracle reply's box, lifted through the rendered depth frames: exactly the flow
``strep world --flow tracked`` writes); then against the truth:

- object tracks = tracks whose frame-0 pixel lies on the manipulated object in the exact
  (noise-free) render of frame 0; their true position at frame t is the frame-0 surface
  point (exact depth at the seed pixel, back-projected through the sub-pixel seed) moved
  with the true body trajectory;
- 2D error [px] and 3D error [mm] (camera frame) over the entries flagged visible: median
  and 90th percentile; kept = fraction of object track-frames flagged visible, and of
  object tracks visible at the last frame;
- ``strep acquire`` on the case: the recovered source trajectory against
  ``truth.trajectory``: median / max position error [mm] and rotation error [deg]; with
  ``--synthetic`` also on the same case with the synthetic flow, for comparison.

Prints one markdown table (the one in docs/track.md).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def true_object_tracks(case_root: Path, uv0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(on the object (P,) bool, true camera-frame points (T, P, 3)) for seeds ``uv0``."""
    from strep.scene.io import load_camera
    from strep.world import load_truth
    from strep.world.render import render
    from strep.world.tasks import TASK_DEFS

    truth = load_truth(case_root)
    camera = load_camera(case_root / "source" / "camera.yaml")
    src = TASK_DEFS[truth.task].layout(0)
    mi = src.index(src.manipulated)
    frame0 = render(camera, src.bodies, src.pose_list())
    u = np.clip(np.rint(uv0[:, 0]).astype(int), 0, camera.width - 1)
    v = np.clip(np.rint(uv0[:, 1]).astype(int), 0, camera.height - 1)
    on = frame0.label[v, u] == mi
    z = frame0.depth[v, u]
    p_w0 = camera.pixels_to_world(uv0, z)
    Tb = truth.body_trajectory_array()
    Tb0_inv = np.linalg.inv(Tb[0])
    p_b = p_w0 @ Tb0_inv[:3, :3].T + Tb0_inv[:3, 3]
    pts = np.stack([camera.world_to_camera(p_b @ T[:3, :3].T + T[:3, 3]) for T in Tb])
    return on, pts


def rotation_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    c = (np.einsum("nij,nij->n", Ra, Rb) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def acquire_error(
    case_root: Path,
    skill: Path,
    *,
    relative: bool = False,
    reuse: bool = False,
    depth_refine: bool = True,
) -> tuple[float, float, float, float]:
    """(median, max position error [mm], median, max rotation error [deg]) of acquire.

    ``relative``: of the relative motion A_t = T(t) T(0)^-1 applied to the true frame-0
    pose (the object's motion, without the frame-0 grounding offset); ``reuse``: the
    skill acquired already; ``depth_refine``: acquire with the per-frame depth refinement
    (``strep.motion.surface_refine``; the rendered cases have per-frame depth).
    """
    from strep.stages.acquire import acquire
    from strep.world import load_truth

    if not reuse:
        acquire(case_root / "source", skill, force=True, depth_refine=depth_refine)
    poses = np.load(skill / "trajectory.npz")["poses"]
    truth = np.asarray(load_truth(case_root).trajectory_array(), float)
    n = min(len(poses), len(truth))
    if relative:
        poses = poses[:n] @ np.linalg.inv(poses[0]) @ truth[0]
    dp = np.linalg.norm(poses[:n, :3, 3] - truth[:n, :3, 3], axis=1) * 1000
    dr = rotation_deg(poses[:n, :3, :3], truth[:n, :3, :3])
    return float(np.median(dp)), float(dp.max()), float(np.median(dr)), float(dr.max())


def axis_error(case_root: Path, skill: Path) -> dict[str, float]:
    """The relative motion's tilt error of the object's z axis (median / max, deg) and the
    recovered bounds (max over frames): about the weakest axis and on the z axis's tilt.

    The skill's axis_constrained phases hold the z axis (the tilt); the rotation about it
    is left free (docs/motion.md, "The rotation bound per axis").
    """
    from strep.world import load_truth

    z = np.load(skill / "trajectory.npz")
    poses = z["poses"]
    truth = np.asarray(load_truth(case_root).trajectory_array(), float)
    n = min(len(poses), len(truth))
    rel = poses[:n] @ np.linalg.inv(poses[0]) @ truth[0]
    c = np.clip(np.einsum("ni,ni->n", rel[:, :3, 2], truth[:n, :3, 2]), -1.0, 1.0)
    tilt = np.degrees(np.arccos(c))
    return {
        "z tilt median deg": float(np.median(tilt)),
        "z tilt max deg": float(tilt.max()),
        "rot bound max deg": float(z["bound_rot_deg"].max()),
        "z tilt bound max deg": float(z["bound_tilt_z_deg"].max()),
    }


def evaluate(task: str, cases: Path, *, demo: int, seed: int, synthetic: bool) -> dict:
    from strep.motion.flow import load_flow, save_flow
    from strep.scene.io import load_camera
    from strep.track.pipeline import track_scene
    from strep.world import generate_case

    root = cases / f"{task}_d{demo}_s{seed}"
    src = root / "source"
    gen_cpu = float("nan")
    if not (src / "flow_synthetic.npz").is_file():  # render once; --cases keeps them
        t0 = time.process_time()
        generate_case(task, root, demo=demo, seed=seed, video=True)
        gen_cpu = time.process_time() - t0
        (src / "flow.npz").rename(src / "flow_synthetic.npz")
    row: dict = {"task": task}
    if synthetic:
        shutil.copyfile(src / "flow_synthetic.npz", src / "flow.npz")
        sk0 = cases / f"{task}_synthetic_norefine_skill"
        acquire_error(root, sk0, depth_refine=False)
        qm0, _, sm0, _ = acquire_error(root, sk0, relative=True, reuse=True)
        row.update({"synthetic no-refine rel pos median mm": qm0})
        row["synthetic no-refine rel rot median deg"] = sm0
        spm, _, srm, _ = acquire_error(root, cases / f"{task}_synthetic_skill")
        row.update({"synthetic pos median mm": spm, "synthetic rot median deg": srm})
        sk = cases / f"{task}_synthetic_skill"
        qm, _, sm, _ = acquire_error(root, sk, relative=True, reuse=True)
        row.update({"synthetic rel pos median mm": qm, "synthetic rel rot median deg": sm})
    t1 = time.process_time()
    flow, rep = track_scene(src)
    track_cpu = time.process_time() - t1
    n_seeds = int(rep.extra["object_seeds"] + rep.extra["background_seeds"])
    save_flow(src / "flow.npz", flow)
    flow = load_flow(src / "flow.npz")
    on, truth_pts = true_object_tracks(root, flow.uv[0].astype(float))
    # handed-over tracks (strep.track.handover) were never seen at frame 0: their truth is
    # not the frame-0 surface point, so 2D/3D errors are over the frame-0 seeds only
    on &= np.arange(flow.n_tracks) < n_seeds
    vis = flow.visible[:, on]
    camera = load_camera(src / "camera.yaml")
    uv_true = camera.project_camera(truth_pts[:, on])
    e2 = np.linalg.norm(flow.uv[:, on] - uv_true, axis=-1)[vis]
    e3 = np.linalg.norm(flow.points[:, on] - truth_pts[:, on], axis=-1)[vis] * 1000
    row.update(
        {
            "frames": flow.n_frames,
            "object tracks": int(on.sum()),
            "2D median px": float(np.median(e2)),
            "2D p90 px": float(np.percentile(e2, 90)),
            "3D median mm": float(np.median(e3)),
            "3D p90 mm": float(np.percentile(e3, 90)),
            "visible fraction": float(vis.mean()),
            "kept at end": float(vis[-1].mean()),
            "handed over": int(rep.extra.get("handed_over", 0)),
        }
    )
    # the ablation: the same tracked flow acquired without the per-frame depth refinement
    sk0 = cases / f"{task}_norefine_skill"
    acquire_error(root, sk0, depth_refine=False)
    qm0, _, sm0, sx0 = acquire_error(root, sk0, relative=True, reuse=True)
    row.update({"no-refine rel pos median mm": qm0, "no-refine rel rot median deg": sm0})
    row["no-refine rel rot max deg"] = sx0
    row.update({f"no-refine {k}": v for k, v in axis_error(root, sk0).items()})
    pm, px, rm, rx = acquire_error(root, cases / f"{task}_skill")
    row.update({"pos median mm": pm, "pos max mm": px, "rot median deg": rm, "rot max deg": rx})
    qm, qx, sm, sx = acquire_error(root, cases / f"{task}_skill", relative=True, reuse=True)
    row.update({"rel pos median mm": qm, "rel pos max mm": qx, "rel rot median deg": sm})
    row["rel rot max deg"] = sx
    row.update(axis_error(root, cases / f"{task}_skill"))
    row["render cpu s"] = gen_cpu
    row["track cpu s"] = track_cpu
    return row


def main() -> None:
    from strep.world import TASKS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", action="append", default=None)
    ap.add_argument("--demo", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--synthetic", action="store_true", help="also acquire from synthetic flow")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    ap.add_argument(
        "--cases", type=Path, default=None, help="keep the rendered cases here (and reuse them)"
    )
    args = ap.parse_args()
    work = args.cases or Path(tempfile.mkdtemp(prefix="strep_track_eval_"))
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        for task in args.task or TASKS:
            rows.append(
                evaluate(task, work, demo=args.demo, seed=args.seed, synthetic=args.synthetic)
            )
            print(json.dumps(rows[-1]), flush=True)
    finally:
        if args.cases is None:
            shutil.rmtree(work, ignore_errors=True)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2) + "\n")
    cols = [k for k in rows[0] if k != "task"]
    print("| task | " + " | ".join(cols) + " |")
    print("| --- " * (len(cols) + 1) + "|")
    for r in rows:
        cells = [f"{r[c]:.2f}" if isinstance(r[c], float) else str(r[c]) for c in cols]
        print(f"| {r['task']} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
