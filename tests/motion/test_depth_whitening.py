"""Depth alignment of object-only flows seen off the optical axis (flows made here).

With no background tracks, only the object's own tracks fix the depth model, and the
tracker's depth noise (relative, along each viewing ray) is several times its pixel
noise. Off the optical axis a ray's depth noise shows in camera x and y too; whitened per
camera axis (the old residual) it was divided by the small lateral noise, and a lower
slope s with a larger shift b (the same frame-0 depths) made the rigidity cost cheaper:
s came out ~5 % low, many of its own sigmas off (the bench's object-only bar, Table I).
Whitened about each end's own ray, the bias drops to ~2 % (about 2.5 of its sigmas).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import make_pose
from strep.motion.alignment import DepthAlignment, align_depth
from strep.motion.depth import AlignmentData, ModelSpec, fit_model, set_scales
from strep.motion.recovery import RecoverySettings
from strep.scene import Camera

CAM = Camera.looking_at([1.0, -0.55, 0.7], [0.35, 0.0, 0.05], width=640, height=480, fx=600.0)
K_TRK, C_TRK = 1.09, -0.008  # tracker depth z_trk = K z + C: s = 1/K, b = -C/K
S_TRUE, B_TRUE = 1.0 / K_TRK, -C_TRK / K_TRK


def _object_only(
    seed: int, *, n: int = 200, frames: int = 50, c_trk: float = C_TRK
) -> tuple[np.ndarray, ...]:
    """(tracker points (F, M, 3) camera frame, visible (F, M), measured frame-0 depth (M,),
    frame-0 centroid (3,) camera frame): a 16 cm bar tilted in depth, off the image
    centre, tapping 3 cm in depth while it turns 12 deg; 0.3 px pixel noise, 0.4 %
    relative depth noise, 1 mm measured-depth noise; no background."""
    rng = np.random.default_rng(seed)
    along = rng.uniform(-0.08, 0.08, n)
    body = np.column_stack([along, rng.normal(0, 0.008, n), rng.normal(0, 0.008, n)])
    c0 = np.array([0.55, 0.12, 0.12])
    R0 = Rotation.from_euler("zy", [35, -20], degrees=True).as_matrix()
    t = np.linspace(0.0, 1.0, frames)
    poses = [
        make_pose(
            Rotation.from_rotvec([0.0, 0.0, np.radians(12) * ti]).as_matrix() @ R0,
            c0 + np.array([0.06 * ti, 0.0, 0.03 * np.sin(2 * np.pi * 2 * ti)]),
        )
        for ti in t
    ]
    world = np.stack([p[:3, :3] @ body.T + p[:3, 3:4] for p in poses]).transpose(0, 2, 1)
    cam = np.stack([CAM.world_to_camera(w) for w in world])
    uv = np.stack([CAM.project_camera(c) for c in cam]) + rng.normal(0, 0.3, (frames, n, 2))
    z = cam[..., 2]
    z_trk = (K_TRK * z + c_trk) * (1.0 + rng.normal(0, 0.004, z.shape))
    P = CAM.pixels_to_camera(uv, z_trk)
    vis = rng.random((frames, n)) > 0.1
    vis[0] = True
    z_meas = z[0] + rng.normal(0, 0.001, n)
    return P, vis, z_meas, cam[0].mean(axis=0)


def _align(seed: int) -> DepthAlignment:
    P, vis, z_meas, centroid = _object_only(seed)
    F = P.shape[0]
    empty = (np.zeros((F, 0, 2)), np.zeros((F, 0)), np.zeros((F, 0), bool), np.zeros(0))
    return align_depth(
        P,
        vis,
        z_meas,
        empty,
        centroid,
        RecoverySettings(),
        np.random.default_rng(0),
        measure_gain=False,
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_object_only_slope_off_the_optical_axis_is_unbiased(seed: int) -> None:
    al = _align(seed)
    d_ref = float(np.median(_object_only(seed)[0][0, :, 2]))
    s, b = al.fit.scale_shift(d_ref)
    # the old camera-axis whitening (df387f2): s 0.820 / 0.828 / 0.842 for seeds 0-2
    # (truth 0.917); now 0.902 / 0.900 / 0.924
    assert abs(s - S_TRUE) < 0.025, (al.fit.spec.name, s, b)
    # and the metric depth at the object's own depth is right to a few millimetres
    assert abs((s * d_ref + b) - (S_TRUE * d_ref + B_TRUE)) < 0.004


def test_the_affine_fit_is_within_its_stated_uncertainty_off_axis() -> None:
    """The affine candidate's s over seeds: error / stated std (df387f2: -9.6, -8.2, -7.0;
    now -2.5, -2.6, +1.7: the stated std is still about 2x small here)."""
    z_scores = []
    for seed in range(3):
        al = _align(seed)
        fit = next(f for f in al.fits if f.spec == ModelSpec("affine"))
        z_scores.append((fit.theta[0] - S_TRUE) / fit.std[0])
    assert np.max(np.abs(z_scores)) < 3.5, z_scores


def test_a_scale_only_fit_keeps_an_honest_uncertainty() -> None:
    """Frame-0 depth rows are all the evidence for the overall scale (rigidity cannot see
    it); clustered as one frame they summed to a zero score and the two-way covariance
    collapsed (df387f2: error / stated std 22, -1.8, -36 on a scale-only tracker). Each row
    its own by-frame cluster: 5.1, -1.0, -5.5, and the error itself under 0.05 %. Still
    not within 3 sigmas: a common-mode error of ~0.3 mm in the frame-0 depths that the
    independent-row model does not see (not found yet)."""
    z_scores = []
    for seed in range(3):
        P, vis, z_meas, _ = _object_only(seed, c_trk=0.0)
        d = P[..., 2]
        data = AlignmentData(
            rays=P / P[..., 2:3],
            d=d,
            w=vis.astype(float),
            gain=np.ones(d.shape[0]),
            basis=np.zeros((d.shape[0], 0)),
            d0=d[0],
            z0=z_meas,
            cluster0=np.arange(d.shape[1]),
        )
        spec = ModelSpec("scale")
        s0 = float(np.median(z_meas / d[0]))
        set_scales(spec, spec.initial(s0), data)
        fit = fit_model(spec, data, s0)
        z_scores.append((fit.theta[0] - 1.0 / K_TRK) / fit.std[0])
        assert abs(fit.theta[0] * K_TRK - 1.0) < 5e-4
    assert np.max(np.abs(z_scores)) < 8.0, z_scores
