"""Nonlinear cost and constraint terms of the trajectory optimizer (paper Sec. III.E),
one class each, each with its builder.

Every term follows :class:`strep.optimize.protocol.Term`: it maps the trajectory
kinematics to residual rows attached to knots (:class:`Residual`): ``r`` (n, m), its
Jacobian ``J`` (n, m, nj) with respect to the joints of each row's knot (these terms
couple no knots: width 1), and either cost weights (``kind == "cost"``: the term adds
``sum w r^2``) or bounds (``kind == "constraint"``: the SQP keeps the linearisation
``lower <= r + J dq <= upper``), and reports its own violations. Whether a term is a cost
or a constraint is a field, as jaxls' ``kind``; :mod:`strep.optimize.qp` sums them.
Terms linear in the joint trajectory (smoothness, acceleration, jerk, joint margins) live
in :mod:`strep.optimize.linear_terms`.

Frames: world = ``panda_link0``; ``T_tcp_obj`` is the rigid grasp (object in TCP frame);
the object pose is ``T_world_obj(q) = T_world_tcp(q) @ T_tcp_obj``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from strep.optimize.collision import SphereModel, sphere_centers_world
from strep.optimize.kinematics import TrajectoryKinematics
from strep.optimize.protocol import ConstraintRows, Residual, Term, TermInputs, TermLayout
from strep.optimize.settings import OptimizerSettings, TermKind
from strep.vocab import MotionSource, OrientationMode, Relation


def _cross_columns(Jw: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(n, 3, nj): column-wise w_i x a for Jw (n, 3, nj) and vectors a (n, 3)."""
    a = a[:, :, None]
    out = np.empty((Jw.shape[0], 3, Jw.shape[2]))  # = np.stack of the three rows, axis 1
    np.subtract(Jw[:, 1] * a[:, 2], Jw[:, 2] * a[:, 1], out=out[:, 0])
    np.subtract(Jw[:, 2] * a[:, 0], Jw[:, 0] * a[:, 2], out=out[:, 1])
    np.subtract(Jw[:, 0] * a[:, 1], Jw[:, 1] * a[:, 0], out=out[:, 2])
    return out


def object_poses(kin: TrajectoryKinematics, T_tcp_obj: np.ndarray) -> np.ndarray:
    """(T, 4, 4) world-from-object poses through forward kinematics and the rigid grasp."""
    return kin.T_world_tcp @ T_tcp_obj


