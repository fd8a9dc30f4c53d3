"""Grounding: VLM pixels and boxes -> 3D target geometry, object frames, grasps (paper III.C).

Inputs are a :class:`~strep.scene.Scene` and the typed VLM cues of
:mod:`strep.skill.models`; outputs are world-frame numpy objects: a
:class:`~strep.geometry.target.Target` (Gamma_g), an :class:`ObjectFrame`
(T_world_obj, its cloud, its contact offset), a :class:`Registration`
(source -> deployment), and :class:`GraspCandidate` TCP poses. Segmentation and
image matching are seams with classical defaults (``box_depth``, ``sift``) and
optional learned backends (``sam2``, ``loftr``) registered where they import (on the
first look-up of a backend). The names below are imported from their submodules on first
use.
Bad cues raise :class:`GroundingError` (a ``StrepInputError``, exit 2) naming the cue.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name -> the submodule that defines it. Imported on first use (PEP 562), so a
#: caller that needs one submodule (a recompile reads the occupancy class only) does not
#: pay for OpenCV, PIL and the registration code of the others.
_EXPORTS = {
    "GroundingError": "errors",
    "ObjectFrame": "frames",
    "deployment_object_frame": "frames",
    "object_frame": "frames",
    "GraspCandidate": "grasps",
    "grasp_candidates": "grasps",
    "lift_pixel": "lift",
    "Matcher": "match",
    "SiftMatcher": "match",
    "get_matcher": "match",
    "register_matcher": "match",
    "draw_overlay": "overlay",
    "Registration": "register",
    "register_masks": "register",
    "register_object": "register",
    "BoxDepthSegmenter": "segment",
    "Segmenter": "segment",
    "get_segmenter": "segment",
    "register_segmenter": "segment",
    "segment_object": "segment",
    "estimate_table_plane": "table",
    "ground_deployment_target": "targets",
    "ground_target": "targets",
    "ground_target_pair": "targets",
}

if TYPE_CHECKING:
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
    from strep.grounding.targets import (
        ground_deployment_target,
        ground_target,
        ground_target_pair,
    )


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'strep.grounding' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"strep.grounding.{module}"), name)
    globals()[name] = value
    return value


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
