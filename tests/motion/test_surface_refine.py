"""Per-frame refinement of the object's motion on its depth (strep.motion.surface_refine).

The depth images here are this file's own: an analytic ray cast of boxes (slab test)
with Gaussian noise, not strep.world's renderer; the tracks are this file's too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image
from scipy.spatial.transform import Rotation

from strep.errors import StrepInputError
from strep.geometry.se3 import make_pose
from strep.motion.diagnosis import rotation_gains
from strep.motion.flow import Flow
from strep.motion.recovery import recover_object_motion, refined_gains
from strep.motion.surface_refine import (
    DepthRefinement,
    increment_pose,
    refine_motion_on_depth,
    surface_model,
    track_information,
)
from strep.scene import Camera
from strep.track.io import scene_depth_frames

CAM = Camera.looking_at([0.75, -0.3, 0.45], [0.3, 0.0, 0.1], width=320, height=240, fx=420.0)
C0 = np.array([0.3, 0.0, 0.1])
HALF = np.array([0.02, 0.008, 0.07])  # a 4 x 1.6 x 14 cm bar standing on its end


def _cast(boxes: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Exact depth (H, W) [m] of boxes (pose T_world_box, half extents), 0 = miss."""
    v, u = np.mgrid[0 : CAM.height, 0 : CAM.width].astype(float)
    ray_c = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], -1)
    Twc = CAM.T_wc
    o = Twc[:3, 3]
    d = ray_c @ Twc[:3, :3].T  # t along this ray is the depth along the optical axis
    best = np.full(u.shape, np.inf)
    for T, h in boxes:
        ob = T[:3, :3].T @ (o - T[:3, 3])
        db = d @ T[:3, :3]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-h - ob) / db
            t2 = (h - ob) / db
        tmin = np.nanmax(np.minimum(t1, t2), axis=-1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (tmax >= tmin) & (tmin > 0)
        best = np.where(hit & (tmin < best), tmin, best)
    return np.where(np.isfinite(best), best, 0.0)


def _noisy(z: np.ndarray, rng: np.random.Generator, sigma: float = 0.001) -> np.ndarray:
    return np.where(z > 0, z + rng.normal(0.0, sigma, z.shape), 0.0)


def _motion(frames: int, turn_deg: float = 18.0) -> np.ndarray:
    s = np.linspace(0.0, 1.0, frames)
    return np.stack(
        [
            make_pose(
                Rotation.from_rotvec([0.0, 0.0, np.radians(turn_deg) * si]).as_matrix(),
                C0 + np.array([0.0, 0.04, 0.02]) * si,
            )
            for si in s
        ]
    )


def _about_z_deg(A: np.ndarray, A_true: np.ndarray) -> float:
    E = A_true[:3, :3].T @ A[:3, :3]
    return float(np.degrees(Rotation.from_matrix(E).as_rotvec()[2]))


def _strip_tracks(n: int = 60, seed: int = 0) -> np.ndarray:
    """Frame-0 track points (n, 3) on the bar's wide face, within 3 mm of its long axis."""
    rng = np.random.default_rng(seed)
    face = np.stack(
        [rng.uniform(-0.003, 0.003, n), np.full(n, -HALF[1]), rng.uniform(-0.06, 0.06, n)], 1
    )
    return face + C0


def _frames(T_true: np.ndarray, z0: np.ndarray, rng: np.random.Generator, hand: str) -> list:
    """Noisy depth of the bar per frame; ``hand``: "none", "in front" (a box 3 cm in front
    of the bar's upper half, moving with it) or "removed" (those pixels without a reading)."""
    hand_pose = make_pose(np.eye(3), C0 + np.array([0.0, -0.03, 0.05]))
    out = [z0]
    for T in T_true[1:]:
        bar = _cast([(T, HALF)])
        both = _cast([(T, HALF), (T @ hand_pose @ np.linalg.inv(T_true[0]), HALF)])
        z = {"none": bar, "in front": both, "removed": np.where(both != bar, 0.0, bar)}[hand]
        out.append(_noisy(z, rng))
    return out


def test_the_depth_fixes_the_rotation_the_tracks_barely_see_and_the_hand_does_not_pull() -> None:
    """Tracks 8 deg off about the bar's long axis; the depth brings it within 1.5 deg. With a
    hand in front of the bar's upper half the result is the one without those pixels."""
    T_true = _motion(6)
    rng = np.random.default_rng(1)
    z0 = _noisy(_cast([(T_true[0], HALF)]), rng)
    mask = _cast([(T_true[0], HALF)]) > 0
    model = surface_model(mask, z0, CAM)
    assert len(model.points) > 500
    X0 = _strip_tracks()
    n = len(X0)
    # the tracks' motion: right but for 8 deg about the vertical through their centroid
    c = X0.mean(axis=0)
    err = (
        make_pose(np.eye(3), c)
        @ make_pose(Rotation.from_rotvec([0, 0, np.radians(8.0)]).as_matrix(), np.zeros(3))
        @ make_pose(np.eye(3), -c)
    )
    A_true = T_true @ np.linalg.inv(T_true[0])
    A = A_true @ err
    A[0] = np.eye(4)
    skip = np.zeros(len(A), bool)
    skip[0] = True
    outs = {}
    for hand in ("none", "in front", "removed"):
        frames = _frames(T_true, z0, np.random.default_rng(2), hand)
        outs[hand] = refine_motion_on_depth(
            A, model, frames.__getitem__, CAM, X0, np.full(len(A), 0.002), np.full(len(A), n), skip
        )
    np.testing.assert_allclose(outs["in front"].A, outs["removed"].A, atol=1e-12)
    for out in (outs["none"], outs["in front"]):
        assert out.refined[1:].all() and not out.refined[0]
        for t in range(1, len(A)):
            assert abs(_about_z_deg(A[t], A_true[t])) > 7.9
            assert abs(_about_z_deg(out.A[t], A_true[t])) < 1.5
            moved = (out.A[t] - A_true[t]) @ np.append(C0, 1.0)  # the bar's centre
            assert np.linalg.norm(moved[:3]) < 0.002
            # the fused covariance: far smaller about the long axis, no larger elsewhere
            assert out.cov_rot[t][2, 2] < 0.05 * out.cov_rot_tracks[t][2, 2]
            assert np.all(np.diag(out.cov_rot[t]) <= np.diag(out.cov_rot_tracks[t]) * (1 + 1e-9))
    assert outs["in front"].n_points[1:].max() < 0.85 * outs["none"].n_points[1:].min()


def test_without_depth_readings_the_tracks_motion_is_kept() -> None:
    rng = np.random.default_rng(2)
    T_true = _motion(4)
    z0 = _noisy(_cast([(T_true[0], HALF)]), rng)
    model = surface_model(z0 > 0, z0, CAM)
    A = T_true @ np.linalg.inv(T_true[0])
    empty = np.zeros_like(z0)
    skip = np.zeros(4, bool)
    out = refine_motion_on_depth(
        A, model, lambda t: empty, CAM, _strip_tracks(), np.full(4, 0.002), np.full(4, 60), skip
    )
    assert not out.refined.any()
    np.testing.assert_array_equal(out.A, A)
    np.testing.assert_allclose(out.cov_rot, out.cov_rot_tracks)
    G = rotation_gains(_strip_tracks())
    np.testing.assert_allclose(refined_gains(G, out), np.broadcast_to(G, (4, 3, 3)))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    delta=st.tuples(*[st.floats(-1e-4, 1e-4)] * 6),
)
def test_track_information_is_the_displacements_first_order(
    seed: int, delta: tuple[float, ...]
) -> None:
    """sum |E(delta) x_i - x_i|^2 ~ delta^T L delta for small delta (L = sum J_i^T J_i)."""
    rng = np.random.default_rng(seed)
    X = rng.normal(0.0, 0.05, (30, 3)) + rng.normal(0.0, 1.0, 3)
    c = X.mean(axis=0) + rng.normal(0.0, 0.02, 3)
    d = np.asarray(delta)
    E = increment_pose(d, c)
    disp = X @ E[:3, :3].T + E[:3, 3] - X
    L = track_information(X, c)
    assert np.sum(disp**2) == pytest.approx(d @ L @ d, rel=1e-3, abs=1e-14)


