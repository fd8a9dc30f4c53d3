"""Grounding: VLM pixels and boxes -> 3D target geometry, object frames, grasps (paper III.C).

Inputs are a :class:`~strep.scene.Scene` and the typed VLM cues of
:mod:`strep.skill.models`; outputs are world-frame numpy objects: a
:class:`~strep.geometry.target.Target` (Gamma_g), an :class:`ObjectFrame`
(T_world_obj, its cloud, its contact offset), a :class:`Registration`
(source -> deployment), and :class:`GraspCandidate` TCP poses. Segmentation and
image matching are seams with classical defaults (``box_depth``, ``sift``) and
optional learned backends (``sam2``, ``loftr``) registered where they import.
Bad cues raise :class:`GroundingError` (a ``StrepInputError``, exit 2) naming the cue.
"""

import contextlib

from strep.grounding.errors import GroundingError
from strep.grounding.frames import ObjectFrame, deployment_object_frame, object_frame
from strep.grounding.grasps import GraspCandidate, grasp_candidates
from strep.grounding.lift import lift_pixel
from strep.grounding.match import Matcher, SiftMatcher, get_matcher, register_matcher
from strep.grounding.overlay import draw_overlay
from strep.grounding.register import Registration, register_masks, register_object
from strep.grounding.segment import (
    BoxDepthSegmenter,
    Segmenter,
    get_segmenter,
    register_segmenter,
    segment_object,
)
from strep.grounding.table import estimate_table_plane
from strep.grounding.targets import ground_deployment_target, ground_target, ground_target_pair

# optional learned backends (qpsolvers-style): registered only where they import
with contextlib.suppress(ImportError):
    from strep.grounding import segment_sam2 as _segment_sam2  # noqa: F401
with contextlib.suppress(ImportError):
    from strep.grounding import match_loftr as _match_loftr  # noqa: F401

__all__ = [
    "BoxDepthSegmenter",
    "GraspCandidate",
    "GroundingError",
    "Matcher",
    "ObjectFrame",
    "Registration",
    "Segmenter",
    "SiftMatcher",
    "deployment_object_frame",
    "draw_overlay",
    "estimate_table_plane",
    "get_matcher",
    "get_segmenter",
    "grasp_candidates",
    "ground_deployment_target",
    "ground_target",
    "ground_target_pair",
    "lift_pixel",
    "object_frame",
    "register_masks",
    "register_matcher",
    "register_object",
    "register_segmenter",
    "segment_object",
]
