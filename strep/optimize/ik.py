"""Inverse kinematics of the arm's TCP: damped least squares over Pinocchio.

Used by the trajectory optimizer (initial guesses, grasp reachability) and by the plan
(approach and retreat motions). The TCP frame is the robot description's (``panda_hand_tcp``
on the Panda) in the world (= robot base) frame. On an arm with fewer than six joints
the 6D error is minimised in the least-squares sense (a pose off the arm's 5D
manifold ends with ``success=False``). Joint position limits are respected at every iterate: a joint
at its bound whose step would push it further out is frozen for that step (an active
set), and the step is re-solved over the remaining joints.

Error measure (metres, radians): the pose error is ``log6(T_tcp^-1 T_target)`` in the
current TCP frame; ``position_error_m`` is the Euclidean distance of the TCP origin to
the target origin (world), ``rotation_error_rad`` the angle of ``R_tcp^T R_target``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.linalg import _umath_linalg

from strep.geometry.se3 import pose_errors as se3_pose_errors
from strep.optimize.robot import RobotModel


@dataclass(frozen=True)
class IkResult:
    """Outcome of one IK solve.

    ``q`` (7,) radians, always within the joint limits; ``success`` when both tolerances
    are met; errors as in the module docstring; ``iterations`` the Gauss-Newton steps;
    ``stalled`` when the solve ended because no step of the line search lowered the error
    (not at its step cap).
    """

    q: np.ndarray
    success: bool
    position_error_m: float
    rotation_error_rad: float
    iterations: int
    stalled: bool = False


def pose_errors(T_world_a: np.ndarray, T_world_b: np.ndarray) -> tuple[float, float]:
    """(position distance m, rotation angle rad) between two (4, 4) world poses.

    The scalar form of :func:`strep.geometry.se3.pose_errors`.
    """
    dp, dr = se3_pose_errors(T_world_a, T_world_b)
    return float(dp), float(dr)


def solve_ik(
    panda: RobotModel,
    T_world_tcp: np.ndarray,
    q_init: np.ndarray,
    *,
    max_iters: int = 200,
    tol_pos: float = 1e-4,
    tol_rot: float = 1e-3,
    damping: float = 1e-6,
    max_step: float = 0.5,
    data: Any | None = None,
) -> IkResult:
    """Damped-least-squares IK from ``q_init`` to the (4, 4) world-from-TCP pose.

    Levenberg-Marquardt style: the step ``dq = -J^T (J J^T + mu I)^-1 e`` with
    ``mu = damping + ||e||^2 * 1e-2``, scaled so no joint moves more than ``max_step``
    rad, accepted only when it lowers ``||e||`` (otherwise halved, up to 6 times).
    Joints are clipped to ``[q_lower, q_upper]``; joints at a bound pushed outward are
    removed from the step. Never raises on an unreachable target: it returns the
    closest configuration found with ``success=False``.
    """
    T_target = np.asarray(T_world_tcp, dtype=float)
    if T_target.shape != (4, 4) or not np.isfinite(T_target).all():
        raise ValueError("solve_ik: T_world_tcp must be a finite (4, 4) matrix")
    w_rot = 1.0
    if panda.description is not None:  # a 5-joint arm: the description's floor and weight
        tol_rot = max(tol_rot, panda.description.ik_rotation_tolerance_rad)
        w_rot = panda.description.ik_rotation_weight
    res = _PoseResidual(panda, T_target, data, w_rot)
    return _iterate(res, panda, q_init, max_iters, tol_pos, tol_rot, damping, max_step)


def solve_ik_free_axis(
    panda: RobotModel,
    T_world_tool: np.ndarray,
    q_init: np.ndarray,
    T_tcp_tool: np.ndarray,
    axis_tool: np.ndarray,
    *,
    max_iters: int = 200,
    tol_pos: float = 1e-4,
    tol_rot: float = 1e-3,
    data: Any | None = None,
) -> IkResult:
    """IK of a tool frame rigidly attached to the TCP (``T_tcp_tool`` (4, 4), e.g. a held
    object) to the (4, 4) world pose ``T_world_tool``, up to a rotation about the tool's
    ``axis_tool`` (3,) through its origin (a 5D target: the tool origin and the axis
    direction). The same damped least squares, joint limits and line search as
    :func:`solve_ik`; ``position_error_m`` is the distance of the tool origin to the
    target's, ``rotation_error_rad`` the rotation error without its component about the
    axis."""
    T_target = np.asarray(T_world_tool, dtype=float)
    if T_target.shape != (4, 4) or not np.isfinite(T_target).all():
        raise ValueError("solve_ik_free_axis: T_world_tool must be a finite (4, 4) matrix")
    res = _FreeAxisResidual(panda, T_target, data, T_tcp_tool, axis_tool)
    return _iterate(res, panda, q_init, max_iters, tol_pos, tol_rot, 1e-6, 0.5)


def _iterate(
    res: _PoseResidual,
    panda: RobotModel,
    q_init: np.ndarray,
    max_iters: int,
    tol_pos: float,
    tol_rot: float,
    damping: float,
    max_step: float,
) -> IkResult:
    """The damped least-squares iterations of :func:`solve_ik` on the error ``res``."""
    lo, hi = panda.q_lower, panda.q_upper
    box = _Box(lo, hi)
    q = np.clip(np.asarray(q_init, dtype=float).copy(), lo, hi)
    if not np.isfinite(q).all():
        q = panda.q_ready.copy()
    err, iMd = res.error(q)
    enorm = math.sqrt(err.dot(err))  # = float(err @ err): the same ddot
    it = 0
    stalled = False
    for it in range(1, max_iters + 1):
        dp, dr = res.pose_err(err)
        if dp < tol_pos and dr < tol_rot:
            it -= 1
            break
        J = res.jacobian(q, iMd)
        mu = damping + 1e-2 * enorm**2
        dq = _bounded_step(J, err, q, box, mu, max_step)
        step = _line_search(res, q, dq, box, enorm)
        if step is None:
            err, iMd = res.error(q)  # restore the kinematics of the current iterate
            stalled = True
            break
        q, err, iMd, enorm = step
    dp, dr = res.pose_err(err)
    return IkResult(
        q=q if q.base is None else q.copy(),  # a row of the line search's tries: its own
        success=bool(dp < tol_pos and dr < tol_rot),
        position_error_m=dp,
        rotation_error_rad=dr,
        iterations=it,
        stalled=stalled,
    )


def continue_ik(
    panda: RobotModel,
    T_world_tcp: np.ndarray,
    earlier: IkResult,
    *,
    max_iters: int = 200,
    data: Any | None = None,
) -> IkResult:
    """``solve_ik(panda, T_world_tcp, seed, max_iters=max_iters)`` (default tolerances and
    damping) given ``earlier``, the same solve from the same seed with a lower step cap:
    the same result bit for bit, without repeating the earlier steps.

    Each step depends only on the current iterate (the error, its norm and the kinematics
    are recomputed from ``q``, as the line search computed them), not on the cap: a solve
    that converged or stalled ends there under any cap, and one stopped at its cap goes on
    from its last iterate (a restart from it recomputes the same error first)."""
    if earlier.success or earlier.stalled or earlier.iterations >= max_iters:
        return earlier
    r = solve_ik(panda, T_world_tcp, earlier.q, max_iters=max_iters - earlier.iterations, data=data)
    return dataclasses.replace(r, iterations=earlier.iterations + r.iterations)


class _PoseResidual:
    """The IK error e = W log6(T_tcp^-1 T_target) (6,) of one solve, in the current TCP
    frame, with W = diag(1, 1, 1, w_rot, w_rot, w_rot); Pinocchio ``data`` holds the
    kinematics of the last configuration evaluated."""

    def __init__(self, panda: RobotModel, T_target: np.ndarray, data: Any | None, w_rot: float):
        import pinocchio as pin

        self.pin = pin
        self.model = panda.model
        self.fid = panda.tcp_frame_id
        self.d = data if data is not None else self.model.createData()
        self.oMdes = pin.SE3(T_target[:3, :3], T_target[:3, 3])
        self.p_target = T_target[:3, 3]
        self.w_rot = w_rot
        self.W = np.array([1.0, 1.0, 1.0, w_rot, w_rot, w_rot]) if w_rot != 1.0 else None
        # world-from-TCP in ``d``: a reference into its frame placements (what the last
        # forward kinematics left there)
        self.oMtcp = self.d.oMf[self.fid]
        self._fk = pin.framesForwardKinematics
        self._log6 = pin.log6

    def error(self, qq: np.ndarray) -> tuple[np.ndarray, Any]:
        """(e (6,), T_tcp^-1 T_target) at ``qq``; updates the kinematics."""
        self._fk(self.model, self.d, qq)
        iMd = self.oMtcp.actInv(self.oMdes)
        e = self._log6(iMd).vector
        return (e if self.W is None else self.W * e), iMd

    def pose_err(self, e: np.ndarray) -> tuple[float, float]:
        """(position error m, rotation error rad) of the last evaluated configuration."""
        # |log3| of the relative rotation is the rotation angle; distance from translations
        dpos = self.oMtcp.translation - self.p_target
        er = e[3:] if self.W is None else e[3:] / self.w_rot
        return math.sqrt(dpos.dot(dpos)), math.sqrt(er.dot(er))

    def jacobian(self, q: np.ndarray, iMd: Any) -> np.ndarray:
        """d e / d q (6, nj) at ``q`` (e = W log6(T^-1 T_des))."""
        pin = self.pin
        J_local = pin.computeFrameJacobian(self.model, self.d, q, self.fid, pin.LOCAL)
        J = pin.Jlog6(iMd.inverse()) @ J_local
        return J if self.W is None else self.W[:, None] * J


class _FreeAxisResidual(_PoseResidual):
    """The error of a tool frame attached to the TCP (``T_tcp_tool``), e =
    log6(T_tool^-1 T_target) (6,) in the current tool frame with the rotation about the
    unit ``axis`` (tool frame) removed (rows projected onto the plane normal to it)."""

    def __init__(
        self,
        panda: RobotModel,
        T_target: np.ndarray,
        data: Any | None,
        T_tcp_tool: np.ndarray,
        axis: np.ndarray,
    ):
        super().__init__(panda, T_target, data, 1.0)
        pin = self.pin
        T = np.asarray(T_tcp_tool, dtype=float)
        self.M_tcp_tool = pin.SE3(T[:3, :3], T[:3, 3])
        #: twist in the TCP frame -> the same twist in the tool frame
        self.Ad_tool_tcp = self.M_tcp_tool.inverse().action
        a = np.asarray(axis, dtype=float)
        a = a / np.linalg.norm(a)
        self.proj = np.eye(3) - np.outer(a, a)

    def error(self, qq: np.ndarray) -> tuple[np.ndarray, Any]:
        """(e (6,), T_tool^-1 T_target) at ``qq``; updates the kinematics."""
        self._fk(self.model, self.d, qq)
        self.oMtool = self.oMtcp * self.M_tcp_tool
        iMd = self.oMtool.actInv(self.oMdes)
        e = self._log6(iMd).vector.copy()
        e[3:] = self.proj @ e[3:]
        return e, iMd

    def pose_err(self, e: np.ndarray) -> tuple[float, float]:
        """(tool origin distance m, rotation error without the free axis rad)."""
        dpos = self.oMtool.translation - self.p_target
        return math.sqrt(dpos.dot(dpos)), math.sqrt(e[3:].dot(e[3:]))

    def jacobian(self, q: np.ndarray, iMd: Any) -> np.ndarray:
        """(6, nj) at ``q``, in :class:`_PoseResidual`'s convention (the steps use it as
        ``-d e / d q``)."""
        pin = self.pin
        J_local = pin.computeFrameJacobian(self.model, self.d, q, self.fid, pin.LOCAL)
        J = pin.Jlog6(iMd.inverse()) @ (self.Ad_tool_tcp @ J_local)
        J[3:] = self.proj @ J[3:]
        return J


_EYE6 = np.eye(6)


class _Box:
    """The joint limits of one solve (nj,) [rad]: ``lo``/``hi``, and ``lo_in``/``hi_in``
    (1e-9 rad inside them), below/above which a joint counts as at its bound."""

    __slots__ = ("hi", "hi_in", "hi_list", "lo", "lo_in", "lo_list")

    def __init__(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.lo = lo
        self.hi = hi
        self.lo_in = lo + 1e-9
        self.hi_in = hi - 1e-9
        self.lo_list: list[float] = self.lo_in.tolist()
        self.hi_list: list[float] = self.hi_in.tolist()

    def at_bounds(self, q: np.ndarray) -> tuple[list[int], list[int]]:
        """(the joints of ``q`` at or below ``lo_in``, those at or above ``hi_in``): the
        tests ``q <= lo_in``, ``q >= hi_in`` on Python floats (the same IEEE comparisons)."""
        x = q.tolist()
        at_lo = [i for i, (v, b) in enumerate(zip(x, self.lo_list, strict=True)) if v <= b]
        at_hi = [i for i, (v, b) in enumerate(zip(x, self.hi_list, strict=True)) if v >= b]
        return at_lo, at_hi

    def any_at_bound(self, q: np.ndarray) -> bool:
        """Whether a joint of ``q`` is at or past ``lo_in`` / ``hi_in`` (the tests of
        :meth:`at_bounds`, without building the index lists)."""
        x = q.tolist()
        return any(map(float.__le__, x, self.lo_list)) or any(map(float.__ge__, x, self.hi_list))

    def clip(self, q: np.ndarray) -> np.ndarray:
        """``q`` (nj,) or (k, nj) clipped to [lo, hi] per joint (the values of
        ``np.clip``, with less call overhead)."""
        x = np.maximum(q, self.lo)
        return np.minimum(x, self.hi, out=x)


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a (6, 6) A and (6,) b: the LAPACK routine of ``np.linalg.solve``
    called directly (the same values; without its argument checks and error-state context,
    which cost 5x the solve). A singular A gives NaN here (the caller falls back)."""
    return _umath_linalg.solve1(A, b, signature="dd->d")  # type: ignore[no-any-return]


