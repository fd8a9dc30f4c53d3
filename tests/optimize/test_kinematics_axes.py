"""The batched chain's one-axis path (every joint about the same axis, the Panda's z)
gives the same bits as the general per-joint-axis indexing."""

from __future__ import annotations

import numpy as np
import pytest

from strep.optimize.kinematics import _batched_chain, _rotations


def _general(M: np.ndarray, Q: np.ndarray, axes: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The chain with per-joint fancy indexing for every axis layout (the reference)."""
    n, nj = Q.shape
    a = np.array(axes)
    R = _general_rotations(Q, axes)
    oMi = np.empty((n, nj + 1, 4, 4))
    oMi[:, 0] = np.eye(4)
    for j in range(nj):
        oMi[:, j + 1] = (oMi[:, j] @ M[j]) @ R[:, j]
    z = np.moveaxis(oMi[:, np.arange(1, nj + 1), :3, a], 0, 1)
    p = oMi[:, 1:, :3, 3]
    J = np.empty((n, 6, nj))
    J[:, 0] = p[..., 1] * z[..., 2] - p[..., 2] * z[..., 1]
    J[:, 1] = p[..., 2] * z[..., 0] - p[..., 0] * z[..., 2]
    J[:, 2] = p[..., 0] * z[..., 1] - p[..., 1] * z[..., 0]
    J[:, 3:] = z.transpose(0, 2, 1)
    return oMi, J


@pytest.mark.parametrize("axes", [(2,) * 7, (0,) * 7, (1,) * 5, (2, 1, 2, 0, 2, 1, 2)])
@pytest.mark.parametrize("n", [1, 17, 100])
def test_one_axis_chain_equals_the_general_indexing(axes: tuple[int, ...], n: int) -> None:
    rng = np.random.default_rng(len(axes) * 1000 + n + sum(axes))
    nj = len(axes)
    M = np.repeat(np.eye(4)[None], nj, axis=0)
    for j in range(nj):
        M[j, :3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        M[j, :3, 3] = rng.normal(scale=0.2, size=3)
    Q = rng.uniform(-2.9, 2.9, (n, nj))
    oMi, J = _batched_chain(M, Q, axes)
    ref_oMi, ref_J = _general(M, Q, axes)
    assert np.array_equal(oMi, ref_oMi)
    assert np.array_equal(J, ref_J)
    assert np.array_equal(_rotations(np.cos(Q), np.sin(Q), axes), _general_rotations(Q, axes))


def _general_rotations(Q: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """(T, nj, 4, 4) the joint rotations by fancy indexing per joint axis (the reference)."""
    c, s = np.cos(Q), np.sin(Q)
    jj, a = np.arange(len(axes)), np.array(axes)
    i, k = (a + 1) % 3, (a + 2) % 3
    R = np.zeros((Q.shape[0], len(axes), 4, 4))
    R[:, jj, a, a] = 1.0
    R[:, :, 3, 3] = 1.0
    R[:, jj, i, i] = c
    R[:, jj, i, k] = -s
    R[:, jj, k, i] = s
    R[:, jj, k, k] = c
    return R
