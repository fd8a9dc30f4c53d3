"""The per-frame depth refinement (strep.motion.surface_refine) on the kept world cases.

Run from the repository root after ``tests/track/eval_world.py --cases DIR`` has rendered
and tracked the cases (it leaves the tracked flow in ``source/flow.npz`` and the world's
synthetic one in ``source/flow_synthetic.npz``)::

    python tests/track/eval_refine.py --cases DIR [--task T ...]

For each task and flow, ``recover_object_motion`` (what ``strep acquire`` runs, without
the VLM and the skill files) with and without the scene's per-frame depth; the relative
motion A_t = T(t) T(0)^-1 applied to the true frame-0 pose against ``truth.trajectory``:
median / max position [mm] and rotation [deg] error, the z axis's tilt error, the
recovered bounds (max over frames) and the CPU time. One JSON row per line.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    from strep.grounding import object_frame
    from strep.motion.flow import load_flow
    from strep.motion.recovery import recover_object_motion
    from strep.scene import load_scene
    from strep.skill.models import ManipulatedCue
    from strep.track.io import scene_depth_frames
    from strep.world import TASKS, load_truth

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=Path, required=True)
    ap.add_argument("--task", action="append", default=None)
    ap.add_argument("--demo", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for task in args.task or TASKS:
        root = args.cases / f"{task}_d{args.demo}_s{args.seed}"
        src = root / "source"
        scene = load_scene(src)
        reply = json.loads((src / "vlm" / "source.json").read_text())
        obj = object_frame(scene, ManipulatedCue.model_validate(reply["grounding"]["manipulated"]))
        truth = np.asarray(load_truth(root).trajectory_array(), float)
        for name in ("flow.npz", "flow_synthetic.npz"):
            flow = load_flow(src / name)
            for refine in (False, True):
                frames = scene_depth_frames(src, scene.camera, flow.n_frames) if refine else None
                t0 = time.process_time()
                rec = recover_object_motion(
                    flow, obj.mask, scene.depth, scene.camera, obj.T_world_obj, depth_frames=frames
                )
                cpu = time.process_time() - t0
                P = rec.T_world_obj
                n = min(len(P), len(truth))
                rel = P[:n] @ np.linalg.inv(P[0]) @ truth[0]
                c = (np.einsum("nij,nij->n", rel[:, :3, :3], truth[:n, :3, :3]) - 1.0) / 2.0
                rot = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
                pos = np.linalg.norm(rel[:, :3, 3] - truth[:n, :3, 3], axis=1) * 1000
                cz = np.clip(np.einsum("ni,ni->n", rel[:, :3, 2], truth[:n, :3, 2]), -1.0, 1.0)
                tilt = np.degrees(np.arccos(cz))
                d = rec.diagnosis
                assert d is not None
                ref = rec.depth_refinement
                row = {
                    "task": task,
                    "flow": "tracked" if name == "flow.npz" else "synthetic",
                    "depth refine": refine,
                    "pos median mm": float(np.median(pos)),
                    "pos max mm": float(pos.max()),
                    "rot median deg": float(np.median(rot)),
                    "rot max deg": float(rot.max()),
                    "z tilt median deg": float(np.median(tilt)),
                    "z tilt max deg": float(tilt.max()),
                    "rot bound max deg": float(d.bound_rot_deg.max()),
                    "z tilt bound max deg": float(d.bound_tilt_deg["z"].max()),
                    "refined frames": int(ref.refined.sum()) if ref is not None else 0,
                    "frames": int(n),
                    "cpu s": cpu,
                }
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
