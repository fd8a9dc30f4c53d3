"""Properties of the SE(3)/SO(3) helpers and batched Kabsch."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.geometry.kabsch import kabsch
from strep.geometry.se3 import (
    R_min,
    average_poses,
    average_rotations,
    exp_poses,
    interpolate_poses,
    interpolate_trajectory,
    invert,
    is_rigid,
    log_poses,
    make_pose,
    perpendicular,
    pose_errors,
    project_to_SO3,
    rotation_about,
    rotation_angle,
    signed_angle,
    transform_points,
)
from strep.geometry.testing import poses, rotations, trajectories, unit_vectors

FAST = settings(max_examples=60, deadline=None)
angles = st.floats(min_value=-3.1, max_value=3.1, allow_nan=False)


@FAST
@given(unit_vectors(), unit_vectors())
def test_R_min_maps_a_to_b_with_the_minimum_angle(a: np.ndarray, b: np.ndarray) -> None:
    R = R_min(a, b)
    assert is_rigid(make_pose(R, np.zeros(3)))
    np.testing.assert_allclose(R @ a, b, atol=1e-9)
    # Any rotation taking a to b turns by at least the angle between them; R_min by exactly it.
    angle = Rotation.from_matrix(R).magnitude()
    np.testing.assert_allclose(angle, np.arccos(np.clip(a @ b, -1, 1)), atol=1e-6)


@FAST
@given(unit_vectors(), unit_vectors(), angles)
def test_R_min_beats_other_rotations_taking_a_to_b(
    a: np.ndarray, b: np.ndarray, phi: float
) -> None:
    # Every rotation mapping a -> b is R(b, phi) R_min(a, b); none has a smaller angle.
    R = R_min(a, b)
    other = rotation_about(b, phi) @ R
    np.testing.assert_allclose(other @ a, b, atol=1e-9)
    assert Rotation.from_matrix(other).magnitude() >= Rotation.from_matrix(R).magnitude() - 1e-9


@FAST
@given(unit_vectors())
def test_R_min_antiparallel_is_a_half_turn_about_a_perpendicular_axis(a: np.ndarray) -> None:
    R = R_min(a, -a)
    np.testing.assert_allclose(R @ a, -a, atol=1e-9)
    np.testing.assert_allclose(Rotation.from_matrix(R).magnitude(), np.pi, atol=1e-9)
    axis = Rotation.from_matrix(R).as_rotvec() / np.pi
    assert abs(axis @ a) < 1e-9
    np.testing.assert_allclose(R_min(a, -a), R, atol=0)  # deterministic
    assert abs(perpendicular(a) @ a) < 1e-12


def test_R_min_special_cases() -> None:
    z = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(R_min(z, z), np.eye(3))
    np.testing.assert_allclose(R_min(2 * z, [0, 0, 3.0]), np.eye(3))  # normalises
    np.testing.assert_allclose(R_min(z, [1.0, 0, 0]) @ z, [1, 0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="non-zero"):
        R_min(np.zeros(3), z)


@FAST
@given(unit_vectors(), unit_vectors(), angles)
def test_signed_angle_inverts_rotation_about(axis: np.ndarray, v: np.ndarray, theta: float) -> None:
    r = v - (v @ axis) * axis
    if np.linalg.norm(r) < 1e-3:
        r = perpendicular(axis)
    np.testing.assert_allclose(
        signed_angle(r, rotation_about(axis, theta) @ r, axis), theta, atol=1e-9
    )


@FAST
@given(poses())
def test_invert_and_compose(T: np.ndarray) -> None:
    np.testing.assert_allclose(T @ invert(T), np.eye(4), atol=1e-12)
    stack = np.stack([T, invert(T)])
    np.testing.assert_allclose(invert(stack)[0], invert(T), atol=1e-12)
    x = np.array([[0.1, -0.2, 0.3], [1.0, 2.0, 3.0]])
    np.testing.assert_allclose(transform_points(invert(T), transform_points(T, x)), x, atol=1e-9)


@FAST
@given(poses(), poses())
def test_interpolation_endpoints_midpoint_and_vectorisation(T0: np.ndarray, T1: np.ndarray) -> None:
    np.testing.assert_allclose(interpolate_poses(T0, T1, 0.0), T0, atol=1e-9)
    np.testing.assert_allclose(interpolate_poses(T0, T1, 1.0), T1, atol=1e-9)
    s = np.linspace(0, 1, 7)
    Ts = interpolate_poses(T0, T1, s)
    assert Ts.shape == (7, 4, 4) and is_rigid(Ts)
    total = rotation_angle(T0[:3, :3], T1[:3, :3])
    half = rotation_angle(T0[:3, :3], interpolate_poses(T0, T1, 0.5)[:3, :3])
    np.testing.assert_allclose(half, total / 2, atol=1e-7)
    np.testing.assert_allclose(Ts[3, :3, 3], (T0[:3, 3] + T1[:3, 3]) / 2, atol=1e-12)


@FAST
@given(trajectories())
def test_interpolate_trajectory_hits_its_knots(T: np.ndarray) -> None:
    t = np.arange(T.shape[0], dtype=float)
    np.testing.assert_allclose(interpolate_trajectory(t, T, t), T, atol=1e-9)
    mid = interpolate_trajectory(t, T, [0.5])
    np.testing.assert_allclose(mid[0], interpolate_poses(T[0], T[1], 0.5), atol=1e-9)


@FAST
@given(rotations(), unit_vectors(), st.floats(min_value=0.0, max_value=1.0))
def test_average_of_symmetric_rotations(R: np.ndarray, axis: np.ndarray, theta: float) -> None:
    Rs = np.stack([R @ rotation_about(axis, theta), R @ rotation_about(axis, -theta)])
    np.testing.assert_allclose(average_rotations(Rs), R, atol=1e-9)
    T = make_pose(Rs, np.array([[0, 0, 0], [1.0, 2.0, 3.0]]))
    np.testing.assert_allclose(average_poses(T)[:3, 3], [0.5, 1.0, 1.5])


@FAST
@given(rotations(), rotations())
def test_rotation_angle_is_a_symmetric_metric(Ra: np.ndarray, Rb: np.ndarray) -> None:
    ab = rotation_angle(Ra, Rb)
    np.testing.assert_allclose(ab, rotation_angle(Rb, Ra), atol=1e-9)
    np.testing.assert_allclose(rotation_angle(Ra, Rb, degrees=True), np.degrees(ab))
    assert 0 <= ab <= np.pi + 1e-12
    np.testing.assert_allclose(rotation_angle(Ra, Ra), 0.0, atol=1e-6)


@FAST
@given(trajectories())
def test_log_exp_roundtrip_and_errors(T: np.ndarray) -> None:
    np.testing.assert_allclose(exp_poses(log_poses(T)), T, atol=1e-9)
    dp, dr = pose_errors(T, T)
    assert dp.max() < 1e-12 and dr.max() < 1e-6


def test_project_to_SO3() -> None:
    R = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    noisy = R + 1e-3 * np.random.default_rng(0).normal(size=(3, 3))
    P = project_to_SO3(noisy)
    assert is_rigid(make_pose(P, np.zeros(3)), atol=1e-9)
    assert rotation_angle(P, R) < 5e-3
    reflection = np.diag([1.0, 1.0, -1.0])
    assert np.linalg.det(project_to_SO3(reflection)) > 0


@FAST
@given(poses(), st.integers(min_value=0, max_value=1000))
def test_kabsch_recovers_a_rigid_transform_and_ignores_zero_weights(
    T: np.ndarray, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(30, 3))
    dst = transform_points(T, src)
    w = np.ones(30)
    dst[:8] += rng.normal(0, 1.0, size=(8, 3))  # outliers, weight 0
    w[:8] = 0
    R, p = kabsch(src, dst, w)
    np.testing.assert_allclose(make_pose(R, p), T, atol=1e-8)
    # batched over a leading dimension
    Rb, _pb = kabsch(np.stack([src, src]), np.stack([dst, dst]), np.stack([w, w]))
    np.testing.assert_allclose(Rb[1], R, atol=1e-12)
    # all-zero weights give the identity
    R0, p0 = kabsch(src, dst, np.zeros(30))
    np.testing.assert_allclose(R0, np.eye(3))
    np.testing.assert_allclose(p0, 0)
