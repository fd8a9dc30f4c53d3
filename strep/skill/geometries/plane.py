"""``plane``: an extended interaction surface on which the motion happens.

Gamma_g = (p_g, n_g) (file keys ``point``, ``normal``). Grounding: the robust plane over
the surface pixels' region; p is the plane point nearest the region's centroid. Transfer:
R_g^{s->d} = R_min(n^s, n^d), P_g^s = I - n^s n^s^T, and the object origin is kept at its
contact offset h above the deployment plane, minus the press depth (SPEC section 5), so the
contact face, not the centroid, lies on the plane. The held object touches the surface:
plan checks press it in and do not count the surface as an obstacle.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

from strep.skill.geometries.base import GeometryType, TransferInputs, register

if TYPE_CHECKING:
    import numpy as np

    from strep.geometry.target import Target
    from strep.grounding.overlay import TargetPen
    from strep.scene import Scene
    from strep.skill.models import TargetCue


class Plane(GeometryType):
    name = "plane"
    order = 40
    meaning = "an extended interaction surface (a plane) on which the motion happens"
    cue_prompt = "`surface: [[u, v], ...]`, at least 3 pixels spread over the interaction surface"
    fields: ClassVar[dict[str, str]] = {"point": "point", "normal": "normal"}
    cues = ("surface",)
    directional = True
    surface_contact = True
    surface_in_box = False  # the wiped surface extends beyond the box of the mark on it

    def ground(self, scene: Scene, cue: TargetCue, *, segmenter: Any) -> Target:
        from strep.grounding.targets import ground_surface

        return ground_surface(scene, self.name, cue, anchor_cue=False)

    def transfer(
        self, T_src: np.ndarray, src: Target, dep: Target, inputs: TransferInputs
    ) -> np.ndarray:
        import numpy as np

        from strep.geometry.se3 import R_min
        from strep.transfer.rules import need, target_transfer, unit

        n_s = unit(need(src, "normal", "source"))
        n_d = unit(need(dep, "normal", "deployment"))
        P = np.eye(3) - np.outer(n_s, n_s)  # P_plane^s = I - n^s n^s^T
        offset = (float(inputs.contact_offset_m) - float(inputs.press_depth_m)) * n_d
        p_s, p_d = self.reference_point(src), self.reference_point(dep)
        return target_transfer(T_src, R_min(n_s, n_d), P, p_s, p_d, offset_dep=offset)

    def draw(self, pen: TargetPen, target: Target) -> None:
        super().draw(pen, target)
        if target.normal is not None:
            pen.plane_patch(self.reference_point(target), target.normal, half_size=0.08)


register(Plane())
