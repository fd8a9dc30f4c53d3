"""After the release: the open gripper against the object it let go of.

Once released, the object stays where the task left it — a drawer pulled out, a door
swung open 90 deg — and the retreat and the joint-space move back to the start pose
sweep the open hand past it. Nothing else checks that: the scene's occupancy leaves the
manipulated object out (it moves with the hand while held), and the optimizer's terms end
at the release. So the gripper (:mod:`strep.optimize.gripper_fit`: hand hull, jaws at the
plan's opening, jaws grown by their margin, the points between the jaws exempt) is
checked against the object's own grounded cloud carried to its release pose, at every
``EVERY``-th sample from the release to the end of the plan.

When it enters the cloud, the plan is assembled again with a longer retreat
(``RETREAT_FACTORS`` times the configured offset, in turn): backing farther out along the
approach axis before turning for home clears a door that the short retreat would sweep
through. The first clear plan is used; when none is, the first plan is kept and the
contact is reported. ``plan.lines["retreat"]`` records what was found
(``released_object_penetration_m``, the link, the time, the retreat used).

Frames: world = robot base; metres, seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from strep.optimize.gripper_fit import GripperHulls, check_fit
from strep.plan.assemble import ApproachInfeasible

if TYPE_CHECKING:
    from strep.optimize.robot import RobotModel
    from strep.plan.assemble import Plan, PlanSettings, TaskMotion
    from strep.transfer.reference import ObjectReference

#: Every this many plan samples is checked after the release.
EVERY = 5
#: Longer retreats tried, as multiples of the configured retreat offset.
RETREAT_FACTORS = (2.0, 3.0)


@dataclass(frozen=True)
class ReleaseSweep:
    """Deepest point of the released object's cloud in the open gripper after the
    release (m; 0: clear), the gripper link it is in and the plan time (s)."""

    depth_m: float
    link: str | None
    t_s: float | None

    @property
    def clear(self) -> bool:
        return self.link is None

    def as_dict(self) -> dict[str, Any]:
        return {
            "released_object_penetration_m": round(self.depth_m, 5),
            "released_object_link": self.link,
            "released_object_t_s": None if self.t_s is None else round(self.t_s, 3),
        }


def release_sweep(
    plan: Plan,
    hulls: GripperHulls,
    own_points_world: np.ndarray,
    T_world_obj0: np.ndarray,
    *,
    own_tol_m: float = 0.001,
) -> ReleaseSweep:
    """The open gripper of ``plan`` against the object's cloud ``own_points_world`` (N, 3)
    (at the object's initial pose ``T_world_obj0`` (4, 4)) carried to its release pose."""
    r = int(plan.release_index)
    T_move = plan.object_achieved[r] @ np.linalg.inv(np.asarray(T_world_obj0, float))
    pts = np.asarray(own_points_world, float) @ T_move[:3, :3].T + T_move[:3, 3]
    open_m = float(np.max(plan.gripper))
    worst = ReleaseSweep(0.0, None, None)
    for i in sorted({*range(r, len(plan.t), EVERY), len(plan.t) - 1}):
        fit = check_fit(hulls, plan.tcp[i], open_m, pts, None, approach_m=0.0, own_tol_m=own_tol_m)
        if not fit.fits and fit.own_m > worst.depth_m:
            worst = ReleaseSweep(fit.own_m, fit.own_link, float(plan.t[i]))
    return worst


def clear_release(
    plan: Plan,
    assemble: Callable[[float], Plan],
    retreat_m: float,
    sweep: Callable[[Plan], ReleaseSweep],
) -> Plan:
    """``plan``, or the first plan re-assembled by ``assemble(retreat offset m)`` with a
    longer retreat whose gripper clears the released object (module docstring)."""
    first = sweep(plan)
    if first.clear:
        plan.lines.setdefault("retreat", {}).update(first.as_dict())
        return plan
    tried = [f"{retreat_m:.2f} m: {first.link} {first.depth_m * 1000:.1f} mm at {first.t_s:.2f} s"]
    for factor in RETREAT_FACTORS:
        offset = factor * retreat_m
        try:
            again = assemble(offset)
        except ApproachInfeasible as exc:  # an unreachable longer retreat: try the next
            tried.append(f"{offset:.2f} m: {str(exc).splitlines()[0]}")
            continue
        found = sweep(again)
        if found.clear:
            again.lines.setdefault("retreat", {}).update(
                found.as_dict(),
                released_object_note=(
                    f"retreat lengthened to {offset:.2f} m: with "
                    + "; ".join(tried)
                    + " the open gripper swept into the released object"
                ),
            )
            return again
        tried.append(f"{offset:.2f} m: {found.link} {found.depth_m * 1000:.1f} mm")
    plan.lines.setdefault("retreat", {}).update(
        first.as_dict(),
        released_object_note="no retreat tried clears the released object: " + "; ".join(tried),
    )
    return plan


def clear_release_of(
    plan: Plan,
    robot: RobotModel,
    motion: TaskMotion,
    reference: ObjectReference,
    T_world_obj0: np.ndarray,
    settings: PlanSettings,
    points_obj: np.ndarray,
) -> Plan:
    """:func:`clear_release` for a plan of :func:`strep.plan.assemble.assemble_plan`
    (``points_obj`` (K, 3) the object's grounded cloud in its frame at ``T_world_obj0``)."""
    from strep.optimize.gripper_fit import gripper_hulls
    from strep.plan.assemble import assemble_plan

    T0 = np.asarray(T_world_obj0, float)
    own = np.asarray(points_obj, float) @ T0[:3, :3].T + T0[:3, 3]
    hulls = gripper_hulls(robot)

    def again(offset: float) -> Plan:
        s = settings.model_copy(update={"retreat_offset_m": offset})
        return assemble_plan(robot, motion, reference, T0, settings=s)

    return clear_release(
        plan, again, settings.retreat_offset_m, lambda p: release_sweep(p, hulls, own, T0)
    )
