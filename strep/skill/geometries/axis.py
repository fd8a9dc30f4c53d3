"""``axis``: a physical or functional axis of the target (e.g. a hinge).

Gamma_g = (o, a) (file keys ``origin``, ``direction``; the Target's ``point`` and
``direction``). Grounding: a RANSAC/PCA line through the lifted ``along`` pixels, its sign
from the first to the last, the origin pixel projected onto it. Transfer:
R_g^{s->d} = R(a^d, theta) R_min(a^s, a^d) (theta from the initial object positions about
the axis, :func:`strep.transfer.rules.axis_alignment`), P_g^s = I, with p_g^x the foot of
the initial object position on the axis (the origin's place along the line is arbitrary).
The moved object is a part on the fixture's joint: compliance is planned.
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
        # A point's place along the axis is arbitrary (an axis is a line, and the origin
        # pixel is as noisy as any cue): p_g is taken as the foot of the initial object
        # position on each line, so a cue moved along the line cannot shift the motion
        # along it; theta and R_sd do not depend on it.
        p_s = _foot(self.reference_point(src), a_s, inputs.p0_src)
        p_d = _foot(self.reference_point(dep), a_d, inputs.p0_dep)
        R_sd, _ = axis_alignment(a_s, a_d, p_s, p_d, inputs.p0_src, inputs.p0_dep)
        return target_transfer(T_src, R_sd, np.eye(3), p_s, p_d)


def _foot(point: np.ndarray, direction: np.ndarray, p0: np.ndarray) -> np.ndarray:
    """The foot of ``p0`` on the line through ``point`` along ``direction`` (world, m)."""
    import numpy as np

    a = np.asarray(direction, dtype=float)
    a = a / np.linalg.norm(a)
    o = np.asarray(point, dtype=float)
    return o + a * float(a @ (np.asarray(p0, dtype=float) - o))


register(Axis())
