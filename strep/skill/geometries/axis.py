"""``axis``: a physical or functional axis of the target (e.g. a hinge).

Gamma_g = (o, a) (file keys ``origin``, ``direction``; the Target's ``point`` and
``direction``). Grounding: a RANSAC/PCA line through the lifted ``along`` pixels, its sign
from the first to the last, the origin pixel projected onto it. Transfer:
R_g^{s->d} = R(a^d, theta) R_min(a^s, a^d) (theta from the initial object positions about
the axis, :func:`strep.transfer.rules.axis_alignment`), P_g^s = I. The moved object is a
part on the fixture's joint: compliance is planned.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from strep.errors import StrepInputError
from strep.skill.geometries.base import GeometryType, TransferInputs, register

if TYPE_CHECKING:
    import numpy as np

    from strep.geometry.target import Target
    from strep.scene import Scene
    from strep.skill.models import TargetCue


class Axis(GeometryType):
    name = "axis"
    order = 30
    meaning = (
        "a physical or functional axis of the target, for motion about or along it (e.g. a hinge)"
    )
    cue_prompt = (
        "`axis: {along: [[u, v], ...], origin: [u, v]}`, at least 2 pixels along "
        "the axis (its direction runs from the first to the last) and a pixel at its origin"
    )
    fields: ClassVar[dict[str, str]] = {"point": "origin", "direction": "direction"}
    cues = ("axis",)
    directional = True
    articulated = True

    def ground(self, scene: Scene, cue: TargetCue, *, segmenter: Any) -> Target:
        from strep.grounding.targets import ground_axis

        return ground_axis(scene, self.name, cue)

    def transfer(
        self, T_src: np.ndarray, src: Target, dep: Target, inputs: TransferInputs
    ) -> np.ndarray:
        import numpy as np

        from strep.transfer.rules import axis_alignment, need, target_transfer

        if inputs.p0_src is None or inputs.p0_dep is None:
            raise StrepInputError("the axis rule needs the initial object positions p0_src, p0_dep")
        a_s = need(src, "direction", "source")
        a_d = need(dep, "direction", "deployment")
        p_s, p_d = self.reference_point(src), self.reference_point(dep)
        R_sd, _ = axis_alignment(a_s, a_d, p_s, p_d, inputs.p0_src, inputs.p0_dep)
        return target_transfer(T_src, R_sd, np.eye(3), p_s, p_d)


register(Axis())
