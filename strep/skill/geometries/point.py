"""``point``: a target position; target-relative orientation is irrelevant.

Gamma_g = p_g (file key ``point``). Grounding: the target pixel back-projected. Transfer:
R_g^{s->d} = I, P_g^s = I, so p-hat^d(t) = p_g^d + (p^s(t) - p_g^s).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from strep.skill.geometries.base import GeometryType, TransferInputs, register

if TYPE_CHECKING:
    import numpy as np

    from strep.geometry.target import Target
    from strep.scene import Scene
    from strep.skill.models import TargetCue


class Point(GeometryType):
    name = "point"
    order = 10
    meaning = "a target position; target-relative orientation is irrelevant"
    cue_prompt = "`point: [u, v]`, the target position"
    fields: ClassVar[dict[str, str]] = {"point": "point"}
    cues = ("point",)
    directional = False

    def ground(self, scene: Scene, cue: TargetCue, *, segmenter: Any) -> Target:
        from strep.grounding.targets import ground_point

        return ground_point(scene, self.name, cue)

    def transfer(
        self, T_src: np.ndarray, src: Target, dep: Target, inputs: TransferInputs
    ) -> np.ndarray:
        import numpy as np

        from strep.transfer.rules import target_transfer

        I3 = np.eye(3)
        return target_transfer(T_src, I3, I3, self.reference_point(src), self.reference_point(dep))


register(Point())
