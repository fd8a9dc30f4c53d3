"""The tail of an articulated motion the arm cannot follow: hold the reference before it.

A hinge or a slide keeps its handle on one path: the object can only be where the
mechanism lets it. When the arm cannot follow the retained motion to its end, the
optimizer's least-squares compromise drags the handle off that path, which on a real
door is the arm fighting the hinge (measured on the generalization protocol's
microwave trials #26 and #37: demonstrations opened 88-89 deg toward the robot's base;
past 77-80 deg the wrist would have to pass over the base, joint 4 sits at its lower
limit and the handle leaves its reference by 27-28 mm, while the turn before that is
tracked within 2 mm). The physical plan stops turning where the arm can still follow.

:func:`unreachable_tail` finds that point on an optimized candidate: the start of a
sustained run of knots, to the end of the last (retained-video) phase, where the
achieved object origin is more than :data:`TAIL_TOL_M` off its reference, after a
tracked prefix of at least half the phase. :func:`hold_from` holds the reference pose
from the last tracked sample on. Compile applies it to articulated (``axis``) skills
only, re-optimizes once and warns (``strep.stages.compile``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from strep.optimize.result import CandidateResult, Selection
from strep.optimize.robot import RobotModel, tcp_pose
from strep.transfer.reference import ObjectReference
from strep.vocab import MotionSource

#: Achieved object origin off its reference by more than this [m]: the arm does not
#: follow (where it does, the microwave's handle is tracked within 1-2 mm).
TAIL_TOL_M = 0.005
#: A tail is sustained: at least this share of its knots is off by more than TAIL_TOL_M.
TAIL_MIN_BAD_FRACTION = 0.8
#: The tracked prefix kept: at least this share of the phase's knots.
TAIL_MIN_KEPT = 0.5
#: A joint within this of a limit [rad] is reported as at its limit.
LIMIT_MARGIN_RAD = 1e-3


@dataclass(frozen=True)
class TailCut:
    """Where the arm stops following: hold the reference from sample ``sample`` on.

    ``phase``: the phase's name; ``error_max_m``: the candidate's largest object-origin
    error in the tail [m]; ``turn_deg`` / ``moved_m``: the reference's rotation angle and
    origin travel from the phase start to the cut, and ``*_full`` to the phase end;
    ``joints_at_limit``: the joints (1-based) at a limit somewhere in the tail.
    """

    sample: int
    phase: str
    error_max_m: float
    turn_deg: float
    turn_full_deg: float
    moved_m: float
    moved_full_m: float
    joints_at_limit: tuple[int, ...]

    def warning(self) -> str:
        """The cut in words (plan.json ``warnings``)."""
        limits = ", ".join(str(j) for j in self.joints_at_limit)
        why = f" (joint {limits} at its limit)" if limits else ""
        return (
            f"reference: the arm cannot follow phase {self.phase!r} to its end{why}: the "
            f"object would leave its path by up to {self.error_max_m * 1000:.0f} mm; the "
            f"motion holds where it is still followed, after {self.turn_deg:.0f} of "
            f"{self.turn_full_deg:.0f} deg / {self.moved_m * 1000:.0f} of "
            f"{self.moved_full_m * 1000:.0f} mm"
        )


def achieved_errors(
    res: CandidateResult, reference: ObjectReference, robot: RobotModel
) -> np.ndarray:
    """(K,) distance [m] of the achieved object origin to the reference at each knot.

    Achieved: ``FK(q_k) @ T_tcp_obj`` (world frame); reference: ``T_world_obj`` at the
    knot's sample.
    """
    data = robot.new_data()
    T = np.stack([tcp_pose(robot, q, data) for q in res.q]) @ res.T_tcp_obj
    ref = reference.T_world_obj[res.knot_sample_index]
    return np.asarray(np.linalg.norm(T[:, :3, 3] - ref[:, :3, 3], axis=1))


def tail_candidate(selection: Selection) -> CandidateResult | None:
    """The candidate to examine: the chosen one, else (none feasible) the cheapest whose
    only violations are the tracking errors (``E_pos[...]`` / ``E_ori[...]``)."""
    if selection.best is not None:
        return selection.best
    tracking_only = [
        r
        for r in selection.candidates
        if len(r.q)
        and r.violations
        and all(v.startswith(("E_pos[", "E_ori[")) for v in r.violations)
    ]
    return min(tracking_only, key=lambda r: r.selection_cost) if tracking_only else None


def unreachable_tail(
    res: CandidateResult, reference: ObjectReference, robot: RobotModel
) -> TailCut | None:
    """The cut of a sustained untracked tail of the last retained-video phase, or None."""
    if len(res.q) < 3:
        return None
    phase_of = reference.phase[res.knot_sample_index]
    k_phase = int(phase_of[-1])
    spec = reference.phases[k_phase]
    knots = np.flatnonzero(phase_of == k_phase)
    err = achieved_errors(res, reference, robot)[knots]
    bad = err > TAIL_TOL_M
    if spec.motion != MotionSource.retain_video or not bad[-1]:
        return None
    share = np.cumsum(bad[::-1])[::-1] / np.arange(len(bad), 0, -1)  # bad share of bad[i:]
    i = int(np.flatnonzero(bad & (share >= TAIL_MIN_BAD_FRACTION))[0])
    if i < TAIL_MIN_KEPT * len(knots):
        return None
    s0, cut, end = (int(res.knot_sample_index[knots[j]]) for j in (0, i - 1, -1))
    q_tail = res.q[knots[i:]]
    at_limit = np.any(
        (q_tail <= robot.q_lower + LIMIT_MARGIN_RAD) | (q_tail >= robot.q_upper - LIMIT_MARGIN_RAD),
        axis=0,
    )
    T = reference.T_world_obj
    return TailCut(
        sample=cut,
        phase=spec.name,
        error_max_m=float(err[i:].max()),
        turn_deg=_angle_deg(T[s0], T[cut]),
        turn_full_deg=_angle_deg(T[s0], T[end]),
        moved_m=float(np.linalg.norm(T[cut, :3, 3] - T[s0, :3, 3])),
        moved_full_m=float(np.linalg.norm(T[end, :3, 3] - T[s0, :3, 3])),
        joints_at_limit=tuple(int(j) + 1 for j in np.flatnonzero(at_limit)),
    )


def hold_from(reference: ObjectReference, sample: int) -> ObjectReference:
    """The reference with every pose after ``sample`` replaced by the pose at ``sample``."""
    T = reference.T_world_obj.copy()
    T[sample + 1 :] = T[sample]
    return dataclasses.replace(reference, T_world_obj=T)


def _angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    """Rotation angle [deg] between the orientations of two (4, 4) poses."""
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
