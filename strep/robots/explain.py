"""Why a grasp candidate fails on the chosen arm, measured on the arm's own model.

The optimizer reports *what* a failed candidate violates (``E_ori[place] ... 8.2 deg >
5.0 deg``, ``table: gripper_link 11.4 mm below ...``). This module adds *why*, by a
measurement that does not depend on the optimizer having converged:

* an ``axis_constrained`` phase over its tolerance on an arm with fewer than six joints
  (:func:`explain_axis_phases`): at the phase's worst knot, the smallest axis error any
  joint configuration reaches with the object at its reference and, if that is over the
  tolerance, with the object anywhere within the position tolerance of it
  (:func:`axis_limit`: SLSQP over the joints, several starts). Over the tolerance even
  there, no trajectory meets the phase at that knot; the joints at their limits at the
  optimum say which limit binds.
* a table violation (:func:`grasp_below_table`): the gripper is rigid about the TCP,
  so at the candidate's grasp (the object at rest on the table) the lowest point of its
  exact geometry (``strep.optimize.gripper_fit.gripper_hulls``, jaws at their planning
  opening) is where it is whatever the arm does; below the table, the grasp itself puts
  the jaws into it.
* an approach or retreat line with no IK (:func:`line_note`): the joints at their limits
  at the line's fixed end (grasp or release knot) and, for a retreat on an arm with fewer
  than six joints, how far the approach must tilt for the TCP to rise the retreat
  distance straight up (:func:`retreat_tilt`).

Frames: world = the robot's base frame, metres and degrees in the sentences. Called by
``strep.stages.compile`` after the optimize and assemble stages; only failed candidates
are explained, so a successful compile pays nothing.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

#: starts of the SLSQP search for the smallest axis error (the candidate's own knot first)
AXIS_STARTS = 12
#: a joint this close to a bound counts as at its limit, rad
AT_LIMIT_RAD = 1e-3
#: the position tolerance standing for "exactly there" (the object at its reference), m
AT_REFERENCE_M = 1e-4
#: the gripper must reach this far below the table for the grasp to be blamed, m
BELOW_TABLE_TOL_M = 5e-4


def joints_at_limits(robot: Any, q: np.ndarray) -> list[str]:
    """'wrist_flex at its upper limit (1.658 rad)' for every joint of q (nq,) at a bound."""
    out = []
    for j, name in enumerate(robot.joint_names):
        for side, bound in (("lower", robot.q_lower[j]), ("upper", robot.q_upper[j])):
            if abs(float(q[j]) - float(bound)) <= AT_LIMIT_RAD:
                out.append(f"{name} at its {side} limit ({float(bound):.3f} rad)")
    return out


def line_note(robot: Any, q_fixed: np.ndarray, where: str, rise_m: float | None = None) -> str:
    """What holds an approach/retreat line back, measured at its fixed end q_fixed (nq,):
    '; at the release wrist_flex at its upper limit (...)', and on an arm with fewer than
    six joints with ``rise_m`` (a retreat) the smallest tilt of the approach from the
    release's with the TCP ``rise_m`` straight above the release (:func:`retreat_tilt`).
    '' when there is nothing to say."""
    lim = joints_at_limits(robot, q_fixed)
    out = f"; at the {where} {', '.join(lim)}" if lim else ""
    if rise_m is not None and robot.nq < 6:
        tilt = retreat_tilt(robot, q_fixed, rise_m)
        out += (
            f"; {rise_m:.3f} m straight above the {where} the {robot.name} can point its "
            f"approach no closer than {tilt:.1f} deg to the {where}'s (roll free; SLSQP over "
            f"its {robot.nq} joints, {AXIS_STARTS} starts)"
        )
    return out


def retreat_tilt(robot: Any, q_release: np.ndarray, rise_m: float) -> float:
    """Smallest angle, deg, between the TCP approach (z) and the release's over the
    configurations with the TCP ``rise_m`` above the release TCP (world +z), roll free."""
    return least_tilted_rise(robot, q_release, rise_m)[0]


def least_tilted_rise(robot: Any, q_release: np.ndarray, rise_m: float) -> tuple[float, np.ndarray]:
    """(smallest approach tilt, deg; its joints (nq,)) with the TCP ``rise_m`` straight
    above the release TCP (world +z, within 0.1 mm), roll free; (inf, q_release) when no
    start reaches the position (:func:`axis_limit`)."""
    from types import SimpleNamespace

    from strep.optimize.robot import tcp_pose
    from strep.vocab import Relation

    T0 = tcp_pose(robot, np.asarray(q_release, float), robot.new_data())
    approach = SimpleNamespace(
        name="retreat",
        axis_object=np.array([0.0, 0.0, 1.0]),
        axis_world=T0[:3, 2],
        relation=Relation.aligned,
    )
    p = T0[:3, 3] + np.array([0.0, 0.0, rise_m])
    return axis_limit(robot, approach, q_release, np.eye(4), p, AT_REFERENCE_M)


def grasp_below_table(robot: Any, T_world_tcp: np.ndarray, table_z: float) -> str | None:
    """Sentence when the rigid gripper at the grasp TCP pose (4, 4) reaches below the table
    plane z = ``table_z``, else None."""
    from strep.optimize.gripper_fit import gripper_hulls

    hulls = gripper_hulls(robot)
    T = np.asarray(T_world_tcp, dtype=float)
    lowest, link, reach = np.inf, "", 0.0
    for name, pts in zip(hulls.link, hulls.surface, strict=True):
        z = (pts @ T[:3, :3].T + T[:3, 3])[:, 2]
        reach = max(reach, float(pts[:, 2].max()))
        if float(z.min()) < lowest:
            lowest, link = float(z.min()), name
    depth = table_z - lowest
    if depth <= BELOW_TABLE_TOL_M:
        return None
    return (
        f"at this grasp the {robot.name}'s {link} reaches {depth * 1000:.1f} mm below the "
        f"table (z={table_z:.3f}) whatever the arm does: its gripper reaches "
        f"{reach * 1000:.1f} mm past the TCP along the approach, and the grasp puts the TCP "
        f"{(T[2, 3] - table_z) * 1000:.1f} mm above the table"
    )


def _axis_objective(spec: Any) -> Any:
    """f(a) for the object axis a (3,) in the world, minimal where the relation holds."""
    from strep.vocab import Relation

    v = np.asarray(spec.axis_world, float) / np.linalg.norm(spec.axis_world)
    if spec.relation is Relation.anti_aligned:
        return lambda a: float(a @ v)
    if spec.relation is Relation.perpendicular:
        return lambda a: float(a @ v) ** 2
    return lambda a: -float(a @ v)


def axis_limit(
    robot: Any,
    spec: Any,
    q_knot: np.ndarray,
    T_tcp_obj: np.ndarray,
    p_ref: np.ndarray,
    tol_pos_m: float,
    *,
    starts: int = AXIS_STARTS,
    seed: int = 0,
) -> tuple[float, np.ndarray]:
    """(smallest axis error, deg; the joints there (nq,)) of the phase ``spec`` over the
    configurations with the object origin within ``tol_pos_m`` of ``p_ref`` (3,), world.

    The object is held at ``T_tcp_obj``; the first start is ``q_knot``, the others uniform
    within the joint limits. Returns (inf, q_knot) when no start meets the position.
    """
    from scipy.optimize import minimize

    from strep.optimize.robot import tcp_pose
    from strep.plan.tracking import axis_errors

    d = robot.new_data()
    e = np.asarray(spec.axis_object, float) / np.linalg.norm(spec.axis_object)
    f = _axis_objective(spec)

    def obj_pose(q: np.ndarray) -> np.ndarray:
        return tcp_pose(robot, q, d) @ T_tcp_obj

    rng = np.random.default_rng(seed)
    lo, hi = robot.q_lower, robot.q_upper
    best, q_best = np.inf, np.asarray(q_knot, float)
    for k in range(starts):
        q0 = np.asarray(q_knot, float) if k == 0 else rng.uniform(lo, hi)
        res = minimize(
            lambda q: f(obj_pose(q)[:3, :3] @ e),
            q0,
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[
                {
                    "type": "ineq",
                    "fun": lambda q: (
                        tol_pos_m**2 - float(np.sum((obj_pose(q)[:3, 3] - p_ref) ** 2))
                    ),
                }
            ],
            method="SLSQP",
            options={"maxiter": 200},
        )
        T = obj_pose(res.x)
        if np.linalg.norm(T[:3, 3] - p_ref) > tol_pos_m + 1e-4:
            continue
        err = float(np.degrees(axis_errors(T[None, :3, :3], spec)[0]))
        if err < best:
            best, q_best = err, np.asarray(res.x, float)
    return best, q_best


def _worst_axis_knot(robot: Any, cand: Any, reference: Any, k_phase: int) -> int | None:
    """The candidate's knot of phase ``k_phase`` with the largest axis error."""
    from strep.optimize.robot import tcp_pose
    from strep.plan.tracking import axis_errors

    knots = np.flatnonzero(reference.phase[cand.knot_sample_index] == k_phase)
    if knots.size == 0:
        return None
    d = robot.new_data()
    R = np.stack([(tcp_pose(robot, cand.q[i], d) @ cand.T_tcp_obj)[:3, :3] for i in knots])
    return int(knots[int(np.argmax(axis_errors(R, reference.phases[k_phase])))])


