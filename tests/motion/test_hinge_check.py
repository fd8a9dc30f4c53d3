"""The grounded hinge against the axis the demonstrated motion turns about
(strep.motion.hinge_check): generalization trial #4's former source had its hinge cue
lifted 8.7 deg off and nothing said so."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.motion.hinge_check import (
    check_deployment_axis,
    check_hinge,
    hinge_disagreement,
    hinge_warning,
    motion_rotation_axis,
)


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


@settings(max_examples=20, deadline=None)
@given(tilt=st.floats(4.0, 20.0), about=st.floats(0, 2 * np.pi), flip=st.booleans())
def test_a_tilted_source_cue_takes_the_motions_axis_with_its_own_sign(
    tilt: float, about: float, flip: bool
) -> None:
    z = np.array([0.0, 0.0, 1.0])
    poses, cloud = _door(z, 80.0)
    lean = np.array([np.cos(about), np.sin(about), 0.0])
    cue = Rotation.from_rotvec(lean * np.radians(tilt)).apply(z) * (-1.0 if flip else 1.0)
    got = check_hinge(cue, poses, cloud, tol_pos_m=0.02, label="door hinge")
    assert got.corrected and got.warning is not None and "motion's axis" in got.warning
    assert float(got.direction @ z) == pytest.approx(-1.0 if flip else 1.0, abs=1e-9)


def test_an_agreeing_source_cue_is_kept_bit_for_bit() -> None:
    z = np.array([0.0, 0.0, 1.0])
    poses, cloud = _door(z, 80.0)
    small = Rotation.from_euler("y", 1.0, degrees=True).apply(z)
    got = check_hinge(small, poses, cloud, tol_pos_m=0.02)
    assert not got.corrected and got.warning is None
    assert np.array_equal(got.direction, small / np.linalg.norm(small))


def test_a_deployment_cue_off_the_registered_axis_takes_the_registered_one() -> None:
    z = np.array([0.0, 0.0, 1.0])
    poses, cloud = _door(z, 80.0)
    registered = Rotation.from_euler("z", 30.0, degrees=True).apply(
        Rotation.from_euler("x", 0.5, degrees=True).apply(z)
    )
    cue = Rotation.from_euler("x", 6.0, degrees=True).apply(z)
    got = check_deployment_axis(cue, -registered, poses, cloud, tol_pos_m=0.02, label="hinge")
    assert got.corrected and got.warning is not None and "registered direction" in got.warning
    # the registered direction, signed like the cue (first -> last along pixel)
    assert np.allclose(got.direction, registered / np.linalg.norm(registered))
    near = Rotation.from_euler("x", 1.0, degrees=True).apply(registered)
    kept = check_deployment_axis(near, registered, poses, cloud, tol_pos_m=0.02)
    assert not kept.corrected and kept.warning is None and np.allclose(kept.direction, near)
    still, _ = _door(z, 5.0)  # a turn too small to weigh the two: the cue is kept
    assert not check_deployment_axis(cue, registered, still, cloud, tol_pos_m=0.02).corrected