def held_points(
    kin: TrajectoryKinematics, T_tcp_obj: np.ndarray, points_obj: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(T, K, 3) world positions of held-object points ``points_obj`` (K, 3, object
    frame) and (T, 4, 4) the object poses, m; computed once per kinematics for the same
    grasp and points (the table and scene terms share them; read-only)."""
    key = ("held_points", T_tcp_obj.tobytes(), points_obj.shape, points_obj.tobytes())

    def compute() -> tuple[np.ndarray, np.ndarray]:
        T_obj = kin.T_world_tcp @ T_tcp_obj
        if not points_obj.shape[0]:
            pts = np.zeros((kin.n_knots, 0, 3))
        else:
            pts = (T_obj[:, :3, :3] @ points_obj.T).transpose(0, 2, 1) + T_obj[:, None, :3, 3]
        pts.flags.writeable = False
        T_obj.flags.writeable = False
        return pts, T_obj

    return kin.cached(key, compute)


@dataclass(frozen=True)
class PositionTracking:
    """E_pos = sum_t lambda_p lambda_m ||p_O(q_t) - p_hat(t)||^2; weight [cost]/[m^2].

    ``knots`` (n,), ``p_ref`` (n, 3) world m, ``weight`` (n,) = lambda_p * lambda_m.
    """

    knots: np.ndarray
    p_ref: np.ndarray
    weight: np.ndarray
    T_tcp_obj: np.ndarray
    name: str = "E_pos"
    kind: TermKind = "cost"

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        T = kin.T_world_tcp[self.knots] @ self.T_tcp_obj
        p = T[:, :3, 3]
        r = p - self.p_ref
        J = None
        if jacobian:
            J = _rowwise_point_jacobian(kin, self.knots, p, np.full(p.shape[0], kin.n_joints))
        w = np.repeat(self.weight[:, None], 3, axis=1)
        return Residual(self.name, self.kind, self.knots, r, J, w)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        """None of its own: tracking is judged per phase (``tolerances``, sqp._finish)."""
        return []


@dataclass(frozen=True)
class AxisAlignment:
    """e_A = ||R_O e - v||^2 (aligned), ||R_O e + v||^2 (anti_aligned), ((R_O e).v)^2
    (perpendicular); weight beta_A * lambda_o * lambda_m, [cost] per unit e_A.

    ``axis_obj`` (3,) e in the object frame; ``axis_world`` (3,) v in the world.
    Rotation about the aligned axis is left free.
    """

    knots: np.ndarray
    axis_obj: np.ndarray
    axis_world: np.ndarray
    relation: Relation
    weight: np.ndarray
    T_tcp_obj: np.ndarray
    name: str = "E_ori.e_A"
    kind: TermKind = "cost"

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        R_O = kin.T_world_tcp[self.knots, :3, :3] @ self.T_tcp_obj[:3, :3]
        a = R_O @ self.axis_obj  # R_O e, (n, 3)
        v = self.axis_world
        J = None
        if self.relation == Relation.perpendicular:
            r = (a @ v)[:, None]  # (R_O e).v
            if jacobian:
                da = _cross_columns(kin.J[self.knots, 3:], a)  # (n,3,7)
                J = np.einsum("i,nij->nj", v, da)[:, None, :]
            w = self.weight[:, None]
        else:
            sign = 1.0 if self.relation == Relation.aligned else -1.0
            r = a - sign * v  # e_A residual: R_O e - v (or + v)
            if jacobian:
                J = _cross_columns(kin.J[self.knots, 3:], a)
            w = np.repeat(self.weight[:, None], 3, axis=1)
        return Residual(self.name, self.kind, self.knots, r, J, w)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        """None of its own: tracking is judged per phase (``tolerances``, sqp._finish)."""
        return []


@dataclass(frozen=True)
class OrientationTracking:
    """e_F = ||R_O - R_hat||_F^2 (full_tracking: beta_F; axis fixed_from_video: beta_R).

    ``R_ref`` (n, 3, 3) the transferred orientation reference; ``weight`` (n,) [cost]
    per unit e_F (e_F ~ 2 theta^2 for a small rotation angle theta).
    """

    knots: np.ndarray
    R_ref: np.ndarray
    weight: np.ndarray
    T_tcp_obj: np.ndarray
    name: str = "E_ori.e_F"
    kind: TermKind = "cost"

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        R_O = kin.T_world_tcp[self.knots, :3, :3] @ self.T_tcp_obj[:3, :3]
        # residual ordered column by column: [c0 - c0_hat, c1 - c1_hat, c2 - c2_hat]
        r = (R_O - self.R_ref).transpose(0, 2, 1).reshape(-1, 9)
        J = None
        if jacobian:
            Jw = kin.J[self.knots, 3:]
            J = np.concatenate([_cross_columns(Jw, R_O[:, :, k]) for k in range(3)], axis=1)
        w = np.repeat(self.weight[:, None], 9, axis=1)
        return Residual(self.name, self.kind, self.knots, r, J, w)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        """None of its own: tracking is judged per phase (``tolerances``, sqp._finish)."""
        return []


@dataclass(frozen=True)
class GraspPose:
    """q(0) realises the grasp: TCP(q_0) == T_world_tcp_grasp.

    Residual (6,): TCP position minus grasp position (m) and ``log3(R_grasp^T R_tcp)``
    (rad). As a constraint it is an equality (bounds 0); as a cost, ``weight``
    [cost]/[m^2] on both (rad^2 on the rotation rows).
    """

    T_world_tcp_grasp: np.ndarray
    weight: float
    kind: TermKind = "constraint"
    tol_pos: float = 1e-4
    tol_rot: float = 1e-3
    name: str = "grasp"

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        import pinocchio as pin

        T = kin.T_world_tcp[0]
        R_g = self.T_world_tcp_grasp[:3, :3]
        R_err = R_g.T @ T[:3, :3]
        e_rot = np.asarray(pin.log3(R_err))
        r = np.concatenate([T[:3, 3] - self.T_world_tcp_grasp[:3, 3], e_rot])[None]
        J = None
        if jacobian:
            nj = kin.n_joints
            J6 = np.empty((6, nj))
            J6[:3] = _rowwise_point_jacobian(kin, np.array([0]), T[None, :3, 3], np.array([nj]))[0]
            # d log3(R_g^T R) = Jlog3 R^T dw_world
            J6[3:] = np.asarray(pin.Jlog3(R_err)) @ T[:3, :3].T @ kin.J[0, 3:]
            J = J6[None]
        w = np.full((1, 6), self.weight)
        zeros = np.zeros((1, 6))
        return Residual(self.name, self.kind, np.array([0]), r, J, w, zeros, zeros)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        res = self.evaluate(kin, jacobian=False)
        dp = float(np.linalg.norm(res.r[0, :3]))
        dr = float(np.linalg.norm(res.r[0, 3:]))
        if dp > self.tol_pos or dr > self.tol_rot:
            return [
                f"grasp: q(0) misses the grasp pose by {dp * 1000:.2f} mm / "
                f"{np.degrees(dr):.2f} deg (knot 0)"
            ]
        return []


@dataclass(frozen=True)
class SelfCollision:
    """Self-collision penalty on the sphere model: w * max(0, d_safe - d)^2 per pair.

    d = ||c_a - c_b|| - r_a - r_b for sphere pairs of links the SRDF does not exclude;
    weight [cost]/[m^2]. Only pairs within d_safe of contact produce rows (within
    d_safe + ``near.within``: near-contact rows, :func:`hinge_residual`).
    """

    spheres: SphereModel
    weight: float
    d_safe: float
    tol: float
    near: NearRows | None = None
    name: str = "self_collision"
    kind: TermKind = "cost"

    def distances(self, kin: TrajectoryKinematics) -> tuple[np.ndarray, np.ndarray]:
        """(T, P) signed clearances d, m, and the sphere centres (T, S, 3)."""
        c = kin.cached(id(self.spheres), lambda: sphere_centers_world(self.spheres, kin.oMi))
        a, b = self.spheres.pairs[:, 0], self.spheres.pairs[:, 1]
        diff = c[:, a] - c[:, b]
        d = np.linalg.norm(diff, axis=-1) - self.spheres.radius[a] - self.spheres.radius[b]
        return d, c

    def _active(self, kin: TrajectoryKinematics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pairs closer than d_safe + near, knot-major as ``np.nonzero`` of
        :meth:`distances` gives them: knots (R,), pairs (R,), clearances d (R,) m, computed
        only for the pairs whose links' balls are within d_safe + near
        (:meth:`LinkBalls.open_pairs`; each d the same value as in :meth:`distances`)."""
        c = kin.cached(id(self.spheres), lambda: sphere_centers_world(self.spheres, kin.oMi))
        reach = self.d_safe + (0.0 if self.near is None else self.near.within)
        t, p = np.nonzero(self.spheres.link_balls.open_pairs(kin.oMi, reach))
        a, b = self.spheres.pairs[p, 0], self.spheres.pairs[p, 1]
        diff = c[t, a] - c[t, b]
        dx, dy, dz = diff[:, 0], diff[:, 1], diff[:, 2]
        # = np.linalg.norm(diff, axis=-1), bit for bit ((x^2 + y^2) + z^2)
        d = np.sqrt(dx * dx + dy * dy + dz * dz) - self.spheres.radius[a] - self.spheres.radius[b]
        act = d < reach
        return t[act], p[act], d[act]

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        t_idx, p_idx, d_act = self._active(kin)
        c = kin.cached(id(self.spheres), lambda: sphere_centers_world(self.spheres, kin.oMi))
        J = None
        if jacobian and not t_idx.size:
            J = np.zeros((0, 1, kin.n_joints))  # no pair within reach
        elif jacobian:
            a = self.spheres.pairs[p_idx, 0]
            b = self.spheres.pairs[p_idx, 1]
            ca, cb = c[t_idx, a], c[t_idx, b]
            n = ca - cb
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
            Ja = _rowwise_point_jacobian(kin, t_idx, ca, self.spheres.joint[a])
            Jb = _rowwise_point_jacobian(kin, t_idx, cb, self.spheres.joint[b])
            J = -(n[:, None, :] @ (Ja - Jb))  # r = d_safe - d; (R, 1, 7)
        return hinge_residual(self.name, t_idx, self.d_safe - d_act, J, self.weight, self.near)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        d, _ = self.distances(kin)
        bad_t, bad_p = np.nonzero(d < -self.tol)
        worst: dict[str, float] = {}
        knots: dict[str, list[int]] = {}
        for t, p in zip(bad_t, bad_p, strict=True):
            name = self.spheres.link_pair_name(int(p))
            worst[name] = min(worst.get(name, 0.0), float(d[t, p]))
            knots.setdefault(name, []).append(int(t))
        return [
            f"self_collision: {name} overlap {-worst[name] * 1000:.1f} mm at knots "
            f"{_ranges(np.array(knots[name]))}"
            for name in sorted(worst)
        ]


def hinge_residual(
    name: str,
    knots: np.ndarray,
    gap: np.ndarray,
    J: np.ndarray | None,
    weight: float,
    near: NearRows | None,
) -> Residual:
    """The hinge term's :class:`Residual` from the gaps ``gap`` (R,) m (positive = closer
    than the bound) of its rows at ``knots`` (R,), Jacobians J (R, 1, nj) or None.

    With ``near`` (near-contact rows, ``terms.<hinge>.near_m``), the rows were taken within
    ``near.within`` m of their bounds: those not active (gap <= 0) keep r = gap with weight
    0 (no cost, no Gauss-Newton block) and ``upper`` = ``near.step``, the most a QP step
    may move them past the bound (``r + J dq <= upper``); the active rows have upper +inf.
    :func:`strep.optimize.qp.build_qp` turns them into linear inequalities. The residual is
    a cost term's, so ``upper`` is no bound on r itself (``Residual.violation`` is 0)."""
    r = gap[:, None]
    if near is None:
        return Residual(name, "cost", knots, r, J, np.full_like(r, weight), hinge=True)
    active = r > 0
    w = np.where(active, weight, 0.0)
    upper = np.where(active, np.inf, near.step)
    return Residual(name, "cost", knots, r, J, w, upper=upper, hinge=True)


@dataclass(frozen=True)
class NearRows:
    """Near-contact rows of a hinge term: rows within ``within`` m of their bound enter
    the QP as ``r + J dq <= step`` (m), at most ``slots`` per knot."""

    within: float
    step: float
    slots: int


def near_rows(section: Any) -> NearRows | None:
    """The :class:`NearRows` of a hinge term's settings section (``near_m``,
    ``near_step_m``, ``near_slots``), or None when ``near_m`` is 0 (off)."""
    if section.near_m <= 0:
        return None
    return NearRows(float(section.near_m), float(section.near_step_m), int(section.near_slots))


def near_layout(name: str, section: Any, n_knots: int) -> TermLayout:
    """The QP rows the near-contact rows of hinge term ``name`` need: ``slots`` per knot
    at every knot (block ``"<name>:near"``), or none when off."""
    near = near_rows(section)
    if near is None:
        return TermLayout()
    return TermLayout(
        constraints=(ConstraintRows(f"{name}:near", tuple(range(n_knots)), near.slots),)
    )


def _rowwise_point_jacobian(
    kin: TrajectoryKinematics, t_idx: np.ndarray, p: np.ndarray, joint: np.ndarray
) -> np.ndarray:
    """(R, 3, nj) linear Jacobians of points p (R, 3) at knots t_idx carried by joints (R,)."""
    if not t_idx.size:
        return np.zeros((0, 3, kin.n_joints))
    Jk = kin.J[t_idx]  # (R, 6, nj)
    out = Jk[:, :3] + _cross_columns(Jk[:, 3:], p)
    if joint.min() >= kin.n_joints:  # every point on the last joint: no column masked
        return out
    mask = np.arange(1, kin.n_joints + 1)[None, :] <= joint[:, None]
    return out * mask[:, None, :]


@dataclass(frozen=True)
class TableClearance:
    """No link or held object through the table plane z = table_z (hinge penalty).

    Link spheres (base links exempt) keep ``z - radius >= table_z + margin`` (gripper
    links: margin 0); held-object points ``points_obj`` (K, 3, object frame) keep
    ``z >= obj_bound[t]`` (table_z, or table_z - contact_allowance at knots where the
    reference puts the object on the table). weight [cost]/[m^2]. Spheres and points
    within ``near.within`` above their bound give near-contact rows (:func:`hinge_residual`).
    """

    spheres: SphereModel
    table_z: float
    margin: float
    points_obj: np.ndarray
    obj_bound: np.ndarray
    T_tcp_obj: np.ndarray
    weight: float
    tol: float
    near: NearRows | None = None
    name: str = "table"
    kind: TermKind = "cost"

    @functools.cached_property
    def _link_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The link spheres checked (S',) (base links exempt) and their lowest allowed
        centre heights (S',) m (computed once per term)."""
        idx = np.array(
            [i for i, link in enumerate(self.spheres.link) if link not in self.spheres.base_links],
            dtype=int,
        )
        margin = np.array(
            [
                0.0 if self.spheres.link[i] in self.spheres.gripper_links else self.margin
                for i in idx
            ]
        )
        return idx, self.table_z + margin + self.spheres.radius[idx]

    def gaps(
        self, kin: TrajectoryKinematics
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Link gaps (T, S') and object gaps (T, K) (positive = below the bound, m),
        with the link sphere centres (T, S', 3) and object points (T, K, 3) in the world."""
        idx, zmin = self._link_bounds
        c = kin.cached(id(self.spheres), lambda: sphere_centers_world(self.spheres, kin.oMi))[
            :, idx
        ]
        link_gap = zmin[None, :] - c[..., 2]
        if self.points_obj.shape[0]:
            pts, _ = held_points(kin, self.T_tcp_obj, self.points_obj)
            obj_gap = self.obj_bound[:, None] - pts[..., 2]
        else:
            pts = np.zeros((kin.n_knots, 0, 3))
            obj_gap = np.zeros((kin.n_knots, 0))
        return link_gap, obj_gap, c, pts

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        idx, _ = self._link_bounds
        link_gap, obj_gap, c, pts = self.gaps(kin)
        within = 0.0 if self.near is None else self.near.within
        tl, sl = np.nonzero(link_gap > -within)
        to, ko = np.nonzero(obj_gap > -within)
        knots = np.concatenate([tl, to])
        gap = np.concatenate([link_gap[tl, sl], obj_gap[to, ko]])
        J = None
        if jacobian and not knots.size:
            J = np.zeros((0, 1, kin.n_joints))  # nothing below its bound (+ within)
        elif jacobian:
            Jl = _rowwise_point_jacobian(kin, tl, c[tl, sl], self.spheres.joint[idx[sl]])
            Jo = _rowwise_point_jacobian(kin, to, pts[to, ko], np.full(to.shape, kin.n_joints))
            J = -np.concatenate([Jl[:, 2], Jo[:, 2]])[:, None, :]  # r = bound - z
        return hinge_residual(self.name, knots, gap, J, self.weight, self.near)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        idx, _ = self._link_bounds
        link_gap, obj_gap, _, _ = self.gaps(kin)
        out: list[str] = []
        for s in range(link_gap.shape[1]):
            bad = np.nonzero(link_gap[:, s] > self.tol)[0]
            if bad.size:
                link = self.spheres.link[idx[s]]
                if any(link in o for o in out):
                    continue
                out.append(
                    f"table: {link} {link_gap[bad, s].max() * 1000:.1f} mm below the allowed "
                    f"height above z={self.table_z:.3f} at knots {_ranges(bad)}"
                )
        if obj_gap.shape[1]:
            worst = obj_gap.max(axis=1)
            bad = np.nonzero(worst > self.tol)[0]
            if bad.size:
                out.append(
                    f"table: held object {worst[bad].max() * 1000:.1f} mm through the table "
                    f"plane z={self.table_z:.3f} at knots {_ranges(bad)}"
                )
        return out


def _ranges(idx: np.ndarray) -> str:
    """'3-7, 12' from sorted unique indices."""
    idx = np.unique(idx)
    parts: list[str] = []
    start = prev = int(idx[0])
    for i in idx[1:]:
        i = int(i)
        if i != prev + 1:
            parts.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = i
        prev = i
    parts.append(f"{start}" if start == prev else f"{start}-{prev}")
    return ", ".join(parts)


# --------------------------------------------------------------------------- builders


def _reference_poses(inputs: TermInputs) -> np.ndarray:
    """(T, 4, 4) the reference object pose at each knot."""
    return inputs.reference.T_world_obj[inputs.schedule.sample_index]


class TrackingBuilder:
    """E_pos over all knots (lambda_p times each phase's lambda_m) and the orientation term
    of each phase's policy (``terms.position``, ``terms.orientation``)."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        return TermLayout()

    def build(self, inputs: TermInputs) -> list[Term]:
        ref, sched = inputs.reference, inputs.schedule
        pos, ori = inputs.settings.terms.position, inputs.settings.terms.orientation
        T_ref = _reference_poses(inputs)
        lam_m = np.array([ref.phases[k].position_weight for k in sched.phase])
        terms: list[Term] = [
            PositionTracking(
                knots=np.arange(sched.n_knots),
                p_ref=T_ref[:, :3, 3],
                weight=pos.lambda_p * lam_m,
                T_tcp_obj=inputs.T_tcp_obj,
            )
        ]
        for k, spec in enumerate(ref.phases):
            knots = np.nonzero(sched.phase == k)[0]
            if knots.size == 0:
                continue
            lm = spec.position_weight

            def tracking(beta: float, symbol: str) -> Term:
                return OrientationTracking(
                    knots=knots,  # noqa: B023 (called in this iteration only)
                    R_ref=T_ref[knots, :3, :3],  # noqa: B023
                    weight=np.full(knots.size, ori.lambda_o * beta * lm),  # noqa: B023
                    T_tcp_obj=inputs.T_tcp_obj,
                    name=f"E_ori.{symbol}[{spec.name}]",  # noqa: B023
                )

            if spec.mode == OrientationMode.axis_constrained:
                if spec.axis_object is None or spec.axis_world is None:
                    raise ValueError(
                        f"phase {spec.name!r}: axis_constrained needs axis_object/world"
                    )
                e = np.asarray(spec.axis_object, dtype=float)
                v = np.asarray(spec.axis_world, dtype=float)
                terms.append(
                    AxisAlignment(
                        knots=knots,
                        axis_obj=e / np.linalg.norm(e),
                        axis_world=v / np.linalg.norm(v),
                        relation=spec.relation if spec.relation is not None else Relation.aligned,
                        weight=np.full(knots.size, ori.lambda_o * ori.beta_A * lm),
                        T_tcp_obj=inputs.T_tcp_obj,
                        name=f"E_ori.e_A[{spec.name}]",
                    )
                )
                if spec.fixed_residual and ori.beta_R > 0:
                    terms.append(tracking(ori.beta_R, "e_R"))
            elif spec.mode == OrientationMode.full_tracking:
                terms.append(tracking(ori.beta_F, "e_F"))
            elif ori.beta_free > 0 and spec.motion == MotionSource.retain_video:
                # free: the tracked point is not the body's centre,
                # so the release orientation moves where the body lands; weakly the video's
                terms.append(tracking(ori.beta_free, "e_free"))
        return terms


class GraspBuilder:
    """The grasp at knot 0 (``terms.grasp``): 6 constraint rows, or a stiff cost."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        if settings.terms.grasp.kind == "constraint":
            return TermLayout(constraints=(ConstraintRows("grasp", (0,), 6),))
        return TermLayout()

    def build(self, inputs: TermInputs) -> list[Term]:
        g = inputs.settings.terms.grasp
        return [
            GraspPose(
                T_world_tcp_grasp=inputs.T_world_tcp_grasp,
                weight=g.weight,
                kind=g.kind,
                tol_pos=g.tol_pos_m,
                tol_rot=g.tol_rot_rad,
            )
        ]


class SelfCollisionBuilder:
    """The self-collision hinge (``terms.self_collision``), when enabled and weighted."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        sc = settings.terms.self_collision
        if not (sc.enabled and sc.weight > 0):
            return TermLayout()
        return near_layout("self_collision", sc, n_knots)

    def build(self, inputs: TermInputs) -> list[Term]:
        sc = inputs.settings.terms.self_collision
        if not (sc.enabled and sc.weight > 0):
            return []
        return [
            SelfCollision(
                spheres=inputs.spheres,
                weight=sc.weight,
                d_safe=sc.margin_m,
                tol=sc.tol_m,
                near=near_rows(sc),
            )
        ]


class TableBuilder:
    """The table-plane hinge (``terms.table``); held points may touch the table where the
    reference puts the object on it."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        tb = settings.terms.table
        return TermLayout() if tb.weight <= 0 else near_layout("table", tb, n_knots)

    def build(self, inputs: TermInputs) -> list[Term]:
        tb = inputs.settings.terms.table
        if tb.weight <= 0:
            return []
        from strep.optimize.problem import object_lowest_z

        table_z = inputs.table_z
        lowest = object_lowest_z(_reference_poses(inputs), inputs.object_points_obj)
        contact = lowest <= table_z + tb.contact_detect_m
        return [
            TableClearance(
                spheres=inputs.spheres,
                table_z=table_z,
                margin=tb.margin_m,
                points_obj=inputs.object_points_obj,
                obj_bound=np.where(contact, table_z - tb.contact_allowance_m, table_z),
                T_tcp_obj=inputs.T_tcp_obj,
                weight=tb.weight,
                tol=tb.tol_m,
                near=near_rows(tb),
            )
        ]


#: Any term of the protocol (kept for the modules that name the old union).
NonlinearTerm = Term

__all__ = [
    "AxisAlignment",
    "GraspBuilder",
    "GraspPose",
    "NearRows",
    "NonlinearTerm",
    "OrientationTracking",
    "PositionTracking",
    "Residual",
    "SelfCollision",
    "SelfCollisionBuilder",
    "TableBuilder",
    "TableClearance",
    "TrackingBuilder",
    "held_points",
    "hinge_residual",
    "near_layout",
    "near_rows",
]