def _bounded_step(
    J: np.ndarray,
    err: np.ndarray,
    q: np.ndarray,
    box: _Box,
    mu: float,
    max_step: float,
) -> np.ndarray:
    """The damped least-squares step dq (nj,) over the joints not pushed past a bound (an
    active set, re-solved up to 3 times), scaled so no joint moves more than ``max_step``.

    The values of :func:`_bounded_step_reference`, which it falls back to when a solve
    gives NaN (a singular system: that one raises ``LinAlgError`` as before)."""
    nj = q.shape[0]
    A = J @ J.T
    A += mu * _EYE6  # = J J^T + mu I, one temporary fewer
    dq = J.T @ _solve(A, err)
    if box.any_at_bound(q):  # else no joint is blocked (the reference's first test)
        at_lo, at_hi = box.at_bounds(q)
        free = set(range(nj))
        for _ in range(3):  # active set on the joint bounds
            d = dq.tolist()
            blocked = {i for i in at_lo if d[i] < 0} | {i for i in at_hi if d[i] > 0}
            if not blocked & free:
                break
            free -= blocked
            if not free:
                dq = np.zeros(nj)
                break
            cols = sorted(free)  # = the reference's boolean mask, as indices in order
            Jf = J[:, cols]
            dq = np.zeros(nj)
            dq[cols] = Jf.T @ _solve(Jf @ Jf.T + mu * _EYE6, err)
    d = dq.tolist()
    total = sum(d)  # NaN when any component is (also inf - inf: the reference decides)
    if total != total:  # NaN: a singular or non-finite system
        return _bounded_step_reference(J, err, q, box.lo, box.hi, mu, max_step)
    biggest = max(map(abs, d))  # = np.abs(dq).max() on NaN-free values
    if biggest > max_step:
        dq *= max_step / biggest
    return dq


