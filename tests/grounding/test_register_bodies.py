"""Registration matches that move as two rigid bodies (a mask spilling onto a neighbour)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strep.grounding.register import ransac_rigid, split_two_bodies


def _pose(yaw_deg: float, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = t
    return T


def _apply(T: np.ndarray, P: np.ndarray) -> np.ndarray:
    return P @ T[:3, :3].T + T[:3, 3]


def _angle_deg(T: np.ndarray, T_true: np.ndarray) -> float:
    E = T[:3, :3] @ T_true[:3, :3].T
    return float(np.degrees(Rotation.from_matrix(E).magnitude()))


def _drawer_and_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Matched source points (world, m) of a drawer front (90) and of the cabinet frame
    above it (55), the deployment points under the drawer's motion and under the
    cabinet's (the drawer pulled 13 mm further along its slide, world -y), 1 mm noise."""
    u = rng.uniform
    drawer = np.column_stack([u(0.52, 0.72, 90), 0.19 + u(-0.01, 0.01, 90), u(0.1, 0.15, 90)])
    frame = np.column_stack([u(0.65, 0.75, 55), 0.26 + u(-0.01, 0.01, 55), u(0.17, 0.2, 55)])
    T_drawer = _pose(-4.1, (0.02, -0.03, 0.0))
    T_frame = T_drawer.copy()
    T_frame[:3, 3] += (0.002, 0.013, 0.0)
    P = np.vstack([drawer, frame])
    Q = np.vstack([_apply(T_drawer, drawer), _apply(T_frame, frame)])
    return P, Q + rng.normal(0.0, 0.001, Q.shape), T_drawer


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_bodies_keep_the_larger_one(seed: int) -> None:
    P, Q, T_drawer = _drawer_and_frame(np.random.default_rng(seed))
    T, inl = ransac_rigid(P, Q, threshold=0.01)
    assert inl.sum() > 120  # the loose fit takes both bodies ...
    T2, inl2 = split_two_bodies(P, Q, T, inl)
    assert inl2[:90].sum() >= 80 and inl2[90:].sum() <= 3  # ... the split keeps the drawer
    # the thin drawer front leaves its tilt about its long side to ~1 deg at 1 mm noise
    assert _angle_deg(T2, T_drawer) < 1.5
    assert _angle_deg(T2, T_drawer) < 0.5 * _angle_deg(T, T_drawer)
    c = P[:90].mean(axis=0)
    assert np.linalg.norm(_apply(T2, c[None]) - _apply(T_drawer, c[None])) < 0.0015


@pytest.mark.parametrize("noise", [0.001, 0.0025])
def test_one_body_is_left_alone(noise: float) -> None:
    rng = np.random.default_rng(5)
    P = np.column_stack(
        [rng.uniform(0.4, 0.6, 150), rng.uniform(0.1, 0.2, 150), rng.uniform(0.05, 0.12, 150)]
    )
    T_true = _pose(20.0, (0.05, 0.01, 0.0))
    Q = _apply(T_true, P) + rng.normal(0.0, noise, P.shape)
    T, inl = ransac_rigid(P, Q, threshold=0.01)
    T2, inl2 = split_two_bodies(P, Q, T, inl)
    assert T2 is T and inl2 is inl