def _axis_sentence(
    robot: Any,
    spec: Any,
    i: int,
    at_ref: tuple[float, np.ndarray],
    within: float,
    tol: float,
    tol_pos: float,
) -> str:
    """The sentence of :func:`explain_axis_phases` for knot ``i``."""
    from strep.optimize.robot import tcp_pose

    best, q = at_ref
    p = tcp_pose(robot, q, robot.new_data())[:3, 3]
    head = (
        f"why E_ori[{spec.name}]: at knot {i} (the TCP {np.hypot(p[0], p[1]):.3f} m out, "
        f"{p[2]:.3f} m high) "
    )
    if not np.isfinite(best):
        return head + f"no {robot.name} configuration puts the object at its reference"
    lim = joints_at_limits(robot, q)
    at = f" ({', '.join(lim)})" if lim else ""
    if best <= tol:
        return (
            head + f"the {robot.name} can hold the axis within {best:.1f} deg with the object "
            "at its reference: its reach does not forbid the phase there; the optimized "
            "trajectory misses it"
        )
    tail = (
        f"; within the {tol_pos * 1000:.0f} mm position tolerance it could come to "
        f"{within:.1f} deg (the tracking traded the axis for position)"
        if within <= tol
        else f", nor closer than {within:.1f} deg within the {tol_pos * 1000:.0f} mm "
        "position tolerance: no trajectory meets the phase there"
    )
    return (
        head + f"no {robot.name} configuration holds the axis closer than {best:.1f} deg "
        f"(> {tol:.1f} deg) with the object at its reference{at}"
        + tail
        + f" (SLSQP over its {robot.nq} joints, {AXIS_STARTS} starts)"
    )