def _bounded_step_reference(
    J: np.ndarray,
    err: np.ndarray,
    q: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    mu: float,
    max_step: float,
) -> np.ndarray:
    """:func:`_bounded_step` as first written (``np.linalg.solve`` per system): its
    fallback, and the reference its tests compare with."""
    nj = q.shape[0]
    free = np.ones(nj, dtype=bool)
    dq = J.T @ np.linalg.solve(J @ J.T + mu * _EYE6, err)
    for _ in range(3):  # active set on the joint bounds
        blocked = ((q <= lo + 1e-9) & (dq < 0)) | ((q >= hi - 1e-9) & (dq > 0))
        if not np.any(blocked & free):
            break
        free &= ~blocked
        if not np.any(free):
            dq = np.zeros(nj)
            break
        Jf = J[:, free]
        dq = np.zeros(nj)
        dq[free] = Jf.T @ np.linalg.solve(Jf @ Jf.T + mu * _EYE6, err)
    biggest = float(np.max(np.abs(dq)))
    if biggest > max_step:
        dq *= max_step / biggest
    return dq


def _line_search(
    res: _PoseResidual,
    q: np.ndarray,
    dq: np.ndarray,
    box: _Box,
    enorm: float,
) -> tuple[np.ndarray, np.ndarray, Any, float] | None:
    """The first of ``q + dq``, ``q + dq / 2``, ... (6 tries, clipped to the bounds) that
    lowers ||e|| below ``enorm``: (q, e, T_tcp^-1 T_target, ||e||), or None."""
    # all six tries at once, row k = q + 0.5^k dq clipped (the same products and sums
    # per element as one try at a time; 1.0 * dq == dq), each row evaluated in turn
    trials = box.clip(q + _HALVINGS * dq)
    for q_new in trials:
        err_new, iMd_new = res.error(q_new)
        en = math.sqrt(err_new.dot(err_new))
        if en < enorm:
            return q_new, err_new, iMd_new, en
    return None


