"""The target-geometry type protocol and its registry (paper Sec. III.B-D).

A geometry type g is one subclass of :class:`GeometryType`, registered once with
:func:`register`. It owns everything the pipeline knows about g:

* its **fields**: which :class:`~strep.geometry.target.Target` arrays Gamma_g holds and
  under which key of ``source.target`` / a binding's ``target`` each is written (the key
  vocabulary of :class:`~strep.skill.models.TargetGeometry`: point, normal, origin,
  direction, pose);
* its **rule checks**: the target keys and the VLM grounding cues it needs (the cue
  vocabulary of :class:`~strep.skill.models.TargetCue`: point, surface, axis; the box is
  always there), whether it has a direction for ``reference: target``;
* its **grounding** C_g: VLM cues + RGB-D -> Gamma_g (:meth:`GeometryType.ground`, and
  :meth:`GeometryType.ground_deployment` where the deployment target depends on the source);
* its **transfer rule**: T^s(t) -> T-hat^d(t) (:meth:`GeometryType.transfer`);
* its **prompt vocabulary**: what the word means and how the target cues are asked for;
* its **overlay** drawing; and the traits plan checks read (surface contact, articulation).

Everything else dispatches through :func:`get`; nothing outside the geometry modules names
a geometry. Class attributes are plain data, so ``strep validate`` reads them without
importing numpy; the methods import their maths where they run.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from strep.errors import StrepInputError

if TYPE_CHECKING:
    import numpy as np

    from strep.geometry.target import Target
    from strep.grounding.overlay import TargetPen
    from strep.scene import Scene
    from strep.skill.models import TargetCue, TargetGeometry

#: Target arrays a geometry may hold (``Target`` attributes) and their shapes.
TARGET_FIELDS: dict[str, tuple[int, ...]] = {
    "point": (3,),
    "normal": (3,),
    "direction": (3,),
    "pose": (4, 4),
}
#: Keys of a file's target (``TargetGeometry``), in file order.
TARGET_KEYS = ("point", "normal", "origin", "direction", "pose")
#: Target cues of a VLM grounding besides the box (``TargetCue``).
TARGET_CUES = ("point", "surface", "axis")
#: Target fields that are unit vectors (normalised when read, zero rejected).
_UNIT_FIELDS = ("normal", "direction")


@dataclass(frozen=True)
class TransferInputs:
    """What a transfer rule may need beyond the two targets.

    ``p0_src`` / ``p0_dep`` (3,): initial object positions p_0^s, p_0^d (world, m);
    ``contact_offset_m`` h: the object origin's height above its lowest point along the
    target normal; ``press_depth_m``: how far a surface contact presses in (m).
    """

    p0_src: np.ndarray | None = None
    p0_dep: np.ndarray | None = None
    contact_offset_m: float = 0.0
    press_depth_m: float = 0.0


class GeometryType:
    """One target geometry type g. Subclass, set the class attributes, override
    :meth:`ground` and :meth:`transfer` (and what else differs), then :func:`register`."""

    #: g as files, replies and prompts write it.
    name: ClassVar[str]
    #: Position in the schema's enum and the prompts' vocabulary (ties: registration order).
    order: ClassVar[int] = 100
    #: What g means, as the source prompt's vocabulary explains it.
    meaning: ClassVar[str]
    #: How the prompts ask for the target cues of g.
    cue_prompt: ClassVar[str]
    #: Target attribute -> key of the file's target (``TargetGeometry``), in file order.
    fields: ClassVar[dict[str, str]]
    #: Target cues of a VLM grounding the geometry needs (beside the box).
    cues: ClassVar[tuple[str, ...]]
    #: The target has a direction v (for an axis constraint with ``reference: target``).
    directional: ClassVar[bool]
    #: The held object is kept on the target surface (point, normal): its press depth is
    #: planned and the surface is not an obstacle.
    surface_contact: ClassVar[bool] = False
    #: The moved object is a part on a fixture's joint (compliance is planned).
    articulated: ClassVar[bool] = False
    #: Its ``surface`` cue pixels lie on the target itself, so inside (or near) the target's
    #: box; a reply whose pixels do not is re-asked (``strep.vlm.validation``).
    surface_in_box: ClassVar[bool] = False

    # ------------------------------------------------------------------ fields

    @property
    def target_keys(self) -> tuple[str, ...]:
        """Keys of ``source.target`` / a binding's ``target`` (SPEC section 5)."""
        return tuple(self.fields.values())

    def target_from_file(self, model: TargetGeometry) -> Target:
        """Gamma_g from the file model; a key g needs but lacks is a StrepInputError."""
        import numpy as np

        from strep.geometry.target import Target, pose_to_matrix

        need = self.target_keys
        lacking = [k for k in need if getattr(model, k) is None]
        if lacking:
            raise StrepInputError(
                f"target geometry of kind {self.name} needs {', '.join(need)}; missing: "
                f"{', '.join(lacking)}"
            )
        arrays: dict[str, Any] = {}
        for field_name, key in self.fields.items():
            value = getattr(model, key)
            if field_name == "pose":
                arrays[field_name] = pose_to_matrix(value)
                continue
            v = np.asarray(value, dtype=float)
            if field_name in _UNIT_FIELDS:
                if not np.linalg.norm(v) > 0:
                    raise StrepInputError(f"target geometry '{key}' is the zero vector")
                v = v / np.linalg.norm(v)
            arrays[field_name] = v
        return Target(self.name, **arrays)

    def target_to_file(self, target: Target) -> TargetGeometry:
        """The file model of Gamma_g (vectors rounded to 1e-9 for stable files)."""
        from strep.geometry.target import matrix_to_pose
        from strep.skill.models import TargetGeometry

        keys: dict[str, Any] = {}
        for field_name, key in self.fields.items():
            value = getattr(target, field_name)
            if value is None:
                raise StrepInputError(f"{self.name} target has no '{field_name}'")
            if field_name == "pose":
                keys[key] = matrix_to_pose(value)
            else:
                keys[key] = [round(float(x), 9) for x in value]
        return TargetGeometry(**keys)

    def reference_point(self, target: Target) -> np.ndarray:
        """p_g^x: the target position (plane point, axis origin, frame origin)."""
        import numpy as np

        if target.point is not None:
            return target.point
        if target.pose is not None:
            return np.asarray(target.pose[:3, 3], dtype=float)
        raise StrepInputError(f"{self.name} target has no reference point")

    def direction(self, target: Target) -> np.ndarray | None:
        """v of ``reference: target``: the normal, else the axis direction, else the frame's
        z axis; None for a geometry without a direction."""
        import numpy as np

        if not self.directional:
            return None
        if target.normal is not None:
            return target.normal
        if target.direction is not None:
            return target.direction
        if target.pose is not None:
            return np.asarray(target.pose[:3, 2], dtype=float)
        return None

    # ------------------------------------------------------------------ grounding

    def ground(self, scene: Scene, cue: TargetCue, *, segmenter: Any) -> Target:
        """C_g: Gamma_g of one scene (world frame) from the VLM target cue."""
        raise NotImplementedError(f"geometry {self.name} has no grounding")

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
        """(Gamma_g^s, Gamma_g^d); by default each grounded in its own scene."""
        return (
            self.ground(src_scene, src_cue, segmenter=segmenter),
            self.ground(dep_scene, dep_cue, segmenter=segmenter),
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
        """Gamma_g^d; by default grounded in the deployment scene alone (a geometry whose
        deployment target depends on the source, like a registered frame, overrides it)."""
        return self.ground(dep_scene, dep_cue, segmenter=segmenter)

    # ------------------------------------------------------------------ transfer

    def transfer(
        self, T_src: np.ndarray, src: Target, dep: Target, inputs: TransferInputs
    ) -> np.ndarray:
        """T-hat^d(t) (M, 4, 4) of a ``reference: target`` phase from T^s(t) (M, 4, 4)."""
        raise NotImplementedError(f"geometry {self.name} has no transfer rule")

    # ------------------------------------------------------------------ overlay

    def draw(self, pen: TargetPen, target: Target) -> None:
        """Draw Gamma_g: its reference point, normal arrow and axis line where it has them."""
        p = self.reference_point(target)
        pen.point(p)
        if target.normal is not None:
            pen.arrow(p, p + 0.08 * target.normal)
        if target.direction is not None:
            pen.line(p - 0.15 * target.direction, p + 0.15 * target.direction)
            pen.arrow(p, p + 0.08 * target.direction)


_REGISTRY: dict[str, GeometryType] = {}


def register(geometry: GeometryType) -> GeometryType:
    """Add ``geometry`` to the registry (schema, rules, prompts, grounding, transfer).

    Its fields and cues must come from the file and reply vocabularies above. Registering
    a name again replaces the entry (a reloaded module). Returns ``geometry``.
    """
    bad = [f for f in geometry.fields if f not in TARGET_FIELDS]
    bad += [k for k in geometry.fields.values() if k not in TARGET_KEYS]
    bad += [c for c in geometry.cues if c not in TARGET_CUES]
    if bad:
        raise ValueError(f"geometry {geometry.name}: unknown fields, keys or cues {bad}")
    _REGISTRY[geometry.name] = geometry
    return geometry


def unregister(name: str) -> None:
    """Remove a registered geometry (tests registering a toy clean up with it)."""
    _REGISTRY.pop(name, None)


def get(name: str) -> GeometryType:
    """The registered geometry ``name``; a StrepInputError naming the known ones otherwise."""
    try:
        return _REGISTRY[str(name)]
    except KeyError:
        raise StrepInputError(
            f"unknown target geometry {name!r}; known: {', '.join(names())}"
        ) from None


def is_registered(name: str) -> bool:
    return name in _REGISTRY


def registered() -> Iterator[GeometryType]:
    """The registered geometries by ``order``, then registration order."""
    yield from sorted(_REGISTRY.values(), key=lambda g: g.order)


def names() -> tuple[str, ...]:
    """Registered geometry names, in schema order (see :func:`registered`)."""
    return tuple(g.name for g in registered())
