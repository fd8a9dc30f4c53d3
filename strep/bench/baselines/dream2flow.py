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

Two *variants* (not the baseline; the bench's ablations ``d2f-per-particle`` and
``d2f-orientation``) change one thing each, so a row can confirm or refute a cause:

- ``residual="per_particle"``: the tracking term as one 3-vector residual per valid
  particle and step, weighted so that its squared sum is w^2 * mean_t mean_i d_ti^2 (the
  scalar residual's square is w^2 * (mean_t mean_i d_ti)^2);
- ``orientation=True``: an orientation term, per step the rotation vector
  log(R_tcp(q_t) R*_t^T) weighted ``W_ORIENT / sqrt(T)``, with R*_t = R_t R_tcp(0) and
  R_t the Kabsch rotation of the step's valid particles from their frame-0 positions;
- ``w_smooth=1``: the smoothness weight a tenth of the baseline's 10;
- ``max_steps`` beyond the flow's length: every frame, not 50 subsampled steps;
- ``d2f-orientation-dense``: the last three together (three things changed, so its row
  tells whether they suffice together, not which one is needed).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from strep.optimize.robot import PandaModel

W_START = 100.0
W_TRACK = 50.0
W_SMOOTH = 10.0
W_LIMITS = 100.0
#: the orientation variant's weight per radian, that of the tracking term per metre: a
#: degree of TCP rotation error costs what 17 mm of mean particle error does (a weaker
#: 5/rad left a 0.4 rad turn 0.18 rad short against the smoothness term)
W_ORIENT = 50.0
#: the tracking term's aggregation: the baseline's one scalar, or the per-particle variant
RESIDUALS = ("scalar", "per_particle")
#: The bench's Dream2Flow ablations: :func:`plan_dream2flow` keyword arguments by name.
VARIANTS: dict[str, dict[str, object]] = {
    "d2f-per-particle": {"residual": "per_particle"},
    "d2f-orientation": {"orientation": True},
    "d2f-smooth-low": {"w_smooth": 1.0},
    "d2f-full-rate": {"max_steps": 100_000},
    # the three together: what the drawer and door need (benchmarks/d2f_articulated.py)
    "d2f-orientation-dense": {"orientation": True, "w_smooth": 1.0, "max_steps": 100_000},
}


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
        *,
        residual: str = "scalar",
        orientation: bool = False,
        w_smooth: float = W_SMOOTH,
    ) -> None:
        import pinocchio as pin

        from strep.geometry.kabsch import kabsch

        if residual not in RESIDUALS:
            raise ValueError(f"residual {residual!r} is not one of {RESIDUALS}")
        self.residual = residual
        self.orientation = orientation
        self.w_smooth = float(w_smooth)
        self._offset = 0.0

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
        self.steps_with_data = max(int(valid.any(axis=1).sum()), 1)
        if orientation:
            # R*_t = R_t R_tcp(0), R_t the rotation of the particles valid at 0 and t
            both = (valid & valid[0]).astype(float)
            src = np.broadcast_to(particles[0], particles.shape)
            R_obj, _ = kabsch(src, particles, both)
            self.R_target = R_obj @ T0[:3, :3]

    @property
    def n_track_rows(self) -> int:
        """Rows of the tracking term: 1 (scalar) or 7 per step (per-particle, condensed)."""
        return 1 if self.residual == "scalar" else 7 * self.T

    def evaluate(
        self, Q: np.ndarray, *, jacobian: bool = True
    ) -> tuple[float, np.ndarray, np.ndarray | None]:
        """(cost, r, J): cost = 0.5 (|r|^2 + the per-particle residuals' part outside the
        span of their Jacobian, which a condensed row set cannot carry)."""
        r, J = self.residuals(Q, jacobian=jacobian)
        return 0.5 * (float(r @ r) + self._offset), r, J

    def mean_distance(self, Q: np.ndarray) -> float:
        """mean_t mean_i |pred_ti - particle_ti| (metres), over steps with data."""
        total = 0.0
        for t in range(self.T):
            mask = self.valid[t]
            if mask.any():
                T_t = self._fk(Q[t])
                pred = self.local[mask] @ T_t[:3, :3].T + T_t[:3, 3]
                total += float(np.linalg.norm(pred - self.particles[t, mask], axis=1).mean())
        return total / self.steps_with_data

    def _fk(self, q: np.ndarray) -> np.ndarray:
        self.pin.framesForwardKinematics(self.panda.model, self.data, q)
        return np.array(self.data.oMf[self.panda.tcp_frame_id].homogeneous)

    def residuals(self, Q: np.ndarray, *, jacobian: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Residuals r and (with ``jacobian``) J = dr/dQ; rows: start joints (7), tracking
        (:attr:`n_track_rows`), smoothness, joint-limit hinges, orientation (variant).
        The per-particle variant always forms J (its condensed rows need it)."""
        T = self.T
        nq = 7
        per_particle = self.residual == "per_particle"
        n_rot = 3 * T if self.orientation else 0
        n_res = nq + self.n_track_rows + nq * (T - 1) + 2 * nq * T + n_rot
        need_J = jacobian or per_particle
        self._offset = 0.0
        r = np.zeros(n_res)
        J = np.zeros((n_res, nq * T)) if need_J else None
        row = 0
        # start joints
        r[row : row + nq] = W_START * (Q[0] - self.q_init)
        if J is not None:
            J[row : row + nq, 0:nq] = W_START * np.eye(nq)
        row += nq
        poses, jac_w = self._tracking_rows(Q, r, J, row, need_J=need_J)
        row += self.n_track_rows
        row = self._smoothness_rows(Q, r, J, row)
        row = self._limit_rows(Q, r, J, row)
        if self.orientation:
            self._orientation_rows(poses, jac_w, r, J, row)
        return r, (J if jacobian else None)

    def _tcp_at(self, q: np.ndarray, *, need_J: bool) -> tuple[Any, np.ndarray | None]:
        """T_world_tcp at ``q`` (a pinocchio SE3 of :attr:`data`, valid until the next
        kinematics call) and (with ``need_J``) the TCP frame Jacobian (6, 7),
        LOCAL_WORLD_ALIGNED (rows: linear, then angular velocity in the world frame)."""
        pin, panda = self.pin, self.panda
        pin.computeJointJacobians(panda.model, self.data, q)
        pin.updateFramePlacements(panda.model, self.data)
        M = self.data.oMf[panda.tcp_frame_id]
        Jf = (
            pin.getFrameJacobian(
                panda.model, self.data, panda.tcp_frame_id, pin.LOCAL_WORLD_ALIGNED
            )
            if need_J
            else None
        )
        return M, Jf

    def _tracking_rows(
        self, Q: np.ndarray, r: np.ndarray, J: np.ndarray | None, row: int, *, need_J: bool
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Fill the particle-tracking rows from ``row``: one scalar residual (the baseline)
        or per particle (variant). Returns each step's TCP pose (4, 4) and angular
        Jacobian (3, 7), which the orientation variant reuses."""
        nq = 7
        per_particle = self.residual == "per_particle"
        track = 0.0
        grad = np.zeros((self.T, nq))
        poses: list[np.ndarray] = []
        jac_w: list[np.ndarray] = []
        for t in range(self.T):
            mask = self.valid[t]
            need_frame = mask.any() or self.orientation
            if not need_frame:
                poses.append(np.eye(4))
                jac_w.append(np.zeros((3, nq)))
                continue
            M, Jf = self._tcp_at(Q[t], need_J=need_J)
            R, p = np.array(M.rotation), np.array(M.translation)
            poses.append(np.array(M.homogeneous))
            jac_w.append(Jf[3:] if Jf is not None else np.zeros((3, nq)))
            if not mask.any():
                continue
            pred = self.local[mask] @ R.T + p
            diff = pred - self.particles[t, mask]
            n = int(mask.sum())
            lever = pred - p
            if per_particle:
                assert Jf is not None and J is not None
                self._per_particle_rows(t, diff, lever, Jf, r, J, row)
                continue
            dist = np.linalg.norm(diff, axis=1)
            track += float(dist.mean())
            if Jf is not None:
                g = diff / np.maximum(dist, 1e-9)[:, None] / n  # d mean_dist / d pred
                grad[t] = g.sum(0) @ Jf[:3] + np.cross(lever, g).sum(0) @ Jf[3:]
        if not per_particle:
            norm = self.steps_with_data
            r[row] = self.w_track * track / norm
            if J is not None:
                J[row] = self.w_track * grad.reshape(-1) / norm
        return poses, jac_w

    def _per_particle_rows(
        self,
        t: int,
        diff: np.ndarray,
        lever: np.ndarray,
        Jf: np.ndarray,
        r: np.ndarray,
        J: np.ndarray,
        track_row: int,
    ) -> None:
        """The per-particle variant's rows of step ``t``: the step's 3-vector residuals
        (``diff`` (n, 3) predicted minus observed, ``lever`` (n, 3) from the TCP, m)
        condensed to 7 rows with the same J^T J, J^T r and (with the offset) cost."""
        nq = 7
        n = diff.shape[0]
        # r_ti = c diff_ti, c^2 = w^2 / (n_t * steps): sum r^2 = w^2 mean_t mean_i d^2
        c = self.w_track / np.sqrt(n * self.steps_with_data)
        # d pred_i = Jv dq + omega x lever_i = (Jv - [lever_i]x Jw) dq
        A = np.repeat(Jf[None, :3], n, axis=0) - np.cross(lever[:, :, None], Jf[None, 3:], axis=1)
        A = c * A.reshape(3 * n, nq)
        b = c * diff.reshape(-1)
        Qm, Rm = np.linalg.qr(A)
        rc = Qm.T @ b
        self._offset += float(b @ b - rc @ rc)
        r[track_row + nq * t : track_row + nq * (t + 1)] = rc
        J[track_row + nq * t : track_row + nq * (t + 1), nq * t : nq * (t + 1)] = Rm

    def _smoothness_rows(self, Q: np.ndarray, r: np.ndarray, J: np.ndarray | None, row: int) -> int:
        """Fill the smoothness rows w_smooth (q_t+1 - q_t) from ``row``; returns the next row."""
        nq = 7
        for t in range(self.T - 1):
            r[row : row + nq] = self.w_smooth * (Q[t + 1] - Q[t])
            if J is not None:
                J[row : row + nq, nq * (t + 1) : nq * (t + 2)] = self.w_smooth * np.eye(nq)
                J[row : row + nq, nq * t : nq * (t + 1)] = -self.w_smooth * np.eye(nq)
            row += nq
        return row

    def _limit_rows(self, Q: np.ndarray, r: np.ndarray, J: np.ndarray | None, row: int) -> int:
        """Fill the joint-limit hinge rows (above the upper, then below the lower limits,
        rad) from ``row``; returns the next row."""
        nq, T = 7, self.T
        over = Q - self.panda.q_upper
        under = self.panda.q_lower - Q
        r[row : row + nq * T] = W_LIMITS * np.maximum(over, 0).reshape(-1)
        if J is not None:
            J[row : row + nq * T, :] = W_LIMITS * np.diag((over > 0).reshape(-1).astype(float))
        row += nq * T
        r[row : row + nq * T] = W_LIMITS * np.maximum(under, 0).reshape(-1)
        if J is not None:
            J[row : row + nq * T, :] = -W_LIMITS * np.diag((under > 0).reshape(-1).astype(float))
        return row + nq * T

    def _orientation_rows(
        self,
        poses: list[np.ndarray],
        jac_w: list[np.ndarray],
        r: np.ndarray,
        J: np.ndarray | None,
        row: int,
    ) -> None:
        """Fill the orientation variant's rows from ``row``: phi_t = log(R_tcp(q_t) R*_t^T),
        world frame, rad, weighted W_ORIENT / sqrt(T)."""
        from scipy.spatial.transform import Rotation

        nq, T = 7, self.T
        w = W_ORIENT / np.sqrt(T)
        for t in range(T):
            E = poses[t][:3, :3] @ self.R_target[t].T
            phi = Rotation.from_matrix(E).as_rotvec()
            r[row : row + 3] = w * phi
            if J is not None:
                # a world-frame twist omega moves E to exp(omega) E: d phi = Jl^-1(phi) omega
                J[row : row + 3, nq * t : nq * (t + 1)] = w * _so3_left_jacobian_inv(phi) @ jac_w[t]
            row += 3


def _so3_left_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """J_l^-1(phi) of SO(3): d log(exp(omega) exp(phi)) / d omega at omega = 0."""
    theta = float(np.linalg.norm(phi))
    K = np.array([[0.0, -phi[2], phi[1]], [phi[2], 0.0, -phi[0]], [-phi[1], phi[0], 0.0]])
    if theta < 1e-6:
        return np.eye(3) - 0.5 * K + K @ K / 12.0
    coef = 1.0 / theta**2 - (1.0 + np.cos(theta)) / (2.0 * theta * np.sin(theta))
    return np.eye(3) - 0.5 * K + coef * (K @ K)


def _lm_step(J: np.ndarray, g: np.ndarray, lam: float, *, dense_row: bool = True) -> np.ndarray:
    """Solve (J^T J + lam diag(J^T J)) dx = -g exactly and fast.

    J^T J is banded (start, smoothness, limits, per-step rows) plus, with ``dense_row``,
    the rank-one outer product of the single dense tracking row w = J[7]; Sherman-Morrison
    on a sparse LU of the banded part avoids a dense solve:
    (A + w w^T)^-1 b = A^-1 b - A^-1 w (w^T A^-1 b) / (1 + w^T A^-1 w).
    """
    from scipy.sparse import csc_matrix, diags
    from scipy.sparse.linalg import splu

    if not dense_row:
        S = csc_matrix(J)
        B = (S.T @ S).tocsc()
        A = (B + diags(lam * (np.asarray(B.diagonal()) + 1e-9))).tocsc()
        return np.asarray(splu(A).solve(-g))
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
    residual: str = "scalar",
    orientation: bool = False,
    w_smooth: float = W_SMOOTH,
) -> Dream2FlowResult:
    """Optimise joints to track particles ``(T, N, 3)`` with validity ``(T, N)``.

    ``q_init`` (7,) is the given grasping joint configuration at which the object is held.
    ``residual`` / ``orientation``: the variants of the module docstring (defaults: the
    baseline).
    """
    particles_world = np.asarray(particles_world, dtype=float)
    valid = np.asarray(valid, dtype=bool) & np.isfinite(particles_world).all(-1)
    idx = subsample_indices(particles_world.shape[0], max_steps)
    particles = np.where(valid[idx][..., None], particles_world[idx], 0.0)
    problem = _Problem(
        panda,
        particles,
        valid[idx],
        np.asarray(q_init, dtype=float),
        residual=residual,
        orientation=orientation,
        w_smooth=w_smooth,
    )
    dense_row = residual == "scalar"
    T = len(idx)
    Q = np.tile(q_init, (T, 1)).astype(float)
    lam = initial_lambda
    cost, r, J = problem.evaluate(Q)
    done = 0
    for done in range(1, iterations + 1):  # noqa: B007 - the count is reported
        assert J is not None
        g = J.T @ r
        step = _lm_step(J, g, lam, dense_row=dense_row)
        Q_new = Q + step.reshape(T, 7)
        cost_new, r_new, J_new = problem.evaluate(Q_new)
        if cost_new < cost:
            Q, r, J, cost = Q_new, r_new, J_new, cost_new
            lam = max(lam / 3.0, 1e-7)
        else:
            lam = min(lam * 4.0, 1e9)
        if float(np.abs(g).max()) < 1e-10:
            break
    poses = np.stack([problem._fk(q) for q in Q])
    return Dream2FlowResult(
        q=Q,
        T_world_tcp=poses,
        sample_index=idx,
        iterations=done,
        final_cost=cost,
        mean_particle_error_m=problem.mean_distance(Q),
    )
