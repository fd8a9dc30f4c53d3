"""The skill vocabulary: one set of enums shared by models, JSON Schema and prompts.

Every word a skill file, a VLM reply or a prompt may use for the structured task
representation is defined here once (paper Sec. III.B). The geometry types g are not an
enum here: each is a module of the registry :mod:`strep.skill.geometries`, and
:data:`Geometry` validates and documents the names registered there.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any


class _GeometryName:
    """Pydantic hooks of :data:`Geometry`: a name registered in :mod:`strep.skill.geometries`.

    Validated against the registry when a file is read (a geometry registered later, e.g.
    by a plug-in or a test, is accepted from then on); its JSON Schema is the enum of the
    registered names, in registration order (``strep schema``).
    """

    @classmethod
    def __get_pydantic_core_schema__(cls, source: Any, handler: Any) -> Any:
        from pydantic_core import core_schema

        return core_schema.no_info_plain_validator_function(
            _registered_geometry,
            ref="Geometry",
            json_schema_input_schema=core_schema.str_schema(),
        )

    @classmethod
    def __get_pydantic_json_schema__(cls, schema: Any, handler: Any) -> Any:
        from strep.skill.geometries import names

        json_schema = handler(schema)
        definition = handler.resolve_ref_schema(json_schema)
        definition.clear()
        definition.update(
            description=GEOMETRY_DESCRIPTION, enum=list(names()), title="Geometry", type="string"
        )
        return json_schema


#: What the schema says about g.
GEOMETRY_DESCRIPTION = (
    "Target geometry type g: the minimal structure the task needs (paper Sec. III.B)."
)


def _registered_geometry(value: Any) -> str:
    from pydantic_core import PydanticCustomError

    from strep.skill.geometries import is_registered, names

    if isinstance(value, str) and is_registered(value):
        return value
    *head, last = (repr(n) for n in names())
    expected = f"{', '.join(head)} or {last}" if head else last
    raise PydanticCustomError("enum", "Input should be {expected}", {"expected": expected})


#: Target geometry type g, the name of a registered geometry (``strep.skill.geometries``:
#: point, point_normal, axis, plane, full_6D_pose and any registered later). A plain str.
Geometry = Annotated[str, _GeometryName]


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
