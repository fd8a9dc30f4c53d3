"""The scene-collision term (:mod:`strep.optimize.scene_collision`) on the term protocol.

A thin adapter: :class:`SceneTerm` forwards ``evaluate`` and ``violations`` to the
:class:`~strep.optimize.scene_collision.SceneClearance` it wraps and marks its rows as a
hinge; :class:`SceneBuilder` makes it when compile grounded an occupancy and
``terms.scene`` enables it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from strep.optimize.kinematics import TrajectoryKinematics
from strep.optimize.protocol import Residual, Term, TermInputs, TermLayout
from strep.optimize.settings import OptimizerSettings, TermKind

if TYPE_CHECKING:
    from strep.optimize.scene_collision import SceneClearance


@dataclass(frozen=True)
class SceneTerm:
    """The scene-collision hinge of one grasp candidate (``clearance``)."""

    clearance: SceneClearance

    @property
    def name(self) -> str:
        return self.clearance.name

    @property
    def kind(self) -> TermKind:
        return self.clearance.kind

    def evaluate(self, kin: TrajectoryKinematics, *, jacobian: bool = True) -> Residual:
        res = self.clearance.evaluate(kin, jacobian=jacobian)
        return res if res.hinge else dataclasses.replace(res, hinge=True)

    def violations(self, kin: TrajectoryKinematics) -> list[str]:
        return self.clearance.violations(kin)


class SceneBuilder:
    """The scene term, when there is an occupancy and ``terms.scene`` is on and weighted."""

    def layout(self, settings: OptimizerSettings, n_knots: int) -> TermLayout:
        sc = settings.terms.scene
        if not (sc.enabled and sc.weight > 0):
            return TermLayout()
        from strep.optimize.terms import near_layout

        return near_layout("scene", sc, n_knots)  # empty slots when there is no occupancy

    def build(self, inputs: TermInputs) -> list[Term]:
        sc = inputs.settings.terms.scene
        if inputs.occupancy is None or not (sc.enabled and sc.weight > 0):
            return []
        from strep.optimize.scene_collision import scene_clearance, surface_points

        clearance = scene_clearance(
            inputs.occupancy,
            inputs.spheres,
            surface_points(inputs.robot),
            T_ref=inputs.reference.T_world_obj[inputs.schedule.sample_index],
            T_tcp_obj=inputs.T_tcp_obj,
            points_obj=inputs.object_points_obj,
            settings=inputs.settings,
        )
        return [SceneTerm(clearance)]