def explain_axis_phases(robot: Any, cand: Any, reference: Any, tolerances: Any) -> list[str]:
    """One sentence per axis_constrained phase of ``cand`` over its tolerance: at the
    phase's worst knot, the smallest axis error the arm reaches with the object at its
    reference and within the position tolerance of it (:func:`axis_limit`)."""
    from strep.vocab import OrientationMode

    out = []
    tol, tol_pos = float(tolerances.tracking_axis_deg), float(tolerances.tracking_pos_m)
    for k, spec in enumerate(reference.phases):
        pt = cand.phase_tracking.get(spec.name)
        if (
            spec.mode is not OrientationMode.axis_constrained
            or spec.axis_world is None
            or pt is None
            or pt.orientation_max_deg is None
            or pt.orientation_max_deg <= tol
        ):
            continue
        i = _worst_axis_knot(robot, cand, reference, k)
        if i is None:
            continue
        p_ref = reference.T_world_obj[cand.knot_sample_index[i]][:3, 3]
        at_ref = axis_limit(robot, spec, cand.q[i], cand.T_tcp_obj, p_ref, AT_REFERENCE_M)
        within = np.inf
        if at_ref[0] > tol:
            within = axis_limit(robot, spec, cand.q[i], cand.T_tcp_obj, p_ref, tol_pos)[0]
        out.append(_axis_sentence(robot, spec, i, at_ref, within, tol, tol_pos))
    return out


def explain_candidate(
    robot: Any, cand: Any, reference: Any, *, table_z: float, tolerances: Any
) -> list[str]:
    """Sentences on why the failed candidate ``cand`` (a ``CandidateResult``) fails."""
    if cand.feasible or cand.q.shape[0] == 0:
        return []
    out: list[str] = []
    if any(v.startswith("table: ") for v in cand.violations):
        why = grasp_below_table(robot, cand.T_world_tcp_grasp, table_z)
        if why is not None:
            out.append(why)
    if robot.nq < 6:  # a 6+-joint arm meets any axis where it reaches the position
        out += explain_axis_phases(robot, cand, reference, tolerances)
    return out


def explain_selection(
    selection: Any, reference: Any, *, robot: Any, table_z: float, tolerances: Any
) -> Any:
    """``selection`` (``strep.optimize.result.Selection``) with each failed candidate's
    violations followed by :func:`explain_candidate`'s sentences."""
    if selection is None:
        return None
    cands = []
    for c in selection.candidates:
        why = explain_candidate(robot, c, reference, table_z=table_z, tolerances=tolerances)
        cands.append(replace(c, violations=[*c.violations, *why]) if why else c)
    return replace(selection, candidates=cands)
