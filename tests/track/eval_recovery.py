"""Motion recovery on world cases with and without one ``RecoverySettings`` field.

Run from the repository root (not collected by pytest)::

    python tests/track/eval_recovery.py CASE_DIR ... [--off outlier_frames]

Each CASE_DIR is a world case (``strep world``, or one kept by ``eval_world.py --cases``):
its ``source/flow.npz`` is recovered with the oracle reply's segment, once with the
field set to False and once with the defaults, and the relative motion (A_t applied to
the true frame-0 pose) compared with ``truth.trajectory``: median / max position [mm]
and rotation [deg] error, whether the bounds cover every frame, bridged frames and the
"jumped" cause. Prints one line per case and setting.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np


def main() -> None:
    from scipy.spatial.transform import Rotation

    from strep.grounding import object_frame
    from strep.motion.flow import load_flow
    from strep.motion.recovery import RecoverySettings, recover_object_motion
    from strep.skill.models import SourceReply
    from strep.vlm.session import load_scene_input
    from strep.world import load_truth

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+", type=Path)
    ap.add_argument("--off", default="outlier_frames", help="a bool RecoverySettings field")
    args = ap.parse_args()
    for root in args.cases:
        src = root / "source"
        scene = load_scene_input(src, role="source")
        reply = SourceReply.model_validate(json.loads((src / "vlm/source.json").read_text()))
        obj = object_frame(scene, reply.grounding.manipulated)
        flow = load_flow(src / "flow.npz")
        truth = np.asarray(load_truth(root).trajectory_array(), float)
        off = dataclasses.replace(RecoverySettings(), **{args.off: False})
        for name, st in ((f"{args.off}=False", off), ("default", RecoverySettings())):
            m = recover_object_motion(
                flow, obj.mask, scene.depth, scene.camera, obj.T_world_obj, settings=st
            )
            n = min(len(truth), flow.n_frames)
            A = m.T_world_obj[:n] @ np.linalg.inv(m.T_world_obj[0]) @ truth[0]
            dp = np.linalg.norm(A[:, :3, 3] - truth[:n, :3, 3], axis=1) * 1000
            E = np.einsum("nji,njk->nik", truth[:n, :3, :3], A[:, :3, :3])
            dr = np.degrees(np.linalg.norm(Rotation.from_matrix(E).as_rotvec(), axis=1))
            d = m.diagnosis
            assert d is not None
            cov_p = bool(np.all(dp <= d.bound_pos_m[:n] * 1000 + 1e-6))
            cov_r = bool(np.all(dr <= d.bound_rot_deg[:n] + 1e-6))
            jumped = [c.split(":")[0] for c in d.causes if "jumped" in c]
            print(
                f"{root.name} {name}: pos {np.median(dp):.2f} / {dp.max():.2f} mm, rot "
                f"{np.median(dr):.2f} / {dr.max():.2f} deg, bound covers pos {cov_p} rot "
                f"{cov_r}, bridged {int(m.bridged.sum())} {jumped}",
                flush=True,
            )


if __name__ == "__main__":
    main()
