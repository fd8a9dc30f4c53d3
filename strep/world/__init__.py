"""The synthetic world: the paper's six tasks as rendered RGB-D scenes, generated-video
motion as 3D flow, and recorded (oracle) VLM replies.

``generate_case(task, out_dir, ...)`` writes a source scene (with ``flow.npz``, video
keyframes and ``vlm/source.json``), a deployment scene (with ``vlm/deploy.json`` and
``vlm/grasps.json``) and ``truth.json`` beside them; ``load_truth`` reads the truth back
as typed models. Everything downstream (acquire, adapt, compile, bench) runs on it.
"""

from strep.world.case import (
    ALL_TASKS,
    NEW_TASKS,
    REUSES,
    TASKS,
    WorldCase,
    WorldNoise,
    generate_case,
    world_noise,
)
from strep.world.flow import FlowNoise
from strep.world.truth import WorldTruth, load_truth

__all__ = [
    "ALL_TASKS",
    "NEW_TASKS",
    "REUSES",
    "TASKS",
    "FlowNoise",
    "WorldCase",
    "WorldNoise",
    "WorldTruth",
    "generate_case",
    "load_truth",
    "world_noise",
]
