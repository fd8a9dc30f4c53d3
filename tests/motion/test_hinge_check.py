"""The grounded hinge against the axis the demonstrated motion turns about
(strep.motion.hinge_check): generalization trial #4's former source had its hinge cue
lifted 8.7 deg off and nothing said so."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.motion.hinge_check import hinge_disagreement, hinge_warning, motion_rotation_axis


def _door(axis: np.ndarray, turn_deg: float, n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """A 38 x 26 cm door turning about ``axis`` through the world origin: (poses, cloud)."""
    rng = np.random.default_rng(0)
    cloud = np.c_[rng.uniform(0.0, 0.38, 500), np.zeros(500), rng.uniform(0.0, 0.26, 500)]
    T0 = np.eye(4)
    T0[:3, 3] = [0.19, 0.0, 0.13]
    poses = []
    for th in np.radians(np.linspace(0.0, turn_deg, n)):
        M = np.eye(4)
        M[:3, :3] = Rotation.from_rotvec(axis * th).as_matrix()
        poses.append(M @ T0)
    return np.array(poses), cloud


@settings(max_examples=25, deadline=None)
@given(
    az=st.floats(0, 2 * np.pi),
    el=st.floats(-1.2, 1.2),
    turn=st.floats(30, 120),
)
def test_the_motion_axis_is_recovered(az: float, el: float, turn: float) -> None:
    axis = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    poses, _ = _door(axis, turn)
    got = motion_rotation_axis(poses)
    assert got is not None
    a, t = got
    assert abs(float(a @ axis)) > np.cos(np.radians(0.01)) and abs(t - turn) < 1e-6


def test_a_tilted_cue_axis_warns_with_the_path_error_it_implies() -> None:
    z = np.array([0.0, 0.0, 1.0])
    poses, cloud = _door(z, 80.0)
    tilted = Rotation.from_euler("x", 8.5, degrees=True).apply(z)
    delta, turn, err = hinge_disagreement(tilted, poses, cloud)  # type: ignore[misc]
    assert abs(delta - 8.5) < 0.01 and abs(turn - 80.0) < 1e-6
    # the far edge (38 cm) replayed about the tilted axis: 2 r sin(40) sin(8.5) ~ 72 mm
    assert 0.06 < err < 0.08
    w = hinge_warning(tilted, poses, cloud, tol_pos_m=0.02, label="door hinge")
    assert w is not None and "8.5 deg off" in w and "~72 mm" in w
    # within the tolerance, or agreeing, or a motion too small to tell: no warning
    small = Rotation.from_euler("x", 1.0, degrees=True).apply(z)
    assert hinge_warning(small, poses, cloud, tol_pos_m=0.02) is None
    assert hinge_warning(z, poses, cloud, tol_pos_m=0.02) is None
    still, _ = _door(z, 5.0)
    assert hinge_disagreement(tilted, still, cloud) is None
