"""Terms (piecewise) linear in the joint trajectory Q: smoothness, acceleration, jerk,
joint margins; and the hard joint/velocity limits.

These are part of the paper's E_robot. The finite-difference costs are terms of the
protocol (:class:`FiniteDifferenceCost`, banded: a row couples 2, 3 or 4 consecutive
knots) with constant Jacobians:

- smoothness  ``E_vel = w_v sum_t ||(q_{t+1} - q_t)/dt_t||^2 dt_t``   [cost]/[(rad/s)^2 s]
- acceleration ``E_acc = w_a sum_t ||qdd_t||^2 dt_t`` with the non-uniform central
  difference ``qdd_t = 2((q_{t+1}-q_t)/dt_t - (q_t-q_{t-1})/dt_{t-1}) / (dt_t+dt_{t-1})``
  (weight ``dt_mid = (dt_{t-1} + dt_t) / 2``)
- jerk ``E_jerk = w_j sum_t ||(qdd_{t+1} - qdd_t)/dt_t||^2 dt_t`` (4 knots per row; off
  by default)
- joint margins ``E_margin = w_m sum_{t,j} max(0, m - (q_tj - lower_j), m - (upper_j -
  q_tj))^2`` [cost]/[rad^2] (:class:`JointCentring`; off by default)
- joint limits: hard bounds ``q_lower <= q_t <= q_upper``
- velocity limits: hard ``|q_{t+1} - q_t| <= f v_max dt_t`` (linear, exact)

The hard limits are the QP's fixed rows (the box on every variable and the consecutive
differences, :mod:`strep.optimize.qp`), not terms.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from strep.optimize.kinematics import TrajectoryKinematics
from strep.optimize.protocol import Residual, Term, TermInputs, TermLayout
from strep.optimize.settings import OptimizerSettings, TermKind


def difference_operators(dt: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """(T-1, T) velocity operator V (rows (q_{t+1}-q_t)/dt_t) and (T-2, T) acceleration A."""
    dt = np.asarray(dt, dtype=float)
    T = dt.size + 1
    i = np.arange(T - 1)
    V = sp.csr_matrix(
        (
            np.concatenate([-1.0 / dt, 1.0 / dt]),
            (np.concatenate([i, i]), np.concatenate([i, i + 1])),
        ),
        shape=(T - 1, T),
    )
    if T < 3:
        return V, sp.csr_matrix((0, T))
    k = np.arange(T - 2)
    s = 2.0 / (dt[:-1] + dt[1:])
    A = sp.csr_matrix(
        (
            np.concatenate([s / dt[:-1], -s * (1.0 / dt[:-1] + 1.0 / dt[1:]), s / dt[1:]]),
            (np.concatenate([k, k, k]), np.concatenate([k, k + 1, k + 2])),
        ),
        shape=(T - 2, T),
    )
    return V, A


def smoothness_matrix(dt: np.ndarray, *, w_velocity: float, w_acceleration: float) -> sp.csr_matrix:
    """S (T, T) with E_vel + E_acc = sum_j Q[:, j]' S Q[:, j]."""
    V, A = difference_operators(dt)
    wv = sp.diags(w_velocity * np.asarray(dt, dtype=float))
    S = V.T @ wv @ V
    if A.shape[0]:
        dt_mid = 0.5 * (dt[:-1] + dt[1:])
        S = S + A.T @ sp.diags(w_acceleration * dt_mid) @ A
    return sp.csr_matrix(S)


def linear_costs(
    Q: np.ndarray,
    dt: np.ndarray,
    *,
    w_velocity: float,
    w_acceleration: float,
    operators: tuple[sp.csr_matrix, sp.csr_matrix] | None = None,
) -> dict[str, float]:
    """{"smoothness": E_vel, "acceleration": E_acc} of Q (T, nj).

    ``operators``: precomputed :func:`difference_operators` of ``dt`` (optional).
    """
    V, A = operators if operators is not None else difference_operators(dt)
    vel = V @ Q
    out = {"smoothness": float(w_velocity * np.sum(np.asarray(dt)[:, None] * vel**2))}
    if A.shape[0]:
        acc = A @ Q
        dt_mid = 0.5 * (dt[:-1] + dt[1:])
        out["acceleration"] = float(w_acceleration * np.sum(dt_mid[:, None] * acc**2))
    else:
        out["acceleration"] = 0.0
    return out


