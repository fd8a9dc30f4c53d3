"""Typed results of the trajectory optimizer: one per grasp candidate, and the selection.

``CandidateResult`` is what the plan stage (strep/plan) consumes: the joint knots ``q``
(T, 7) rad, which reference sample each knot tracks and its time at the reference fps
(before any ``time_scale``), the rigid grasp ``T_tcp_obj`` (4, 4), and the diagnosis
(feasibility, human-readable violations, per-term costs, per-phase tracking errors).
``to_dict()`` gives the JSON-ready summary for ``plan.json`` (no arrays but ``q`` as
nested lists only when asked).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

Status = Literal[
    "converged",
    "max_iterations",
    "stalled",
    "grasp_unreachable",
    "gripper_collision",
    "qp_failed",
]


@dataclass(frozen=True)
class PhaseTracking:
    """Tracking errors of one phase over its knots.

    Position: distance of the achieved object origin to the reference, m. Orientation,
    by the phase's mode: ``axis`` = angle between R_O e and its required relation to v
    (axis_constrained), ``full`` = rotation angle of R_O^T R_hat (full_tracking), or
    ``none`` (free; the orientation fields are then None). Degrees.
    """

    name: str
    mode: str
    n_knots: int
    position_rms_m: float
    position_max_m: float
    orientation_measure: Literal["axis", "full", "none"]
    orientation_rms_deg: float | None
    orientation_max_deg: float | None

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class CandidateResult:
    """One grasp candidate's optimized trajectory and its diagnosis."""

    grasp_index: int
    status: Status
    feasible: bool
    violations: list[str]
    iterations: int
    time_per_iteration_s: float
    solve_time_s: float
    term_costs: dict[str, float]
    selection_cost: float
    phase_tracking: dict[str, PhaseTracking]
    q: np.ndarray
    knot_sample_index: np.ndarray
    knot_time_s: np.ndarray
    T_tcp_obj: np.ndarray
    T_world_tcp_grasp: np.ndarray
    time_scale: float = 1.0
    notes: list[str] = field(default_factory=list)
    qp_iterations: list[int] = field(default_factory=list)
    #: the variant search (strep.optimize.variants) when the nominal grasp pose was not
    #: reachable with joint margin: the offset used (None: the nominal), what was screened
    variant: dict[str, Any] | None = None
    #: CPU seconds of the whole candidate in the process that optimized it (variant
    #: search included; ``time.process_time``, robust to other load on the machine)
    solve_cpu_s: float | None = None
    #: the opening the gripper approaches with, m (None: the robot's jaw maximum), and
    #: the open-gripper fit check that chose it (strep.optimize.gripper_fit)
    gripper_open_m: float | None = None
    gripper_fit: dict[str, Any] | None = None

    @property
    def n_knots(self) -> int:
        return int(self.q.shape[0])

    def to_dict(self, *, include_q: bool = False) -> dict[str, Any]:
        """JSON-ready summary (plan.json)."""
        out: dict[str, Any] = {
            "grasp_index": self.grasp_index,
            "status": self.status,
            "feasible": self.feasible,
            "violations": list(self.violations),
            "notes": list(self.notes),
            "iterations": self.iterations,
            "time_per_iteration_s": self.time_per_iteration_s,
            "solve_time_s": self.solve_time_s,
            "solve_cpu_s": self.solve_cpu_s,
            "term_costs": dict(self.term_costs),
            "selection_cost": self.selection_cost,
            "time_scale": self.time_scale,
            "phase_tracking": {k: v.to_dict() for k, v in self.phase_tracking.items()},
            "n_knots": self.n_knots,
            "T_tcp_obj": self.T_tcp_obj.tolist(),
            "T_world_tcp_grasp": self.T_world_tcp_grasp.tolist(),
            "variant": self.variant,
            "gripper_open_m": self.gripper_open_m,
            "gripper_fit": self.gripper_fit,
        }
        if include_q:
            out["q"] = self.q.tolist()
            out["knot_sample_index"] = self.knot_sample_index.tolist()
            out["knot_time_s"] = self.knot_time_s.tolist()
        return out


@dataclass(frozen=True)
class Selection:
    """All candidates (in input order) and the index of the chosen one (None: none feasible).

    ``order``: the feasible candidates, best first (``order[0] == chosen``); ``ranking``:
    per candidate (input order) its ``risk``, ``ill_posed``, ``in_tie_band``, ``rank``
    (position in ``order``, None if infeasible) and a ``verdict`` in words (why it won or
    lost); ``tie_band_rel`` the relative cost band of near-ties (strep.optimize.select).
    """

    candidates: list[CandidateResult]
    chosen: int | None
    order: list[int] = field(default_factory=list)
    ranking: list[dict[str, Any]] = field(default_factory=list)
    tie_band_rel: float = 0.0

    @property
    def best(self) -> CandidateResult | None:
        return self.candidates[self.chosen] if self.chosen is not None else None

    def to_dict(self) -> dict[str, Any]:
        return {
            "chosen": self.chosen,
            "order": list(self.order),
            "tie_band_rel": self.tie_band_rel,
            "ranking": [dict(r) for r in self.ranking],
            "candidates": [c.to_dict() for c in self.candidates],
        }
