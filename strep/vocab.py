"""The skill vocabulary: one set of enums shared by models, JSON Schema and prompts.

Every word a skill file, a VLM reply or a prompt may use for the structured task
representation is defined here once (paper Sec. III.B).
"""

from __future__ import annotations

from enum import StrEnum


class Geometry(StrEnum):
    """Target geometry type g: the minimal structure the task needs (paper Sec. III.B)."""

    point = "point"
    point_normal = "point_normal"
    axis = "axis"
    plane = "plane"
    full_6D_pose = "full_6D_pose"


class MotionSource(StrEnum):
    """Motion source m_k of a phase."""

    retain_video = "retain_video"
    transition = "transition"


class Reference(StrEnum):
    """Reference r_k of a retain_video phase."""

    phase_initial = "phase_initial"
    target = "target"


class OrientationMode(StrEnum):
    """Orientation mode o_k of a phase."""

    free = "free"
    axis_constrained = "axis_constrained"
    full_tracking = "full_tracking"


class AxisReference(StrEnum):
    """Where the world reference direction v of an axis constraint comes from."""

    target = "target"
    phase_entry = "phase_entry"
    world = "world"


class Relation(StrEnum):
    """Required relation between the controlled object axis R_O e and v."""

    aligned = "aligned"
    anti_aligned = "anti_aligned"
    perpendicular = "perpendicular"


class ResidualPolicy(StrEnum):
    """rho_k: what happens to the rotation about the constrained axis."""

    free = "free"
    fixed_from_video = "fixed_from_video"


class Pointing(StrEnum):
    """Grasp approach direction z_i: down in the world or inward along the surface normal."""

    down = "down"
    inward = "inward"


class OpeningCue(StrEnum):
    """How a grasp proposal specifies the jaw opening direction y_i."""

    normal = "normal"
    pixels = "pixels"


#: Geometry types whose target carries a direction (normal or axis).
DIRECTIONAL_GEOMETRIES = frozenset(
    {Geometry.point_normal, Geometry.axis, Geometry.plane, Geometry.full_6D_pose}
)
