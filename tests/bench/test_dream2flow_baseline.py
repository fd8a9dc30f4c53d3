"""The Dream2Flow-style baseline: analytic Jacobian and behaviour on a simple flow."""

import numpy as np

from strep.bench.baselines.dream2flow import _Problem, plan_dream2flow, subsample_indices
from strep.optimize.robot import Q_READY, load_panda, tcp_pose


def _flow(n_steps: int, n_particles: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    panda = load_panda()
    rng = np.random.default_rng(seed)
    start = tcp_pose(panda, Q_READY)[:3, 3] + rng.normal(0, 0.03, (n_particles, 3))
    shift = np.linspace(0, 1, n_steps)[:, None] * np.array([0.0, 0.15, 0.05])
    particles = start[None] + shift[:, None, :]
    valid = rng.random((n_steps, n_particles)) > 0.2
    return particles, valid


def test_jacobian_matches_finite_differences() -> None:
    panda = load_panda()
    particles, valid = _flow(4, 30)
    problem = _Problem(panda, particles, valid, Q_READY)
    rng = np.random.default_rng(1)
    Q = np.tile(Q_READY, (4, 1)) + rng.normal(0, 0.1, (4, 7))
    _, J = problem.residuals(Q, jacobian=True)
    assert J is not None
    eps = 1e-6
    numeric = np.zeros_like(J)
    for i in range(Q.size):
        d = np.zeros(Q.size)
        d[i] = eps
        rp, _ = problem.residuals(Q + d.reshape(Q.shape), jacobian=False)
        rm, _ = problem.residuals(Q - d.reshape(Q.shape), jacobian=False)
        numeric[:, i] = (rp - rm) / (2 * eps)
    assert np.abs(J - numeric).max() < 1e-6


def test_tracks_a_small_translation_and_keeps_the_start() -> None:
    panda = load_panda()
    particles, valid = _flow(20, 60)
    result = plan_dream2flow(panda, particles, valid, Q_READY)
    assert np.allclose(result.q[0], Q_READY, atol=0.02)
    moved = result.T_world_tcp[-1][:3, 3] - result.T_world_tcp[0][:3, 3]
    assert np.linalg.norm(moved - [0.0, 0.15, 0.05]) < 0.03
    assert (result.q >= panda.q_lower - 1e-3).all() and (result.q <= panda.q_upper + 1e-3).all()


def test_subsampling_keeps_ends() -> None:
    idx = subsample_indices(120, 50)
    assert len(idx) == 50 and idx[0] == 0 and idx[-1] == 119
    assert list(subsample_indices(10, 50)) == list(range(10))


def test_sparse_lm_step_equals_the_dense_solve() -> None:
    from strep.bench.baselines.dream2flow import _lm_step

    panda = load_panda()
    particles, valid = _flow(6, 40)
    problem = _Problem(panda, particles, valid, Q_READY)
    Q = np.tile(Q_READY, (6, 1)) + np.random.default_rng(2).normal(0, 0.05, (6, 7))
    r, J = problem.residuals(Q, jacobian=True)
    assert J is not None
    H, g = J.T @ J, J.T @ r
    dense = np.linalg.solve(H + 10.0 * np.diag(np.diag(H) + 1e-9), -g)
    assert np.allclose(_lm_step(J, g, 10.0), dense, rtol=1e-7, atol=1e-10)
