"""Frames whose rigid consensus is wrong (stuck tracks outvote the object's) are caught.

A flow made here: a blob turning and translating, metric 3D tracks; at a few frames most
of the object's tracks are hidden and a group of tracks stuck at their frame-0 position
(the background showing through) is visible and agrees on "no motion": RANSAC picks it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import make_pose, pose_errors
from strep.motion.flow import Flow
from strep.motion.recovery import RecoverySettings, recover_object_motion
from strep.scene import Camera

CAM = Camera.looking_at([1.0, 0.0, 0.7], [0.45, 0.0, 0.1], width=320, height=240, fx=300.0)
JUMP_FRAMES = (15, 27, 39)


def _flow(frames: int = 40, n: int = 120, n_stuck: int = 16, seed: int = 0):
    rng = np.random.default_rng(seed)
    c0 = np.array([0.45, 0.0, 0.12])
    body = rng.normal(0.0, 0.03, (n, 3))
    s = np.linspace(0.0, 1.0, frames)
    T = np.stack(
        [
            make_pose(
                Rotation.from_rotvec([0.0, 0.3 * si, 0.8 * si]).as_matrix(),
                c0 + np.array([0.05, 0.12, 0.06]) * si,
            )
            for si in s
        ]
    )
    Xw = np.einsum("nij,pj->npi", T[:, :3, :3], body) + T[:, None, :3, 3]
    Xw[1:] += rng.normal(0.0, 0.001, Xw[1:].shape)
    vis = np.ones((frames, n), bool)
    stuck = np.arange(n - n_stuck, n)  # these slide onto the background and stay there
    Xw[:, stuck] = Xw[0, stuck]
    vis[1:, stuck] = False
    for t in JUMP_FRAMES:  # the object mostly hidden, the stuck ones seen
        vis[t, : n - n_stuck - 10] = False
        vis[t, stuck] = True
    pts = CAM.world_to_camera(Xw.reshape(-1, 3)).reshape(frames, n, 3)
    uv = CAM.project_camera(pts)
    mask = np.zeros((CAM.height, CAM.width), bool)
    u0 = np.rint(uv[0]).astype(int)
    mask[np.clip(u0[:, 1], 0, 239), np.clip(u0[:, 0], 0, 319)] = True
    depth = np.zeros((CAM.height, CAM.width))
    depth[u0[:, 1], u0[:, 0]] = pts[0, :, 2]
    flow = Flow(uv=uv.astype(np.float32), points=pts.astype(np.float32), visible=vis, fps=20.0,
                metric=True)  # fmt: skip
    return flow, mask, depth, make_pose(np.eye(3), c0), T


@pytest.mark.parametrize("on", [True, False])
def test_a_wrong_consensus_frame_is_re_registered_from_its_neighbours(on: bool) -> None:
    flow, mask, depth, T0, T_true = _flow()
    rec = recover_object_motion(
        flow, mask, depth, CAM, T0, settings=RecoverySettings(outlier_frames=on)
    )
    dp, dr = pose_errors(rec.T_world_obj @ np.linalg.inv(T0) @ T_true[0], T_true)
    if not on:  # the failure the check exists for
        assert dp[list(JUMP_FRAMES)].min() > 0.01
        return
    assert dp.max() < 0.004 and np.degrees(dr.max()) < 1.0
    d = rec.diagnosis
    assert d is not None
    jumped = [c for c in d.causes if "jumped away" in c]
    assert jumped and int(jumped[0].split()[0]) >= len(JUMP_FRAMES), d.causes
    assert not rec.bridged.any()  # the ten object tracks left at those frames suffice


def test_a_clean_flow_has_no_jumped_frames() -> None:
    flow, mask, depth, T0, _ = _flow(n_stuck=0)
    vis = np.ones_like(flow.visible)
    clean = Flow(uv=flow.uv, points=flow.points, visible=vis, fps=flow.fps, metric=True)
    d = recover_object_motion(clean, mask, depth, CAM, T0).diagnosis
    assert d is not None and not any("jumped" in c for c in d.causes)
