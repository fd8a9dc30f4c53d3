"""The optimizer's term protocol: what a cost or constraint term owns, and nothing more.

A **term** (:class:`Term`) maps the trajectory kinematics to residual rows
(:class:`Residual`) and reports its own violations in words. A **term builder**
(:class:`TermBuilder`) makes a grasp candidate's terms from :class:`TermInputs` and
declares, once per knot count, the QP layout its terms need (:class:`TermLayout`: the
knots a cost row couples, the rows of constraint terms). The SQP loop
(:mod:`strep.optimize.sqp`) and the QP assembly (:mod:`strep.optimize.qp`) only
iterate over a list of builders and their terms; neither knows a term by name. The
builders used by default are :data:`strep.optimize.problem.DEFAULT_BUILDERS`; a new term
is one builder appended to that list (or passed to ``OptimizerContext.create(builders=...)``),
see ``docs/optimizer.md`` ("Adding a term").

Residual rows are banded: row block ``i`` of a residual depends on the joints of the
``width`` consecutive knots ``knots[i] .. knots[i] + width - 1``, so a term may couple
neighbouring knots (smoothness: 2, acceleration: 3, jerk: 4) and not only one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from strep.optimize.settings import OptimizerSettings, TermKind

if TYPE_CHECKING:
    from strep.grounding.occupancy import SceneOccupancy
    from strep.optimize.collision import SphereModel
    from strep.optimize.kinematics import TrajectoryKinematics
    from strep.optimize.problem import KnotSchedule
    from strep.optimize.robot import RobotModel
    from strep.transfer.reference import ObjectReference


@dataclass(frozen=True)
class Residual:
    """Residual rows of one term.

    ``knots`` (n,) int: the first knot of each row block (may repeat for sparse hinge
    rows); ``r`` (n, m); ``J`` (n, m, width * nj) or None when only values were asked
    for: the derivative of each row by the joints of knots ``knots[i] ..
    knots[i] + width - 1``, knot-major (column ``nj * k + j`` = joint j of knot
    ``knots[i] + k``); ``weight`` (n, m) cost weights (a cost term adds
    ``sum weight * r^2``); ``lower``/``upper`` (n, m) bounds on the residual for
    constraint terms (the SQP keeps ``lower <= r + J dq <= upper``). ``hinge``: the rows
    exist only where a one-sided penalty is active (collision, table): reported in the
    notes of an infeasible plan as the penalty holding the motion back.
    """

    name: str
    kind: TermKind
    knots: np.ndarray
    r: np.ndarray
    J: np.ndarray | None
    weight: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    width: int = 1
    hinge: bool = False

    def cost(self) -> float:
        """sum w r^2 (cost terms); constraint terms cost nothing. Computed once per
        residual (the SQP asks for it up to three times; a residual's arrays are not
        changed after it is made)."""
        if self.kind != "cost":
            return 0.0
        cost = self.__dict__.get("_cost")
        if cost is None:
            cost = float(np.sum(self.weight * self.r**2))
            object.__setattr__(self, "_cost", cost)  # a memo, not a field
        return cost

    def violation(self) -> float:
        """l1 violation of the bounds (constraint terms), else 0."""
        if self.kind != "constraint" or self.lower is None or self.upper is None:
            return 0.0
        return float(
            np.sum(np.maximum(self.lower - self.r, 0.0) + np.maximum(self.r - self.upper, 0.0))
        )


@runtime_checkable
class Term(Protocol):
    """One cost or constraint term of the trajectory optimizer.

    ``evaluate`` returns the term's rows at the kinematics ``kin`` of the trajectory
    ``kin.Q`` (T, nj), with Jacobians when ``jacobian``; ``violations`` the term's
    violations of its own tolerance, one sentence each (empty: none). A constraint term's
    residual must have the same knots and row count at every evaluation (its QP rows are
    laid out once, :class:`TermLayout`).
    """

    @property
    def name(self) -> str: ...

    @property
    def kind(self) -> TermKind: ...

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual: ...

    def violations(self, kin: TrajectoryKinematics) -> list[str]: ...


@dataclass(frozen=True)
class ConstraintRows:
    """QP rows of a constraint term: ``m`` residual rows at each knot of ``knots``, each
    depending on the ``width`` knots from there."""

    name: str
    knots: tuple[int, ...]
    m: int
    width: int = 1


@dataclass(frozen=True)
class TermLayout:
    """What a builder's terms need of the QP's fixed sparsity: ``width`` the most
    consecutive knots one cost row couples; ``constraints`` the rows of its constraint
    terms."""

    width: int = 1
    constraints: tuple[ConstraintRows, ...] = ()


@dataclass(frozen=True)
class TermInputs:
    """Everything a builder may use to make one grasp candidate's terms.

    ``T_tcp_obj`` the rigid grasp (object in TCP frame); ``T_world_tcp_grasp`` the grasp
    pose; ``dt`` (T-1,) the knot spacing after time scaling, s; ``object_points_obj``
    (K, 3) held-object points (object frame, m); ``table_z`` the table plane, m (world =
    the robot's base frame); ``occupancy`` the deployment scene's occupancy or None.
    """

    reference: ObjectReference
    schedule: KnotSchedule
    settings: OptimizerSettings
    T_tcp_obj: np.ndarray
    T_world_tcp_grasp: np.ndarray
    dt: np.ndarray
    robot: RobotModel
    spheres: SphereModel
    object_points_obj: np.ndarray
    table_z: float
    occupancy: SceneOccupancy | None = None


class TermBuilder(Protocol):
    """Makes terms for a grasp candidate (``build``) and declares their QP layout for a
    knot count (``layout``; called once per optimizer context)."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout: ...

    def build(self, inputs: TermInputs) -> list[Term]: ...


def combined_layout(
    builders: Sequence[TermBuilder], settings: OptimizerSettings, n_knots: int
) -> TermLayout:
    """The layout all builders' terms need together (widest coupling, all constraint rows)."""
    layouts = [b.layout(settings, n_knots) for b in builders]
    names = [c.name for lay in layouts for c in lay.constraints]
    if len(set(names)) != len(names):
        raise ValueError(f"term builders declare constraint rows twice: {names}")
    return TermLayout(
        width=max([1, *(lay.width for lay in layouts)]),
        constraints=tuple(c for lay in layouts for c in lay.constraints),
    )


def check_residual(res: Residual, n_knots: int, n_joints: int) -> None:
    """Raise ValueError naming the term if its residual's shapes do not fit the protocol."""
    n = res.knots.shape[0]
    problems: list[str] = []
    if res.r.ndim != 2 or res.r.shape[0] != n:
        problems.append(f"r {res.r.shape} is not (n={n}, m)")
    if res.weight.shape != res.r.shape:
        problems.append(f"weight {res.weight.shape} != r {res.r.shape}")
    if res.J is not None and res.J.shape != (*res.r.shape, res.width * n_joints):
        problems.append(f"J {res.J.shape} != {(*res.r.shape, res.width * n_joints)}")
    if n and (res.knots.min() < 0 or res.knots.max() + res.width > n_knots):
        problems.append(f"knots outside 0..{n_knots - res.width} for width {res.width}")
    if problems:
        raise ValueError(f"term {res.name!r}: " + "; ".join(problems))