def velocity_step_bounds(dt: np.ndarray, v_max: np.ndarray, fraction: float) -> np.ndarray:
    """(T-1, nj) hard bound on |q_{t+1} - q_t|, rad."""
    return fraction * np.asarray(dt, dtype=float)[:, None] * np.asarray(v_max)[None, :]


def _joint_name(names: Sequence[str] | None, j: int) -> str:
    return names[j] if names is not None else f"panda_joint{j + 1}"


def velocity_violations(
    Q: np.ndarray, bound: np.ndarray, *, tol: float = 1e-6, names: Sequence[str] | None = None
) -> list[str]:
    """Human-readable velocity-limit violations of Q against ``bound`` (T-1, nj);
    ``names`` the arm's joint names (default the Panda's)."""
    over = np.abs(np.diff(Q, axis=0)) - bound
    out = []
    for j in range(Q.shape[1]):
        bad = np.nonzero(over[:, j] > tol)[0]
        if bad.size:
            ratio = float(np.max((np.abs(np.diff(Q, axis=0)) / bound)[bad, j]))
            out.append(
                f"velocity_limit: {_joint_name(names, j)} at {ratio:.2f}x its limit between "
                f"knots {int(bad[0])}..{int(bad[-1]) + 1}"
            )
    return out


def joint_limit_violations(
    Q: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    *,
    tol: float = 1e-6,
    names: Sequence[str] | None = None,
) -> list[str]:
    """Human-readable joint position limit violations of Q (T, nj)."""
    out = []
    for j in range(Q.shape[1]):
        bad = np.nonzero((Q[:, j] < q_lower[j] - tol) | (Q[:, j] > q_upper[j] + tol))[0]
        if bad.size:
            out.append(
                f"joint_limit: {_joint_name(names, j)} outside "
                f"[{q_lower[j]:.3f}, {q_upper[j]:.3f}] "
                f"at knots {int(bad[0])}..{int(bad[-1])}"
            )
    return out


# ------------------------------------------------------------------ finite-difference terms


def velocity_rows(dt: np.ndarray) -> np.ndarray:
    """(T-1, 2) coefficients of (q_{t+1} - q_t)/dt_t over knots t, t+1 (1/s)."""
    dt = np.asarray(dt, dtype=float)
    return np.stack([-1.0 / dt, 1.0 / dt], axis=1)


def acceleration_rows(dt: np.ndarray) -> np.ndarray:
    """(T-2, 3) coefficients of qdd at knot t+1 over knots t, t+1, t+2 (1/s^2)."""
    dt = np.asarray(dt, dtype=float)
    if dt.size < 2:
        return np.zeros((0, 3))
    s = 2.0 / (dt[:-1] + dt[1:])
    return np.stack([s / dt[:-1], -s * (1.0 / dt[:-1] + 1.0 / dt[1:]), s / dt[1:]], axis=1)


def jerk_rows(dt: np.ndarray) -> np.ndarray:
    """(T-3, 4) coefficients of (qdd_{t+2} - qdd_{t+1}) / dt_{t+1} over knots t..t+3 (1/s^3)."""
    dt = np.asarray(dt, dtype=float)
    A = acceleration_rows(dt)
    if A.shape[0] < 2:
        return np.zeros((0, 4))
    out = np.zeros((A.shape[0] - 1, 4))
    out[:, :3] -= A[:-1]
    out[:, 1:] += A[1:]
    return out / dt[1:-1, None]


