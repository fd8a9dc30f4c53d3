"""The rotation bound per axis: a thin object's rotation about its own axis is weakly observed.

Flows made here (metric 3D tracks of points on a thin bar, this file's own noise), not
by strep.world or strep.motion.synthetic.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import make_pose
from strep.motion.diagnosis import (
    gain_full,
    gain_tilt,
    motion_warnings,
    phase_rotation_axis,
    rotation_gains,
    weak_axis,
)
from strep.motion.flow import Flow
from strep.motion.recovery import recover_object_motion
from strep.scene import Camera
from strep.skill.models import Phase

CAM = Camera.looking_at([1.0, 0.0, 0.7], [0.45, 0.0, 0.1], width=320, height=240, fx=300.0)


def _bar_flow(seed: int = 0, n: int = 150, frames: int = 40, noise_m: float = 0.0015):
    """(flow, mask, depth, T0, true poses): a 2 x 2 x 20 cm bar turning 20 deg about its axis."""
    rng = np.random.default_rng(seed)
    c0 = np.array([0.45, 0.0, 0.12])
    body = rng.uniform([-0.01, -0.01, -0.1], [0.01, 0.01, 0.1], (n, 3))
    s = np.linspace(0.0, 1.0, frames)
    T = np.stack(
        [
            make_pose(
                Rotation.from_rotvec([0.0, 0.0, np.radians(20.0) * si]).as_matrix(),
                c0 + np.array([0.0, 0.05, 0.03]) * si,
            )
            for si in s
        ]
    )
    Xw = np.einsum("nij,pj->npi", T[:, :3, :3], body) + T[:, None, :3, 3]
    Xw = Xw + rng.normal(0.0, noise_m, Xw.shape)
    Xw[0] = body + c0
    pts = CAM.world_to_camera(Xw.reshape(-1, 3)).reshape(frames, n, 3)
    uv = CAM.project_camera(pts)
    mask = np.zeros((CAM.height, CAM.width), bool)
    u0 = np.rint(uv[0]).astype(int)
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            mask[np.clip(u0[:, 1] + dv, 0, 239), np.clip(u0[:, 0] + du, 0, 319)] = True
    depth = np.zeros((CAM.height, CAM.width))
    depth[u0[:, 1], u0[:, 0]] = pts[0, :, 2]
    flow = Flow(
        uv=uv.astype(np.float32),
        points=pts.astype(np.float32),
        visible=np.ones((frames, n), bool),
        fps=20.0,
        metric=True,
    )
    T0 = make_pose(np.eye(3), c0)
    return flow, mask, depth, T0, T


def _errors(T_rec: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rotation error about the bar's axis, tilt error of its axis) per frame [deg]."""
    E = np.einsum("nji,njk->nik", T_true[:, :3, :3], T_rec[:, :3, :3])
    rv = Rotation.from_matrix(E).as_rotvec()
    tilt = np.arccos(np.clip(np.einsum("ni,ni->n", T_rec[:, :3, 2], T_true[:, :3, 2]), -1, 1))
    return np.degrees(np.linalg.norm(rv, axis=1)), np.degrees(tilt)


def test_a_thin_bar_is_weak_about_its_axis_and_the_bounds_cover_the_error() -> None:
    flow, mask, depth, T0, T_true = _bar_flow()
    rec = recover_object_motion(flow, mask, depth, CAM, T0)
    d = rec.diagnosis
    assert d is not None and d.rot_gains is not None
    axis, g_weak, g_strong = weak_axis(d.rot_gains)
    assert abs(axis[2]) > 0.99 and g_weak > 3.0 * g_strong
    rot, tilt = _errors(rec.T_world_obj, T_true)
    assert np.all(rot <= d.bound_rot_deg + 1e-9)
    assert np.all(tilt <= d.bound_tilt_deg["z"] + 1e-9)
    # the tilt of the long axis is held much tighter than the rotation about it
    assert d.bound_tilt_deg["z"].max() < 0.5 * d.bound_rot_deg.max()
    record = d.record()
    assert any("weakly observed" in c for c in record["causes"])
    tol = 0.5 * (d.bound_tilt_deg["z"].max() + d.bound_rot_deg.max())
    full = motion_warnings(record, tol_pos_m=1.0, tol_rot_deg=tol)
    assert len(full) == 1 and "weakly observed" in full[0]
    assert motion_warnings(record, tol_pos_m=1.0, tol_rot_deg=tol, rot_axis=(0, 0, 1)) == []
    (tilt,) = motion_warnings(record, tol_pos_m=1.0, tol_rot_deg=0.01, rot_axis=(0, 0, -1))
    assert "tilt of the object's z axis" in tilt and "weakly observed" not in tilt
    assert "rigidity residual" in tilt
    # an axis that is not a basis axis falls back to the weakest axis's bound
    assert len(motion_warnings(record, tol_pos_m=1.0, tol_rot_deg=tol, rot_axis=(0.6, 0, 0.8)))


