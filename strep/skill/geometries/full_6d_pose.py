"""``full_6D_pose``: a complete target frame, when nothing simpler suffices.

Gamma_g = T_g (file key ``pose``). Grounding: the target is segmented (box, + point if
given); its frame has the cloud centroid as origin and world-parallel axes. In a deployment
scene the source frame is carried over by registration, T_g^d = T_dep_src T_g^s. Transfer:
T-hat^d(t) = T_g^d (T_g^s)^-1 T^s(t). Its direction (``reference: target``) is the frame's
z axis.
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


class Full6DPose(GeometryType):
    name = "full_6D_pose"
    order = 50
    meaning = "a complete target frame (position and orientation), when nothing simpler suffices"
    cue_prompt = "the `box` alone"
    fields: ClassVar[dict[str, str]] = {"pose": "pose"}
    cues = ()
    directional = True

    def ground(self, scene: Scene, cue: TargetCue, *, segmenter: Any) -> Target:
        from strep.grounding.targets import ground_frame

        return ground_frame(scene, self.name, cue, segmenter=segmenter)

    def ground_pair(
        self,
        src_scene: Scene,
        src_cue: TargetCue,
        dep_scene: Scene,
        dep_cue: TargetCue,
        *,
        segmenter: Any,
        matcher: Any,
    ) -> tuple[Target, Target]:
        from strep.grounding.targets import ground_frame_pair

        return ground_frame_pair(
            src_scene, src_cue, dep_scene, dep_cue, self.name, segmenter=segmenter, matcher=matcher
        )

    def ground_deployment(
        self,
        src_scene: Scene,
        src_cue: TargetCue,
        dep_scene: Scene,
        dep_cue: TargetCue,
        *,
        segmenter: Any,
        matcher: Any,
    ) -> Target:
        pair = self.ground_pair(
            src_scene, src_cue, dep_scene, dep_cue, segmenter=segmenter, matcher=matcher
        )
        return pair[1]

    def transfer(
        self, T_src: np.ndarray, src: Target, dep: Target, inputs: TransferInputs
    ) -> np.ndarray:
        from strep.geometry.se3 import invert
        from strep.transfer.rules import need

        Tg_s = need(src, "pose", "source")
        Tg_d = need(dep, "pose", "deployment")
        return Tg_d @ invert(Tg_s) @ T_src  # T_hat = T_g^d (T_g^s)^-1 T^s(t)

    def draw(self, pen: TargetPen, target: Target) -> None:
        if target.pose is not None:
            pen.triad(target.pose, 0.08, thickness=2)


register(Full6DPose())