@dataclass(frozen=True)
class FiniteDifferenceCost:
    """``sum_i weight_i ||sum_k coef[i, k] q_{i+k}||^2``: a banded linear cost term.

    ``coef`` (n, width) the difference of each row over knots i..i+width-1; ``weight``
    (n,) [cost] per squared residual unit. Its rows couple ``width`` consecutive knots.
    """

    name: str
    coef: np.ndarray
    weight: np.ndarray
    kind: TermKind = "cost"
    _cache: dict[int, np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    @property
    def width(self) -> int:
        return int(self.coef.shape[1])

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        Q = kin.Q
        n, w = self.coef.shape
        nj = Q.shape[1]
        r = np.zeros((n, nj))
        for k in range(w):
            r += self.coef[:, k, None] * Q[k : k + n]
        J = self._jacobian(nj) if jacobian else None
        weight = np.repeat(self.weight[:, None], nj, axis=1)
        return Residual(self.name, self.kind, np.arange(n), r, J, weight, width=w)

    def _jacobian(self, nj: int) -> np.ndarray:
        """(n, nj, width * nj) the constant Jacobian (computed once per joint count)."""
        cache = self._cache
        if nj not in cache:
            n, w = self.coef.shape
            J = np.zeros((n, nj, w * nj))
            j = np.arange(nj)
            for k in range(w):
                J[:, j, k * nj + j] = self.coef[:, k, None]
            J.setflags(write=False)
            cache[nj] = J
        return cache[nj]

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        """A preference: never violated."""
        return []


class SmoothnessBuilder:
    """E_vel and E_acc at the candidate's knot timing (``terms.smoothness``)."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        return TermLayout(width=3 if n_knots >= 3 else 2)

    def build(self, inputs: TermInputs) -> list[Term]:
        sm = inputs.settings.terms.smoothness
        dt = np.asarray(inputs.dt, dtype=float)
        terms: list[Term] = [
            FiniteDifferenceCost("smoothness", velocity_rows(dt), sm.w_velocity * dt)
        ]
        if dt.size >= 2:
            dt_mid = 0.5 * (dt[:-1] + dt[1:])
            terms.append(
                FiniteDifferenceCost(
                    "acceleration", acceleration_rows(dt), sm.w_acceleration * dt_mid
                )
            )
        else:
            terms.append(FiniteDifferenceCost("acceleration", np.zeros((0, 3)), np.zeros(0)))
        return terms


class JerkBuilder:
    """E_jerk (``terms.jerk``), only with a positive weight: rows over 4 knots."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        on = settings.terms.jerk.weight > 0 and n_knots >= 4
        return TermLayout(width=4 if on else 1)

    def build(self, inputs: TermInputs) -> list[Term]:
        w = inputs.settings.terms.jerk.weight
        dt = np.asarray(inputs.dt, dtype=float)
        if w <= 0 or dt.size < 3:
            return []
        return [FiniteDifferenceCost("jerk", jerk_rows(dt), w * dt[1:-1])]


@dataclass(frozen=True)
class JointCentring:
    """E_margin: a hinge ``max(0, margin - (q - lower), margin - (upper - q))`` per joint and
    knot, weight [cost]/[rad^2]: joints keep ``margin`` from their limits where they can.

    ``lower``/``upper`` (nj,) the joint limits, rad. Rows exist only where a joint is
    within ``margin`` of a limit (knot 0 too: the grasp fixes the TCP pose, not the arm's
    self-motion).
    """

    lower: np.ndarray
    upper: np.ndarray
    margin: float
    weight: float
    name: str = "joint_centring"
    kind: TermKind = "cost"

    def deficits(self, Q: np.ndarray) -> np.ndarray:
        """(T, nj) how far each joint is inside its margin (0 beyond it, rad; signed: < 0 at
        the lower limit)."""
        lo = self.margin - (Q - self.lower[None])
        hi = self.margin - (self.upper[None] - Q)
        return np.where(lo > hi, -np.maximum(lo, 0.0), np.maximum(hi, 0.0))

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        d = self.deficits(kin.Q)
        t_idx, j_idx = np.nonzero(d != 0.0)
        r = np.abs(d[t_idx, j_idx])[:, None]
        J = None
        if jacobian:
            J = np.zeros((t_idx.size, 1, kin.n_joints))
            J[np.arange(t_idx.size), 0, j_idx] = np.sign(d[t_idx, j_idx])
        return Residual(self.name, self.kind, t_idx, r, J, np.full_like(r, self.weight))

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        """A preference: never violated (the hard limits are the QP's bounds)."""
        return []


class JointCentringBuilder:
    """E_margin (``terms.joint_centring``), only with a positive weight."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        return TermLayout()

    def build(self, inputs: TermInputs) -> list[Term]:
        jc = inputs.settings.terms.joint_centring
        if jc.weight <= 0:
            return []
        robot = inputs.robot
        return [JointCentring(robot.q_lower, robot.q_upper, jc.margin_rad, jc.weight)]
