"""The target-geometry registry: one module per geometry type g (paper Sec. III.B-D).

Each module (``point``, ``point_normal``, ``axis``, ``plane``, ``full_6d_pose``) defines
one :class:`GeometryType` and registers it; the order here is the order of the schema's
enum and the prompts' vocabulary. The vocabulary (:data:`strep.vocab.Geometry`), the JSON
Schemas, the rules, the prompts, grounding, transfer and the overlays read the registry.
How to add a geometry: ``docs/skill-format.md`` (the worked example is
``tests/skill/test_toy_geometry.py``).
"""

from __future__ import annotations

import importlib

from strep.skill.geometries.base import (
    TARGET_CUES,
    TARGET_FIELDS,
    TARGET_KEYS,
    GeometryType,
    TransferInputs,
    get,
    is_registered,
    names,
    register,
    registered,
    unregister,
)

#: The bundled geometry modules, in schema order; each registers its geometry on import.
BUNDLED = ("point", "point_normal", "axis", "plane", "full_6d_pose")
for _module in BUNDLED:
    importlib.import_module(f"{__name__}.{_module}")

__all__ = [
    "BUNDLED",
    "TARGET_CUES",
    "TARGET_FIELDS",
    "TARGET_KEYS",
    "GeometryType",
    "TransferInputs",
    "get",
    "is_registered",
    "names",
    "register",
    "registered",
    "unregister",
]
