"""Dream2Flow-style planner: joints optimised to track 3D flow particles directly.

A re-implementation of the behaviour of Dream2Flow's public trajectory optimizer (not the
original code). The object is assumed rigidly attached to the end effector from the
start; there is no grasp generation or selection, no collision term and no orientation
term beyond what the particles imply. Costs, solved by Levenberg-Marquardt (100
iterations, initial damping lambda = 10, initial guess = the initial joints repeated):

- start joints equal the given ones, weight 100;
- particle tracking, weight 50 * (T N / number of valid pairs), as ONE scalar residual for
  the whole trajectory: the mean over time of the mean valid particle distance;
- smoothness between consecutive configurations, weight 10;
- joint limits, weight 100 (hinge residuals).

Frames: particles and poses in the world frame (metres); the end effector is the Panda
TCP ``panda_hand_tcp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.optimize.robot import PandaModel

W_START = 100.0
W_TRACK = 50.0
W_SMOOTH = 10.0
W_LIMITS = 100.0


@dataclass(frozen=True)
class Dream2FlowResult:
    """Joint trajectory q (T, 7) at the subsampled flow times, TCP poses (T, 4, 4)."""

    q: np.ndarray
    T_world_tcp: np.ndarray
    sample_index: np.ndarray
    iterations: int
    final_cost: float
    mean_particle_error_m: float


def subsample_indices(n_frames: int, max_steps: int) -> np.ndarray:
    """At most ``max_steps`` evenly spread frame indices, first and last included."""
    if n_frames <= max_steps:
        return np.arange(n_frames)
    return np.unique(np.round(np.linspace(0, n_frames - 1, max_steps)).astype(int))


class _Problem:
    def __init__(
        self,
        panda: PandaModel,
        particles: np.ndarray,
        valid: np.ndarray,
        q_init: np.ndarray,
    ) -> None:
        import pinocchio as pin

        self.pin = pin
        self.panda = panda
        self.data = panda.new_data()
        self.particles = particles
        self.valid = valid
        self.q_init = q_init
        T, N = valid.shape
        self.T = T
        n_valid = max(int(valid.sum()), 1)
        self.w_track = W_TRACK * (T * N / n_valid)
        T0 = self._fk(q_init)
        # particles at t = 0 expressed in the end-effector frame
        self.local = (particles[0] - T0[:3, 3]) @ T0[:3, :3]

    def _fk(self, q: np.ndarray) -> np.ndarray:
        self.pin.framesForwardKinematics(self.panda.model, self.data, q)
        return np.array(self.data.oMf[self.panda.tcp_frame_id].homogeneous)

    def residuals(self, Q: np.ndarray, *, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        pin, panda, T = self.pin, self.panda, self.T
        nq = 7
        lo, hi = panda.q_lower, panda.q_upper
        n_res = nq + 1 + nq * (T - 1) + 2 * nq * T
        r = np.zeros(n_res)
        J = np.zeros((n_res, nq * T)) if jacobian else None
        row = 0
        # start joints
        r[row : row + nq] = W_START * (Q[0] - self.q_init)
        if J is not None:
            J[row : row + nq, 0:nq] = W_START * np.eye(nq)
        row += nq
        # particle tracking: one scalar residual
        track = 0.0
        steps_with_data = 0
        grad = np.zeros((T, nq))
        for t in range(T):
            mask = self.valid[t]
            if not mask.any():
                continue
            steps_with_data += 1
            pin.computeJointJacobians(panda.model, self.data, Q[t])
            pin.updateFramePlacements(panda.model, self.data)
            M = self.data.oMf[panda.tcp_frame_id]
            R, p = np.array(M.rotation), np.array(M.translation)
            pred = self.local[mask] @ R.T + p
            diff = pred - self.particles[t, mask]
            dist = np.linalg.norm(diff, axis=1)
            n = int(mask.sum())
            track += float(dist.mean())
            if J is not None:
                g = diff / np.maximum(dist, 1e-9)[:, None] / n  # d mean_dist / d pred
                Jf = pin.getFrameJacobian(
                    panda.model, self.data, panda.tcp_frame_id, pin.LOCAL_WORLD_ALIGNED
                )
                lever = pred - p
                grad[t] = g.sum(0) @ Jf[:3] + np.cross(lever, g).sum(0) @ Jf[3:]
        norm = max(steps_with_data, 1)
        r[row] = self.w_track * track / norm
        if J is not None:
            J[row] = self.w_track * grad.reshape(-1) / norm
        row += 1
        # smoothness
        for t in range(T - 1):
            r[row : row + nq] = W_SMOOTH * (Q[t + 1] - Q[t])
            if J is not None:
                J[row : row + nq, nq * (t + 1) : nq * (t + 2)] = W_SMOOTH * np.eye(nq)
                J[row : row + nq, nq * t : nq * (t + 1)] = -W_SMOOTH * np.eye(nq)
            row += nq
        # joint limits (hinges)
        over = Q - hi
        under = lo - Q
        r[row : row + nq * T] = W_LIMITS * np.maximum(over, 0).reshape(-1)
        if J is not None:
            J[row : row + nq * T, :] = W_LIMITS * np.diag((over > 0).reshape(-1).astype(float))
        row += nq * T
        r[row : row + nq * T] = W_LIMITS * np.maximum(under, 0).reshape(-1)
        if J is not None:
            J[row : row + nq * T, :] = -W_LIMITS * np.diag((under > 0).reshape(-1).astype(float))
        return r, J


def _lm_step(J: np.ndarray, g: np.ndarray, lam: float) -> np.ndarray:
    """Solve (J^T J + lam diag(J^T J)) dx = -g exactly and fast.

    J^T J is banded (start, smoothness, limits) plus the rank-one outer product of the
    single dense tracking row w = J[7]; Sherman-Morrison on a sparse LU of the banded
    part avoids a dense solve: (A + w w^T)^-1 b = A^-1 b - A^-1 w (w^T A^-1 b) / (1 + w^T A^-1 w).
    """
    from scipy.sparse import csc_matrix, diags
    from scipy.sparse.linalg import splu

    w = J[7]
    rest = csc_matrix(np.delete(J, 7, axis=0))
    B = (rest.T @ rest).tocsc()
    d = np.asarray(B.diagonal()) + w * w
    A = (B + diags(lam * (d + 1e-9))).tocsc()
    lu = splu(A)
    Ab = lu.solve(-g)
    Aw = lu.solve(w)
    return Ab - Aw * (w @ Ab) / (1.0 + w @ Aw)


def plan_dream2flow(
    panda: PandaModel,
    particles_world: np.ndarray,
    valid: np.ndarray,
    q_init: np.ndarray,
    *,
    max_steps: int = 50,
    iterations: int = 100,
    initial_lambda: float = 10.0,
) -> Dream2FlowResult:
    """Optimise joints to track particles ``(T, N, 3)`` with validity ``(T, N)``.

    ``q_init`` (7,) is the given grasping joint configuration at which the object is held.
    """
    particles_world = np.asarray(particles_world, dtype=float)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(particles_world).all(-1)
    idx = subsample_indices(particles_world.shape[0], max_steps)
    particles = np.where(valid[idx][..., None], particles_world[idx], 0.0)
    problem = _Problem(panda, particles, valid[idx], np.asarray(q_init, dtype=float))
    T = len(idx)
    Q = np.tile(q_init, (T, 1)).astype(float)
    lam = initial_lambda
    r, J = problem.residuals(Q, jacobian=True)
    cost = 0.5 * float(r @ r)
    done = 0
    for done in range(1, iterations + 1):  # noqa: B007 - the count is reported
        assert J is not None
        g = J.T @ r
        step = _lm_step(J, g, lam)
        Q_new = Q + step.reshape(T, 7)
        r_new, J_new = problem.residuals(Q_new, jacobian=True)
        cost_new = 0.5 * float(r_new @ r_new)
        if cost_new < cost:
            Q, r, J, cost = Q_new, r_new, J_new, cost_new
            lam = max(lam / 3.0, 1e-7)
        else:
            lam = min(lam * 4.0, 1e9)
        if float(np.abs(g).max()) < 1e-10:
            break
    poses = np.stack([problem._fk(q) for q in Q])
    track_residual = r[7] / problem.w_track
    return Dream2FlowResult(
        q=Q,
        T_world_tcp=poses,
        sample_index=idx,
        iterations=done,
        final_cost=cost,
        mean_particle_error_m=float(track_residual),
    )
