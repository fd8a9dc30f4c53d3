"""Free objects sized to the chosen robot's jaws (``strep world --robot NAME``).

The world's objects are made for the Panda's 80 mm jaws (the sponge is 62 mm across its
short side, the apple 76 mm). An arm with narrower jaws but the Panda's reach (the UR5
of ``ur5_gripper.urdf``: a fixed 55 mm gap) sets ``world_object_scale`` k in its
description (55 / 80 for the UR5): the manipulated object of every table-top task (a
free object the gripper closes across) is then generated k times smaller, so it fills
the jaws as much as it fills the Panda's; the layout, the targets and the fixtures
(drawer, microwave: thin handles) keep their size. This is the world adapting to the
robot, not the compiler: the scene is rendered with the smaller object, so grounding,
tracking and the task checks all see it.

The object is scaled about its contact point below the body frame (body frame
``(0, 0, -rest_height)``): its bottom stays on the table and its frame stays where it was,
so the layout and the demonstration (body poses) are unchanged; every part's size and
offset, every grasp proposal (anchor, cue points, TCP position, width) and the sponge's
footprint in the task check's parameters scale with it.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np

from strep.world.bodies import Body, Part
from strep.world.tasks.base import GraspSpec, Layout, Task
from strep.world.tasks.tabletop import TabletopTask

#: task-check parameters that are lengths of the manipulated object
OBJECT_LENGTH_KEYS = ("sponge_footprint",)


def object_scale(robot: str) -> float:
    """The robot description's ``world_object_scale`` (1.0 unless its jaws are narrow)."""
    from strep.robots.description import load_description

    return float(load_description(robot).world_object_scale)


def _about(c: np.ndarray, p: np.ndarray, k: float) -> np.ndarray:
    """Points ``p`` (..., 3) scaled by ``k`` about the body-frame point ``c`` (3,)."""
    return c + k * (np.asarray(p, dtype=float) - c)


def scale_body(body: Body, k: float, c: np.ndarray) -> Body:
    """``body`` with every part's size and offset scaled by ``k`` about ``c`` (body frame)."""
    parts = []
    for p in body.parts:
        T = np.array(p.T_body_part, dtype=float)
        T[:3, 3] = _about(c, T[:3, 3], k)
        parts.append(Part(p.name, p.shape, tuple(k * s for s in p.size), p.texture, T))
    return dataclasses.replace(body, parts=tuple(parts))


def scale_grasp(g: GraspSpec, k: float, c: np.ndarray) -> GraspSpec:
    """A grasp proposal on the scaled object (body-frame points about ``c``, width x k)."""
    T = np.array(g.T_body_tcp, dtype=float)
    T[:3, 3] = _about(c, T[:3, 3], k)
    opening = g.opening if isinstance(g.opening, str) else _about(c, g.opening, k)
    return dataclasses.replace(
        g, anchor=_about(c, g.anchor, k), opening=opening, T_body_tcp=T, width=k * g.width
    )


def scale_layout(lay: Layout, k: float, c: np.ndarray) -> Layout:
    """``lay`` with its manipulated body (and its lengths among the task-check parameters)
    scaled by ``k`` about ``c``."""
    bodies = [scale_body(b, k, c) if b.name == lay.manipulated else b for b in lay.bodies]
    success = dict(lay.success)
    for key in OBJECT_LENGTH_KEYS:
        if key in success:
            success[key] = [k * float(v) for v in success[key]]
    return dataclasses.replace(lay, bodies=bodies, success=success)


class _ScaledObject:
    """Mixin: a table-top task whose manipulated object is ``object_scale`` times smaller."""

    object_scale: float
    rest_height: float

    def _contact(self) -> np.ndarray:
        return np.array([0.0, 0.0, -float(self.rest_height)])

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        lay = super().layout(variant, reuse=reuse, deploy=deploy)  # type: ignore[misc]
        return scale_layout(lay, self.object_scale, self._contact())

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        specs = super().grasps(layout, toward_camera)  # type: ignore[misc]
        return [scale_grasp(g, self.object_scale, self._contact()) for g in specs]


_SCALED: dict[type, type] = {}


def _scaled_class(cls: type) -> type:
    """The task class with the :class:`_ScaledObject` mixin in front (one per class)."""
    if cls not in _SCALED:
        _SCALED[cls] = type(f"{cls.__name__}ScaledObject", (_ScaledObject, cls), {})
    return _SCALED[cls]


def with_object_scale(spec: Task, k: float) -> Task:
    """``spec`` with its free manipulated object scaled by ``k`` (module docstring); the
    task itself when k = 1 or the task is not a table-top one (fixtures keep their size)."""
    if k == 1.0 or not isinstance(spec, TabletopTask):
        return spec
    out: Any = copy.copy(spec)
    out.__class__ = _scaled_class(type(spec))
    out.object_scale = float(k)
    return out
