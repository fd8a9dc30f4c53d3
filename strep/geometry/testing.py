"""Hypothesis strategies for unit vectors, rotations, poses and pose trajectories.

Test support only (imported by ``tests/geometry`` and ``tests/transfer``); needs the
``dev`` extra (hypothesis). Nothing in the pipeline imports it.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import make_pose

finite = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, allow_infinity=False)


@st.composite
def unit_vectors(draw: st.DrawFn) -> np.ndarray:
    v = np.array([draw(finite), draw(finite), draw(finite)])
    if np.linalg.norm(v) < 1e-2:
        v = np.array([0.0, 0.0, 1.0])
    return v / np.linalg.norm(v)


@st.composite
def rotations(draw: st.DrawFn) -> np.ndarray:
    q = np.array([draw(finite) for _ in range(4)])
    if np.linalg.norm(q) < 1e-2:
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return Rotation.from_quat(q).as_matrix()


@st.composite
def positions(draw: st.DrawFn, scale: float = 1.0) -> np.ndarray:
    return scale * np.array([draw(finite), draw(finite), draw(finite)])


@st.composite
def poses(draw: st.DrawFn) -> np.ndarray:
    return make_pose(draw(rotations()), draw(positions()))


@st.composite
def trajectories(draw: st.DrawFn, n: int = 12) -> np.ndarray:
    """A smooth-ish random pose trajectory (n, 4, 4): a start pose and random increments."""
    T0 = draw(poses())
    seed = draw(st.integers(min_value=0, max_value=2**31 - 1))
    rng = np.random.default_rng(seed)
    rv = np.cumsum(rng.normal(0, 0.1, size=(n, 3)), axis=0)
    dp = np.cumsum(rng.normal(0, 0.02, size=(n, 3)), axis=0)
    rv[0] = 0
    dp[0] = 0
    return T0 @ make_pose(Rotation.from_rotvec(rv).as_matrix(), dp)