def test_the_error_lives_about_the_axis_the_gains_name() -> None:
    """Independent noise on the bar: the rotation error is mostly about its axis, as G says."""
    for seed in (1, 2, 3):
        flow, mask, depth, T0, T_true = _bar_flow(seed=seed, noise_m=0.003)
        rec = recover_object_motion(flow, mask, depth, CAM, T0)
        d = rec.diagnosis
        assert d is not None and d.rot_gains is not None
        rot, tilt = _errors(rec.T_world_obj, T_true)
        _, g_weak, g_strong = weak_axis(d.rot_gains)
        assert rot.max() > 2.0 * tilt.max()
        assert g_weak / g_strong > 2.0


_rot = st.tuples(*[st.floats(-np.pi, np.pi, allow_nan=False)] * 3)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), rotvec=_rot, scale=st.floats(0.01, 10.0))
def test_gains_turn_with_the_cloud_and_ignore_its_size_and_position(
    seed: int, rotvec: tuple[float, float, float], scale: float
) -> None:
    rng = np.random.default_rng(seed)
    X = rng.normal(0.0, 1.0, (40, 3)) * rng.uniform(0.2, 2.0, 3)
    R = Rotation.from_rotvec(rotvec).as_matrix()
    G = rotation_gains(X)
    G2 = rotation_gains(scale * X @ R.T + rng.normal(0, 5, 3))
    np.testing.assert_allclose(G2, R @ G @ R.T, atol=1e-6 * np.abs(G).max())
    e = rng.normal(size=3)
    assert gain_tilt(G, e) <= gain_full(G) + 1e-9


def test_an_isotropic_cloud_has_unit_gains_and_a_line_saturates() -> None:
    X = np.vstack([np.eye(3), -np.eye(3)])
    np.testing.assert_allclose(rotation_gains(X), np.eye(3), atol=1e-12)
    line = np.outer(np.linspace(-1, 1, 9), [0.0, 0.0, 1.0])
    axis, g, _ = weak_axis(rotation_gains(line))
    assert abs(axis[2]) > 0.999 and g > 100.0


def _phase(mode: str, axis: list[float] | None = None, motion: str = "retain_video") -> Phase:
    orientation: dict = {"mode": mode}
    if axis is not None:
        orientation["axis"] = {"object_axis": axis, "reference": "target"}
    return Phase.model_validate(
        {"name": "p", "frames": [0, 9], "motion": motion, "reference": "target",
         "orientation": orientation}
    )  # fmt: skip


def test_the_phases_name_the_axis_only_when_every_retained_phase_holds_just_it() -> None:
    z = _phase("axis_constrained", [0.0, 0.0, 1.0])
    assert phase_rotation_axis([z, z]) == (0.0, 0.0, 1.0)
    assert phase_rotation_axis([z, _phase("full_tracking")]) is None
    assert phase_rotation_axis([z, _phase("axis_constrained", [1.0, 0.0, 0.0])]) is None
    assert phase_rotation_axis([_phase("free")]) is None
    transition = Phase.model_validate({"name": "a", "frames": [0, 3], "motion": "transition"})
    assert phase_rotation_axis([transition, z]) == (0.0, 0.0, 1.0)
