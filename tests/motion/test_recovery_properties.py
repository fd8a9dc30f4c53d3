"""Recovery is exact on clean flows of any rigid motion (hypothesis), whatever the frames."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import make_pose, pose_errors, transform_points
from strep.motion.flow import Flow
from strep.motion.recovery import RecoverySettings, recover_object_motion
from strep.motion.synthetic import look_at_camera


@settings(max_examples=15, deadline=None)
@given(st.integers(min_value=0, max_value=2**31 - 1), st.booleans())
def test_clean_rigid_flow_is_recovered_exactly(seed: int, smooth: bool) -> None:
    rng = np.random.default_rng(seed)
    cam = look_at_camera([1.2, -0.3, 0.6], [0.5, 0.0, 0.1])
    N, K = 25, 80
    # a random object (points in the object frame) and a random smooth rigid motion
    pts_obj = rng.uniform(-0.05, 0.05, (K, 3))
    T0 = make_pose(np.eye(3), [0.5 + rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.1])
    s = np.linspace(0, 1, N)[:, None]
    rv = s * rng.normal(0, 0.6, 3)  # up to ~60 deg
    dp = s * rng.normal(0, 0.08, 3)
    T_true = T0 @ make_pose(Rotation.from_rotvec(rv).as_matrix(), dp)
    X = transform_points(T_true, pts_obj)  # (N, K, 3) world
    Pc = cam.world_to_camera(X)
    uv = cam.project_camera(Pc)
    mask = np.zeros((cam.height, cam.width), dtype=bool)
    c, r = np.rint(uv[0, :, 0]).astype(int), np.rint(uv[0, :, 1]).astype(int)
    mask[np.clip(r, 0, cam.height - 1), np.clip(c, 0, cam.width - 1)] = True
    depth = np.zeros((cam.height, cam.width), dtype=np.float32)
    flow = Flow(
        uv=uv.astype(np.float32),
        points=Pc.astype(np.float32),
        visible=np.ones((N, K), dtype=bool),
        fps=30.0,
        metric=True,
    )
    opts = RecoverySettings() if smooth else replace(RecoverySettings(), smoothing_cutoff_hz=None)
    rec = recover_object_motion(flow, mask, depth, cam, T0, settings=opts)
    dpos, drot = pose_errors(rec.T_world_obj, T_true)
    assert dpos.max() < (2e-4 if smooth else 2e-5)
    assert np.degrees(drot.max()) < (0.05 if smooth else 0.005)
    assert rec.inlier_count[1:].min() == K and not rec.bridged.any()
