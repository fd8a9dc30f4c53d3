"""``point_normal``: a localized target position and its surface normal.

Gamma_g = (p_g, n_g) (file keys ``point``, ``normal``). Grounding: a robust plane over the
surface pixels' region gives n (toward the camera); p is the lifted ``point`` cue if one is
given, else the region's centroid, on that plane. Transfer: R_g^{s->d} = R_min(n^s, n^d),
P_g^s = I.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from strep.skill.geometries.base import GeometryType, TransferInputs, register

if TYPE_CHECKING:
    import numpy as np

    from strep.geometry.target import Target
    from strep.scene import Scene
    from strep.skill.models import TargetCue


class PointNormal(GeometryType):
    name = "point_normal"
    order = 20
    meaning = (
        "a localized target position and its surface normal "
        "(e.g. placing something upright on a surface)"
    )
    cue_prompt = (
        "`surface: [[u, v], ...]`, at least 3 pixels spread over the "
        "target surface around the target position"
    )
    fields: ClassVar[dict[str, str]] = {"point": "point", "normal": "normal"}
    cues = ("surface",)
    directional = True
    surface_in_box = True

    def ground(self, scene: Scene, cue: TargetCue, *, segmenter: Any) -> Target:
        from strep.grounding.targets import ground_surface

        return ground_surface(scene, self.name, cue, anchor_cue=True)

    def transfer(
        self, T_src: np.ndarray, src: Target, dep: Target, inputs: TransferInputs
    ) -> np.ndarray:
        import numpy as np

        from strep.geometry.se3 import R_min
        from strep.transfer.rules import need, target_transfer

        n_s = need(src, "normal", "source")
        n_d = need(dep, "normal", "deployment")
        return target_transfer(
            T_src, R_min(n_s, n_d), np.eye(3), self.reference_point(src), self.reference_point(dep)
        )


register(PointNormal())
