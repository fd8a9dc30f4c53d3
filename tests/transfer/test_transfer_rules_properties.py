"""Properties of the geometry-specific transfer rules (paper III.D)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.errors import StrepInputError
from strep.geometry.se3 import R_min, invert, make_pose, rotation_about, rotation_angle
from strep.geometry.target import Target
from strep.geometry.testing import poses, positions, trajectories, unit_vectors
from strep.skill.geometries import names
from strep.transfer.rules import (
    axis_alignment,
    contact_offset,
    phase_initial,
    transfer_to_target,
)
from strep.vocab import Geometry

FAST = settings(max_examples=60, deadline=None)
yaw = st.floats(min_value=-3.1, max_value=3.1, allow_nan=False)


def _target(kind: Geometry, point: np.ndarray, vec: np.ndarray, pose: np.ndarray) -> Target:
    if kind == "point":
        return Target(kind, point=point)
    if kind in ("point_normal", "plane"):
        return Target(kind, point=point, normal=vec)
    if kind == "axis":
        return Target(kind, point=point, direction=vec)
    return Target(kind, pose=pose)


def _on_plane(T: np.ndarray, p_g: np.ndarray, n: np.ndarray, height: float) -> np.ndarray:
    """Project the positions of T onto the plane n . (p - p_g) = height."""
    T = T.copy()
    d = (T[:, :3, 3] - p_g) @ n
    T[:, :3, 3] += np.outer(height - d, n)
    return T


@FAST
@given(
    st.sampled_from(list(names())),
    trajectories(),
    positions(),
    unit_vectors(),
    poses(),
    st.floats(min_value=0.0, max_value=0.1),
)
def test_deployment_equal_to_source_gives_back_the_source(
    kind: Geometry, T: np.ndarray, p_g: np.ndarray, v: np.ndarray, pose: np.ndarray, h: float
) -> None:
    tgt = _target(kind, p_g, v, pose)
    if kind == "plane":  # a source already in contact: n . (p - p_g) = h
        T = _on_plane(T, p_g, v, h)
    out = transfer_to_target(
        kind, T, tgt, tgt, p0_src=T[0, :3, 3], p0_dep=T[0, :3, 3], contact_offset_m=h
    )
    np.testing.assert_allclose(out, T, atol=1e-9)
    np.testing.assert_allclose(phase_initial(T, T[0]), T, atol=1e-9)


@FAST
@given(trajectories(), poses(), poses(), poses(), yaw)
def test_full_6D_pose_moves_with_a_rigid_motion_of_the_deployment_scene(
    T: np.ndarray, Tg_s: np.ndarray, Tg_d: np.ndarray, M_xy: np.ndarray, angle: float
) -> None:
    # M: a rotation about the world z axis plus any translation.
    M = make_pose(rotation_about([0, 0, 1.0], angle), M_xy[:3, 3])
    src = Target("full_6D_pose", pose=Tg_s)
    base = transfer_to_target("full_6D_pose", T, src, Target("full_6D_pose", pose=Tg_d))
    moved = transfer_to_target("full_6D_pose", T, src, Target("full_6D_pose", pose=M @ Tg_d))
    np.testing.assert_allclose(moved, M @ base, atol=1e-9)
    # and the target-relative transform is the source's
    np.testing.assert_allclose(invert(Tg_d) @ base, invert(Tg_s) @ T, atol=1e-9)


@FAST
@given(
    trajectories(),
    positions(),
    positions(),
    unit_vectors(),
    unit_vectors(),
    st.floats(min_value=0.0, max_value=0.1),
    st.floats(min_value=0.0, max_value=0.005),
)
def test_plane_rule_keeps_contact_on_the_deployment_plane(
    T: np.ndarray,
    p_s: np.ndarray,
    p_d: np.ndarray,
    n_s: np.ndarray,
    n_d: np.ndarray,
    h: float,
    press: float,
) -> None:
    src = Target("plane", point=p_s, normal=n_s)
    dep = Target("plane", point=p_d, normal=n_d)
    out = transfer_to_target("plane", T, src, dep, contact_offset_m=h, press_depth_m=press)
    height = (out[:, :3, 3] - p_d) @ n_d
    # No displacement along n^d beyond the contact offset: the normal variation is removed.
    np.testing.assert_allclose(height, h - press, atol=1e-9)
    # The in-plane motion is the source's in-plane motion, rotated by R_min(n^s, n^d).
    P = np.eye(3) - np.outer(n_s, n_s)
    R = R_min(n_s, n_d)
    inplane = (T[:, :3, 3] - p_s) @ P.T @ R.T
    np.testing.assert_allclose(out[:, :3, 3] - p_d - np.outer(height, n_d), inplane, atol=1e-9)
    np.testing.assert_allclose(out[:, :3, :3], R @ T[:, :3, :3], atol=1e-9)


@FAST
@given(trajectories(), positions(), positions(), unit_vectors(), unit_vectors(), poses())
def test_axis_rule_keeps_the_distance_to_the_axis_and_aligns_the_radial_direction(
    T: np.ndarray,
    o_s: np.ndarray,
    o_d: np.ndarray,
    a_s: np.ndarray,
    a_d: np.ndarray,
    T0d: np.ndarray,
) -> None:
    src = Target("axis", point=o_s, direction=a_s)
    dep = Target("axis", point=o_d, direction=a_d)
    p0d = T0d[:3, 3]
    out = transfer_to_target("axis", T, src, dep, p0_src=T[0, :3, 3], p0_dep=p0d)

    def dist(p: np.ndarray, o: np.ndarray, a: np.ndarray) -> np.ndarray:
        r = p - o
        return np.linalg.norm(r - np.outer(r @ a, a), axis=1)

    np.testing.assert_allclose(
        dist(out[:, :3, 3], o_d, a_d), dist(T[:, :3, 3], o_s, a_s), atol=1e-9
    )
    # R_axis maps a^s to a^d and turns the source's initial radial vector towards p_0^d's.
    R, _ = axis_alignment(a_s, a_d, o_s, o_d, T[0, :3, 3], p0d)
    np.testing.assert_allclose(R @ a_s, a_d, atol=1e-9)
    Pd = np.eye(3) - np.outer(a_d, a_d)
    r_s, r_d = Pd @ R @ (T[0, :3, 3] - o_s), Pd @ (p0d - o_d)
    if np.linalg.norm(r_s) > 1e-6 and np.linalg.norm(r_d) > 1e-6:
        cos = r_s @ r_d / np.linalg.norm(r_s) / np.linalg.norm(r_d)
        np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_axis_rule_rotates_about_the_hinge_by_the_initial_angular_offset() -> None:
    # Door hinge along z at the origin; source object at +x, deployment object at +y.
    z = np.array([0.0, 0, 1])
    src = Target("axis", point=np.zeros(3), direction=z)
    dep = Target("axis", point=np.zeros(3), direction=z)
    T = make_pose(np.eye(3), [[0.5, 0, 0.1], [0.45, 0.2, 0.1]])
    out = transfer_to_target("axis", T, src, dep, p0_src=[0.5, 0, 0.1], p0_dep=[0, 0.5, 0.3])
    # p0 rotated 90 deg, at the deployment object's own height along the hinge (a part on
    # a hinge cannot move along it; the origin's place on the line carries no information)
    np.testing.assert_allclose(out[0, :3, 3], [0, 0.5, 0.3], atol=1e-12)
    np.testing.assert_allclose(out[1, :3, 3], [-0.2, 0.45, 0.3], atol=1e-12)
    assert rotation_angle(out[0, :3, :3], rotation_about(z, np.pi / 2)) < 1e-9


@FAST
@given(trajectories(), unit_vectors(), unit_vectors(), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
def test_an_axis_origin_moved_along_its_line_changes_nothing(
    T: np.ndarray, a_s: np.ndarray, a_d: np.ndarray, shift_s: float, shift_d: float
) -> None:
    """A noisy origin pixel lifts to another point on the same line: the transferred motion
    is the same, and it starts at the deployment object's own place along the axis."""
    o_s, o_d = np.array([0.3, -0.1, 0.0]), np.array([0.4, 0.2, 0.05])
    p0s, p0d = T[0, :3, 3], np.array([0.6, 0.1, 0.2])
    kw = {"p0_src": p0s, "p0_dep": p0d}
    base = transfer_to_target(
        "axis",
        T,
        Target("axis", point=o_s, direction=a_s),
        Target("axis", point=o_d, direction=a_d),
        **kw,
    )
    moved = transfer_to_target(
        "axis",
        T,
        Target("axis", point=o_s + shift_s * a_s, direction=a_s),
        Target("axis", point=o_d + shift_d * a_d, direction=a_d),
        **kw,
    )
    np.testing.assert_allclose(moved, base, atol=1e-9)
    assert abs(float(a_d @ (base[0, :3, 3] - p0d))) < 1e-9