#: the line search's step fractions 1, 1/2, ..., 1/32 (6, 1): exact powers of two
_HALVINGS = np.array([[0.5**k] for k in range(6)])


def default_seeds(panda: RobotModel) -> list[np.ndarray]:
    """A few well-spread start configurations: the ready pose, its turned-wrist variants
    (the description's ``wrist_joint`` +-pi/2) and the description's ``ik_seeds``."""
    q_ready = panda.q_ready
    seeds = [q_ready.copy()]
    desc = panda.description
    w = desc.wrist_joint if desc is not None else None
    if w is not None:
        for dq7 in (-1.5707963, 1.5707963):
            s = q_ready.copy()
            s[w] = float(np.clip(s[w] + dq7, panda.q_lower[w], panda.q_upper[w]))
            seeds.append(s)
    for seed in desc.ik_seeds if desc is not None else []:
        seeds.append(np.array(seed, dtype=float))
    return seeds


def solve_ik_multistart(
    panda: RobotModel,
    T_world_tcp: np.ndarray,
    seeds: Sequence[np.ndarray] | None = None,
    *,
    prefer: np.ndarray | None = None,
    max_iters: int = 200,
    tol_pos: float = 1e-4,
    tol_rot: float = 1e-3,
    first_success: bool = True,
) -> IkResult:
    """IK from several seeds (default :func:`default_seeds`, the ready pose first).

    With ``first_success`` the first seed that reaches the pose wins (seeds are in order
    of preference). Otherwise, among successful solves the one closest to ``prefer``
    (default: the ready pose, plus distance to the joint-range centre as a tiebreak) is
    returned. If none succeeds, the one with the smallest pose error.
    """
    seeds = list(seeds) if seeds is not None else default_seeds(panda)
    ref = prefer if prefer is not None else panda.q_ready
    mid = 0.5 * (panda.q_lower + panda.q_upper)
    half = 0.5 * (panda.q_upper - panda.q_lower)
    d = panda.new_data()
    results = []
    for seed in seeds:
        res = solve_ik(
            panda, T_world_tcp, seed, max_iters=max_iters, tol_pos=tol_pos, tol_rot=tol_rot, data=d
        )
        if res.success and first_success:
            return res
        results.append(res)
    ok = [r for r in results if r.success]
    if ok:

        def score(r: IkResult) -> float:
            return float(np.sum((r.q - ref) ** 2) + 0.1 * np.sum(((r.q - mid) / half) ** 2))

        return min(ok, key=score)
    return min(results, key=lambda r: r.position_error_m + 0.1 * r.rotation_error_rad)