def _bar_flow(frames: int, rng: np.random.Generator) -> tuple[Flow, np.ndarray]:
    """Metric tracks of the strip of :func:`_strip_tracks` with 1.5 mm noise; (flow, truth)."""
    T = _motion(frames)
    body = _strip_tracks(80) - C0
    Xw = np.einsum("nij,pj->npi", T[:, :3, :3], body) + T[:, None, :3, 3]
    Xw[1:] += rng.normal(0.0, 0.0015, Xw[1:].shape)
    pts = CAM.world_to_camera(Xw.reshape(-1, 3)).reshape(frames, -1, 3)
    flow = Flow(
        uv=CAM.project_camera(pts).astype(np.float32),
        points=pts.astype(np.float32),
        visible=np.ones(pts.shape[:2], bool),
        fps=20.0,
        metric=True,
    )
    return flow, T


def test_recovery_with_per_frame_depth_is_closer_and_its_bound_still_covers() -> None:
    """End to end through recover_object_motion: the bar's rotation about its axis."""
    rng = np.random.default_rng(3)
    flow, T_true = _bar_flow(16, rng)
    depth = [_noisy(_cast([(T, HALF)]), rng) for T in T_true]
    mask = _cast([(T_true[0], HALF)]) > 0
    T0 = make_pose(np.eye(3), C0)
    plain = recover_object_motion(flow, mask, depth[0], CAM, T0)
    fused = recover_object_motion(flow, mask, depth[0], CAM, T0, depth_frames=depth.__getitem__)
    e_plain = np.array(
        [abs(_about_z_deg(a, b)) for a, b in zip(plain.T_world_obj, T_true, strict=True)]
    )
    e_fused = np.array(
        [abs(_about_z_deg(a, b)) for a, b in zip(fused.T_world_obj, T_true, strict=True)]
    )
    assert fused.depth_refinement is not None and fused.depth_refinement.refined[1:].all()
    assert plain.depth_refinement is None
    assert np.median(e_fused) < 0.5 * np.median(e_plain)
    assert np.median(e_fused) < 1.0
    dp, df = plain.diagnosis, fused.diagnosis
    assert dp is not None and df is not None and df.depth_refined is not None
    assert df.record()["depth_refined_frames"] == 15 and "depth_refined_frames" not in dp.record()
    assert df.bound_rot_deg.max() < 0.5 * dp.bound_rot_deg.max()
    assert np.all(e_fused <= df.bound_rot_deg + 1e-9)


