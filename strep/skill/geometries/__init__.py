"""The target-geometry registry: one module per geometry type g (paper Sec. III.B-D).

Each module (``point``, ``point_normal``, ``axis``, ``plane``, ``full_6d_pose``) defines
one :class:`GeometryType` and registers it; every module of this package is imported, so
a new geometry is one new file. Their ``order`` is the order of the schema's enum and the
prompts' vocabulary. The vocabulary (:data:`strep.vocab.Geometry`), the JSON
Schemas, the rules, the prompts, grounding, transfer and the overlays read the registry.
How to add a geometry: ``docs/skill-format.md`` (the worked example is
``tests/skill/test_toy_geometry.py``).
"""

from __future__ import annotations

import importlib
import pkgutil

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

#: The bundled geometry modules: every module of this package but ``base``, each of which
#: registers its geometry on import (their ``order`` fixes the schema's enum order).
BUNDLED = tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name != "base"))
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
