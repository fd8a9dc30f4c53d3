"""A toy term added in this one file plugs into the optimizer through the term protocol.

The term is the worked example of docs/optimizer.md ("Adding a term"); the last test
checks that the page shows this file's code.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from strep.optimize.kinematics import TrajectoryKinematics
from strep.optimize.problem import DEFAULT_BUILDERS
from strep.optimize.protocol import Residual, Term, TermInputs, TermLayout
from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.optimize.synthetic import box_points, placement_reference, top_grasps

# --- docs example: begin


@dataclass(frozen=True)
class ElbowPreference:
    """w * sum_t (q_t[joint] - target)^2 over knots 1..T-1, [cost]/[rad^2]: a preference
    the 7-joint arm can meet in its null space (it leaves the tracking alone)."""

    joint: int
    target: float
    weight: float
    name: str = "elbow_preference"
    kind: str = "cost"

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        knots = np.arange(1, kin.n_knots)  # knot 0 is the grasp
        r = kin.Q[knots, self.joint, None] - self.target  # (n, 1), rad
        J = None
        if jacobian:
            J = np.zeros((knots.size, 1, kin.n_joints))  # width 1: its own knot only
            J[:, 0, self.joint] = 1.0
        return Residual(self.name, "cost", knots, r, J, np.full_like(r, self.weight))

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        return []  # a preference has no tolerance


@dataclass(frozen=True)
class ElbowPreferenceBuilder:
    """Its settings section is the builder's own fields."""

    joint: int = 2
    target: float = 0.6
    weight: float = 1.0

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        return TermLayout()  # per-knot rows, no constraint rows

    def build(self, inputs: TermInputs) -> list[Term]:
        return [ElbowPreference(self.joint, self.target, self.weight)]


# usage: OptimizerContext.create(
#     reference, ..., builders=(*DEFAULT_BUILDERS, ElbowPreferenceBuilder())
# )
# --- docs example: end


def _solve(builders):
    T0 = np.eye(4)
    T0[:3, 3] = [0.35, -0.1, 0.05]
    ref = placement_reference(T0, n_samples=120)
    ctx = OptimizerContext.create(
        ref,
        settings=OptimizerSettings(),
        object_points_obj=box_points((0.03, 0.03, 0.05)),
        table_z=0.0,
        builders=builders,
    )
    return optimize_candidate(ctx, top_grasps(T0, 1)[0], T0)


def test_toy_term_changes_the_solution_and_keeps_the_tracking() -> None:
    base = _solve(DEFAULT_BUILDERS)
    toy = ElbowPreferenceBuilder(joint=2, target=0.6, weight=1.0)
    pref = _solve((*DEFAULT_BUILDERS, toy))
    assert base.feasible and pref.feasible, (base.violations, pref.violations)
    off_base = np.abs(base.q[1:, 2] - 0.6).mean()
    off_pref = np.abs(pref.q[1:, 2] - 0.6).mean()
    # the preference moves the elbow joint measurably towards its target ...
    assert off_pref < 0.5 * off_base and off_base - off_pref > 0.05, (off_base, off_pref)
    # ... its cost is reported under its name, and the tracking stays within a millimetre
    assert "elbow_preference" in pref.term_costs and "elbow_preference" not in base.term_costs
    assert pref.phase_tracking["place"].position_max_m < 1e-3


def test_protocol_rejects_a_residual_that_does_not_fit() -> None:
    import pytest

    @dataclass(frozen=True)
    class Broken(ElbowPreference):
        def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
            res = super().evaluate(kin, jacobian=jacobian)
            return Residual(res.name, "cost", res.knots, res.r, res.J, res.weight, width=2)

    @dataclass(frozen=True)
    class BrokenBuilder(ElbowPreferenceBuilder):
        def build(self, inputs: TermInputs) -> list[Term]:
            return [Broken(self.joint, self.target, self.weight)]

    with pytest.raises(ValueError, match="elbow_preference"):
        _solve((*DEFAULT_BUILDERS, BrokenBuilder()))


def test_the_docs_show_this_example() -> None:
    here = Path(__file__).read_text()
    example = re.search(r"# --- docs example: begin\n(.*?)# --- docs example: end", here, re.S)
    assert example is not None
    page = (Path(__file__).parents[2] / "docs" / "optimizer.md").read_text()
    assert example.group(1).strip() in page
