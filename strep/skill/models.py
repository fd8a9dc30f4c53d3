"""Typed models of the skill file, the deployment binding and the VLM replies.

These pydantic models are the boundary of the pipeline (SPEC sections 5 and 6): YAML
and JSON are validated into them before anything uses them, and ``schemas/`` is
generated from them. Vectors are plain lists in files and become numpy arrays inside
the maths modules. Frames: every vector and pose is in the world frame
(``panda_link0``, z up) unless its docstring says otherwise; ``object_axis`` is in the
object frame of SPEC section 2.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from strep.vocab import (
    AxisReference,
    Geometry,
    MotionSource,
    OrientationMode,
    Pointing,
    Reference,
    Relation,
    ResidualPolicy,
)

#: Current skill file-format version (the integer ``strep:`` key).
FORMAT_VERSION = 1

# Fixed-length lists rather than tuples: tuples become ``prefixItems`` in JSON Schema,
# which editors' YAML language servers handle badly.
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Quat = Annotated[list[float], Field(min_length=4, max_length=4)]
Pixel = Annotated[
    list[int], Field(min_length=2, max_length=2, description="[u, v] = [column, row]")
]
Box = Annotated[
    list[int], Field(min_length=4, max_length=4, description="[u0, v0, u1, v1], inclusive")
]
FrameWindow = Annotated[
    list[int],
    Field(min_length=2, max_length=2, description="[first, last] source frame, inclusive"),
]


class StrictModel(BaseModel):
    """Base of every boundary model: unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=False, use_enum_values=False)


class Pose(StrictModel):
    """A rigid transform: position in metres, quaternion [x, y, z, w] (scalar last)."""

    position: Vec3
    quaternion: Quat


class AxisConstraint(StrictModel):
    """A_k: the controlled object axis e, its world reference direction v, and their relation."""

    object_axis: Vec3 = Field(description="e, a unit vector in the object frame")
    reference: AxisReference
    direction: Vec3 | None = Field(
        default=None, description="v as a world vector; only for reference: world"
    )
    relation: Relation = Relation.aligned


class OrientationPolicy(StrictModel):
    """c_k = (o_k, A_k, rho_k): the phase's orientation requirement."""

    mode: OrientationMode
    axis: AxisConstraint | None = None
    residual: ResidualPolicy | None = None


class Phase(StrictModel):
    """psi_k = (w_k, m_k, r_k) plus its orientation policy c_k."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$")
    frames: FrameWindow
    motion: MotionSource
    reference: Reference | None = None
    orientation: OrientationPolicy | None = None


class TargetGeometry(StrictModel):
    """Gamma_g: the reconstructed target geometry; which keys are present depends on g.

    point -> point; point_normal and plane -> point, normal; axis -> origin, direction;
    full_6D_pose -> pose. Metres, world frame.
    """

    point: Vec3 | None = None
    normal: Vec3 | None = None
    origin: Vec3 | None = None
    direction: Vec3 | None = None
    pose: Pose | None = None


class SkillObjects(StrictModel):
    manipulated: str = Field(min_length=1)
    target: str = Field(min_length=1)


class SourceRecord(StrictModel):
    """What acquisition reconstructed in the source scene (Gamma_g^s, T^s(0)) and file hashes."""

    target: TargetGeometry
    object_pose: Pose
    files: dict[str, str] = Field(default_factory=dict, description="relative path -> sha256 hex")


class Provenance(StrictModel):
    created: str | None = None
    vlm: str | None = None
    prompts: dict[str, str] = Field(default_factory=dict)
    video: str | None = None


class Skill(StrictModel):
    """A skill file (``skill.yaml``): the structured task representation phi^s."""

    strep: int = Field(description="file-format version")
    name: str = Field(min_length=1, pattern=r"^[a-z0-9][a-z0-9_\-]*$")
    version: str = Field(pattern=r"^\d+\.\d+\.\d+(?:[-+][0-9A-Za-z.\-]+)?$")
    instruction: str = Field(min_length=1)
    objects: SkillObjects
    geometry: Geometry
    phases: list[Phase] = Field(min_length=1)
    source: SourceRecord
    provenance: Provenance = Field(default_factory=Provenance)


# --------------------------------------------------------------------------- VLM replies


class ManipulatedCue(StrictModel):
    label: str = Field(min_length=1)
    point: Pixel
    box: Box


class AxisCue(StrictModel):
    along: list[Pixel] = Field(min_length=2)
    origin: Pixel


class TargetCue(StrictModel):
    """Target grounding: the box plus the cues of the geometry type (SPEC section 6)."""

    label: str = Field(min_length=1)
    box: Box
    point: Pixel | None = None
    surface: list[Pixel] | None = Field(default=None, min_length=3)
    axis: AxisCue | None = None


class Grounding(StrictModel):
    """G^x: pixels and boxes identifying the manipulated object and the target."""

    manipulated: ManipulatedCue
    target: TargetCue


class SourceReply(StrictModel):
    """Reply of the source prompt (``vlm/source.json``)."""

    geometry: Geometry
    phases: list[Phase] = Field(min_length=1)
    grounding: Grounding
    rationale: str | None = None


class DeployPhase(StrictModel):
    """A phase in the deployment reply: only its orientation may change."""

    name: str = Field(min_length=1)
    orientation: OrientationPolicy | None = None


class DeployReply(StrictModel):
    """Reply of the deployment prompt (``vlm/deploy.json``)."""

    geometry: Geometry
    phases: list[DeployPhase] = Field(min_length=1)
    grounding: Grounding
    rationale: str | None = None


class NormalOpening(StrictModel):
    cue: Literal["normal"]


class PixelsOpening(StrictModel):
    cue: Literal["pixels"]
    pixels: list[Pixel] = Field(min_length=2, max_length=2)


class GraspProposal(StrictModel):
    anchor: Pixel
    pointing: Pointing
    opening: Annotated[NormalOpening | PixelsOpening, Field(discriminator="cue")]


class GraspReply(StrictModel):
    """Reply of the grasp prompt (``vlm/grasps.json``): three proposals."""

    proposals: list[GraspProposal] = Field(min_length=1, max_length=3)


# --------------------------------------------------------------------------- deployment


class SkillRef(StrictModel):
    name: str
    version: str
    sha256: str = Field(description="hash of the skill.yaml the binding was made for")


class GraspCandidateRecord(StrictModel):
    """One grasp candidate reconstructed in the deployment scene (TCP pose, world frame)."""

    proposal: int = Field(ge=0, description="index of the VLM proposal it came from")
    flipped: bool = Field(description="rotated 180 deg about the approach axis z")
    pose: Pose | None = None
    feasible: bool = True
    reason: str | None = None


class DeploymentBinding(StrictModel):
    """``deployment.yaml``: the adapted representation phi^d and grounding G^d of one scene."""

    strep: int
    skill: SkillRef
    instruction: str
    geometry: Geometry
    phases: list[DeployPhase]
    grounding: Grounding
    grasps: GraspReply
    target: TargetGeometry = Field(description="Gamma_g^d reconstructed in the deployment scene")
    object_pose: Pose = Field(description="initial deployment object frame T^d(0)")
    grasp_candidates: list[GraspCandidateRecord] = Field(default_factory=list)
    provenance: Provenance = Field(default_factory=Provenance)
