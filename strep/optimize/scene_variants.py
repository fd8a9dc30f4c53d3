"""A grasp on a bar turned about the bar, when the nominal grasp pose itself is in the scene.

No trajectory term can move knot 0: it is the grasp. When the robot is in the scene's
occupancy *at the grasp* (the hand of a vertically closing grasp on an upper drawer's
handle, 2 cm into the pulled-out drawer below it), the only remedy is another grasp pose.
A parallel-jaw grasp across a bar (a part thin across the jaws and long along them, TCP x
along it) holds the bar the same way when the approach turns about the bar's axis (TCP
x): the jaws still close across the same section. So such a candidate is tried turned by
``BAR_TILTS_DEG`` (smallest first) about TCP x, and the first turn whose grasp pose is
reachable with joint margin and no deeper than ``scene_tol_m`` in the occupancy is
optimized in its place.

A part counts as a bar when grounding measured it at most ``BAR_MAX_WIDTH_M`` wide
across the jaws (worst case over the opening's uncertainty) and at least
``BAR_MIN_LENGTH_M`` long along TCP x (``GraspUncertainty.width_worst_m``, ``along_m``).
A flat part (a box side, a panel) is not turned: its contact would change.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from strep.optimize.collision import load_sphere_model
from strep.optimize.kinematics import compute_kinematics
from strep.optimize.problem import grasp_transform
from strep.optimize.result import CandidateResult
from strep.optimize.scene_collision import scene_clearance, surface_points
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.optimize.variants import Offset, reach
from strep.skill.models import GraspUncertainty

#: Turns about the bar tried, deg (the smallest first; both senses). Beyond about 20 deg
#: open jaws 8 cm apart reach the part the bar is mounted on (the drawer's front beside
#: its handle); ``accept`` (the open-gripper fit of ``strep.optimize.gripper_fit``, which
#: also narrows the opening) vetoes such turns.
BAR_TILTS_DEG = tuple(float(s * t) for t in range(10, 45, 5) for s in (1, -1))
#: A bar is at most this wide across the jaws and at least this long along TCP x, m.
BAR_MAX_WIDTH_M = 0.02
BAR_MIN_LENGTH_M = 0.04


def is_bar(unc: GraspUncertainty | None) -> bool:
    """The gripped part is a bar (module docstring)."""
    if unc is None or unc.width_worst_m is None or unc.ill_posed:
        return False
    return unc.width_worst_m <= BAR_MAX_WIDTH_M and unc.along_m[1] - unc.along_m[0] >= (
        BAR_MIN_LENGTH_M
    )


def grasp_penetration(
    ctx: OptimizerContext, T_grasp: np.ndarray, q: np.ndarray, T_world_obj0: np.ndarray
) -> float:
    """Deepest robot element in the occupancy at the grasp configuration ``q`` (7,), m
    (0: clear; the fingers are exempt there, as in the term)."""
    assert ctx.occupancy is not None
    term = scene_clearance(
        ctx.occupancy,
        load_sphere_model(ctx.panda),
        surface_points(ctx.panda),
        T_ref=np.asarray(T_world_obj0, float)[None],
        T_tcp_obj=grasp_transform(T_grasp, T_world_obj0),
        points_obj=np.zeros((0, 3)),
        settings=ctx.settings,
    )
    pen, _ = term.penetrations(compute_kinematics(ctx.panda, np.asarray(q, float)[None]))
    return float(pen.max(initial=0.0))


def turn_about_bar(
    ctx: OptimizerContext,
    T_grasp: np.ndarray,
    T_world_obj0: np.ndarray,
    unc: GraspUncertainty | None,
    index: int,
    step: Callable[[int, float, bool], None] | None,
    nominal_penetration_m: float,
    accept: Callable[[np.ndarray], bool] | None = None,
    keep: int = 1,
) -> CandidateResult | None:
    """The optimized candidate of the first turn about the bar that is reachable with
    joint margin and clear of the scene at the grasp, or None (not a bar, or no turn).
    ``accept(T_world_tcp)`` may veto a turned pose (the open-gripper fit check); with
    ``keep`` > 1 the first ``keep`` feasible turns are optimized and the cheapest is used."""
    if ctx.occupancy is None or not is_bar(unc):
        return None
    T = np.asarray(T_grasp, float)
    tried = 0
    found: list[CandidateResult] = []
    for tilt in BAR_TILTS_DEG:
        if len(found) >= keep:
            break
        off = Offset(tilt_x_deg=tilt)
        Tv = off.apply(T)
        tried += 1
        # the three tests, cheapest first (the same turns pass: all three must hold); the
        # fit needs no IK, the IK of a pose without joint margin tries every seed
        if accept is not None and not accept(Tv):
            continue
        r = reach(ctx.panda, Tv)
        if not r.with_margin:
            continue
        if grasp_penetration(ctx, Tv, r.ik.q, T_world_obj0) > ctx.settings.scene_tol_m:
            continue
        res = optimize_candidate(
            ctx, Tv, T_world_obj0, grasp_index=index, on_iteration=step, q_grasp=r.ik.q
        )
        if not res.feasible:
            continue
        note = (
            f"grasp turned {tilt:+.0f} deg about the gripped bar (TCP x): at the nominal "
            f"pose the robot is {nominal_penetration_m * 1000:.1f} mm into the scene's "
            f"occupancy at the grasp itself ({tried} turns tried)"
        )
        info = {
            "offset": off.as_dict(),
            "description": f"turned {tilt:+.0f} deg about the gripped bar",
            "screened": tried,
            "bounds": f"bar turns {BAR_TILTS_DEG} deg",
            "reason": "scene collision at the grasp",
        }
        found.append(dataclasses.replace(res, notes=[note, *res.notes], variant=info))
    return min(found, key=lambda r: r.selection_cost) if found else None