@FAST
@given(trajectories(), positions(), positions(), unit_vectors(), unit_vectors())
def test_point_normal_aligns_normals_without_twist_and_point_only_translates(
    T: np.ndarray, p_s: np.ndarray, p_d: np.ndarray, n_s: np.ndarray, n_d: np.ndarray
) -> None:
    out = transfer_to_target(
        "point_normal",
        T,
        Target("point_normal", point=p_s, normal=n_s),
        Target("point_normal", point=p_d, normal=n_d),
    )
    R = R_min(n_s, n_d)
    np.testing.assert_allclose(out[:, :3, :3], R @ T[:, :3, :3], atol=1e-9)
    np.testing.assert_allclose(out[:, :3, 3] - p_d, (T[:, :3, 3] - p_s) @ R.T, atol=1e-9)
    pt = transfer_to_target("point", T, Target("point", point=p_s), Target("point", point=p_d))
    np.testing.assert_allclose(pt[:, :3, :3], T[:, :3, :3], atol=1e-12)
    np.testing.assert_allclose(pt[:, :3, 3], T[:, :3, 3] + (p_d - p_s), atol=1e-12)


@FAST
@given(trajectories(), poses())
def test_phase_initial_preserves_the_relative_motion(T: np.ndarray, entry: np.ndarray) -> None:
    out = phase_initial(T, entry)
    np.testing.assert_allclose(out[0], entry, atol=1e-12)
    np.testing.assert_allclose(invert(out[0]) @ out, invert(T[0]) @ T, atol=1e-9)


def test_contact_offset_of_a_box() -> None:
    box = np.array([[x, y, z] for x in (-0.04, 0.04) for y in (-0.03, 0.03) for z in (-0.06, 0.06)])
    z = np.array([0.0, 0, 1])
    np.testing.assert_allclose(contact_offset(box, np.eye(3), z), 0.06)
    tilted = rotation_about([1.0, 0, 0], np.pi / 2)  # y now points up: half-height 0.03
    np.testing.assert_allclose(contact_offset(box, np.stack([np.eye(3), tilted]), z), [0.06, 0.03])


def test_wrong_target_kind_is_a_clear_error() -> None:
    T = np.tile(np.eye(4), (3, 1, 1))
    tgt = Target("point", point=np.zeros(3))
    with pytest.raises(StrepInputError, match="kind point"):
        transfer_to_target("plane", T, tgt, tgt)
    ax = Target("axis", point=np.zeros(3), direction=np.array([0, 0, 1.0]))
    with pytest.raises(StrepInputError, match="initial object positions"):
        transfer_to_target("axis", T, ax, ax)
    with pytest.raises(StrepInputError, match=r"\(M, 4, 4\)"):
        transfer_to_target("point", np.eye(4), tgt, tgt)