def _write_depth(folder: Path, n: int) -> None:
    folder.mkdir()
    for t in range(n):
        Image.fromarray(np.full((CAM.height, CAM.width), 700 + t, np.uint16)).save(
            folder / f"{t:06d}.png"
        )


def test_scene_depth_frames_is_read_when_present_and_checked(tmp_path: Path) -> None:
    assert scene_depth_frames(tmp_path, CAM, 3) is None
    _write_depth(tmp_path / "depth_frames", 3)
    frame = scene_depth_frames(tmp_path, CAM, 3)
    assert frame is not None
    assert frame(2)[0, 0] == pytest.approx(0.702, abs=1e-6)
    with pytest.raises(StrepInputError, match=r"3 depth frames, but flow\.npz has 4"):
        scene_depth_frames(tmp_path, CAM, 4)


def test_refined_gains_shrink_only_the_refined_frames() -> None:
    G = rotation_gains(_strip_tracks())
    cov_k = np.stack([0.01 * G] * 3)
    cov_f = cov_k.copy()
    cov_f[1] = 0.01 * np.diag([G[0, 0], G[1, 1], 0.01 * G[2, 2]])
    ref = DepthRefinement(
        A=np.tile(np.eye(4), (3, 1, 1)),
        refined=np.array([False, True, False]),
        n_points=np.zeros(3, np.int64),
        sigma_d_m=np.full(3, np.nan),
        chi2=np.full(3, np.nan),
        cov_rot=cov_f,
        cov_rot_tracks=cov_k,
        n_model=0,
    )
    Gt = refined_gains(G, ref)
    np.testing.assert_allclose(Gt[0], G)
    np.testing.assert_allclose(Gt[2], G)
    assert Gt[1][2, 2] == pytest.approx(0.01 * G[2, 2])
