"""Typed models of the skill file, the deployment binding and the VLM replies.

These pydantic models are the boundary of the pipeline (SPEC sections 5 and 6): YAML
and JSON are validated into them before anything uses them, and ``schemas/`` is
generated from them. Vectors are plain lists in files and become numpy arrays inside
the maths modules. Frames: every vector and pose is in the world frame
(``panda_link0``, z up) unless its docstring says otherwise; ``object_axis`` is in the
object frame of SPEC section 2.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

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
#: Current deployment-binding file-format version (``strep:`` of ``deployment.yaml``).
BINDING_FORMAT_VERSION = 1

#: A unit vector whose norm is within this of 1 is taken as written.
UNIT_EXACT_TOL = 1e-6
#: A vector whose norm is within this of 1 is normalised (the loader warns); beyond it the
#: vector is rejected as "not a unit vector" (a typo, not rounding).
UNIT_NEAR_TOL = 1e-2
#: Norms below this are a zero vector: no direction at all.
ZERO_NORM = 1e-9


def unit_vector_problem(values: list[float]) -> str | None:
    """Why ``values`` cannot be used as a unit vector, or None when it can (maybe after
    normalisation). Shared by the model validators and the loader's warnings."""
    norm = math.sqrt(sum(float(v) * float(v) for v in values))
    if not math.isfinite(norm):
        return "must be finite"
    if norm < ZERO_NORM:
        return "is a zero vector; a unit vector is needed"
    if abs(norm - 1.0) > UNIT_NEAR_TOL:
        return f"is not a unit vector (norm {norm:.6g}); write it normalised"
    return None


def _normalised(values: list[float]) -> list[float]:
    problem = unit_vector_problem(values)
    if problem is not None:
        raise ValueError(problem)
    norm = math.sqrt(sum(float(v) * float(v) for v in values))
    if abs(norm - 1.0) <= UNIT_EXACT_TOL:
        return values
    return [float(v) / norm for v in values]


def _finite(values: list[float]) -> list[float]:
    if not all(math.isfinite(float(v)) for v in values):
        raise ValueError("must be finite (no nan or inf)")
    return values


# Fixed-length lists rather than tuples: tuples become ``prefixItems`` in JSON Schema,
# which editors' YAML language servers handle badly.
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3), AfterValidator(_finite)]
#: A unit 3-vector: normalised when within 1e-2 of unit norm, rejected when zero or far off.
UnitVec3 = Annotated[
    list[float],
    Field(min_length=3, max_length=3, description="unit 3-vector"),
    AfterValidator(_normalised),
]
#: A unit quaternion [x, y, z, w] (scalar last), normalised like UnitVec3.
Quat = Annotated[
    list[float],
    Field(min_length=4, max_length=4, description="unit quaternion [x, y, z, w]"),
    AfterValidator(_normalised),
]
NonNegInt = Annotated[int, Field(ge=0)]
Pixel = Annotated[
    list[NonNegInt], Field(min_length=2, max_length=2, description="[u, v] = [column, row]")
]
Box = Annotated[
    list[NonNegInt],
    Field(min_length=4, max_length=4, description="[u0, v0, u1, v1], inclusive"),
]
FrameWindow = Annotated[
    list[NonNegInt],
    Field(min_length=2, max_length=2, description="[first, last] source frame, inclusive"),
]


class StrictModel(BaseModel):
    """Base of every boundary model: unknown keys are errors."""

    # defer_build: a model's validator is built on first use, so `strep validate` does not
    # pay for the reply and binding models it never touches.
    model_config = ConfigDict(extra="forbid", frozen=False, use_enum_values=False, defer_build=True)


class Pose(StrictModel):
    """A rigid transform: position in metres, quaternion [x, y, z, w] (scalar last)."""

    position: Vec3 = Field(description="[x, y, z] in metres")
    quaternion: Quat


class AxisConstraint(StrictModel):
    """A_k: the controlled object axis e, its world reference direction v, and their relation."""

    object_axis: UnitVec3 = Field(description="e, a unit vector in the object frame")
    reference: AxisReference = Field(
        description="where v comes from: target (normal or axis of the target geometry), "
        "phase_entry (the object axis at phase entry) or world (the direction below)"
    )
    direction: UnitVec3 | None = Field(
        default=None, description="v as a world vector; only for reference: world"
    )
    relation: Relation = Field(
        default=Relation.aligned, description="required relation between R_O e and v"
    )


class OrientationPolicy(StrictModel):
    """c_k = (o_k, A_k, rho_k): the phase's orientation requirement."""

    mode: OrientationMode = Field(
        description="o_k: free, axis_constrained (keep one object axis related to a "
        "direction) or full_tracking (follow the video's rotation)"
    )
    axis: AxisConstraint | None = Field(default=None, description="A_k; only for axis_constrained")
    residual: ResidualPolicy | None = Field(
        default=None,
        description="rho_k, the rotation about the constrained axis (axis_constrained "
        "only; absent means free)",
    )


class Phase(StrictModel):
    """psi_k = (w_k, m_k, r_k) plus its orientation policy c_k."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_\-]+$", description="unique phase name")
    frames: FrameWindow
    motion: MotionSource = Field(
        description="m_k: retain_video (track the video's motion) or transition (free "
        "motion to the next phase, weakly pulled towards the video)"
    )
    reference: Reference | None = Field(
        default=None,
        description="r_k, what the retained motion is relative to (retain_video only)",
    )
    orientation: OrientationPolicy | None = Field(
        default=None, description="c_k, the orientation policy (retain_video only)"
    )


class TargetGeometry(StrictModel):
    """Gamma_g: the reconstructed target geometry; which keys are present depends on g.

    point -> point; point_normal and plane -> point, normal; axis -> origin, direction;
    full_6D_pose -> pose. Metres, world frame.
    """

    point: Vec3 | None = Field(default=None, description="p_g (point, point_normal, plane)")
    normal: UnitVec3 | None = Field(default=None, description="n_g (point_normal, plane)")
    origin: Vec3 | None = Field(default=None, description="axis origin (axis)")
    direction: UnitVec3 | None = Field(default=None, description="axis direction (axis)")
    pose: Pose | None = Field(default=None, description="T_world_target (full_6D_pose)")


class SkillObjects(StrictModel):
    manipulated: str = Field(min_length=1, description="label of the object the robot moves")
    target: str = Field(min_length=1, description="label of the task target")


class SourceRecord(StrictModel):
    """What acquisition reconstructed in the source scene (Gamma_g^s, T^s(0)) and file hashes."""

    target: TargetGeometry = Field(description="Gamma_g^s, keys by geometry type")
    object_pose: Pose = Field(description="T^s(0), the object frame at source frame 0")
    files: dict[str, str] = Field(default_factory=dict, description="relative path -> sha256 hex")


class Provenance(StrictModel):
    created: str | None = None
    vlm: str | None = None
    prompts: dict[str, str] = Field(default_factory=dict)
    video: str | None = None
    motion: dict[str, Any] | None = Field(
        default=None,
        description="motion recovery's self-diagnosis (strep.motion.diagnosis): depth model, "
        "parameters and their std, candidates' BIC, rigidity residual, inlier fractions, "
        "bridged frames, the per-frame error bound's maximum and its causes",
    )
    grounding: list[str] | None = Field(
        default=None,
        description="what grounding checked and changed, in words (e.g. a deployment "
        "hinge cue replaced by the skill's source axis carried over by registration)",
    )


class Skill(StrictModel):
    """A skill file (``skill.yaml``): the structured task representation phi^s."""

    strep: int = Field(
        ge=FORMAT_VERSION, le=FORMAT_VERSION, description="file-format version (integer)"
    )
    name: str = Field(
        min_length=1, pattern=r"^[a-z0-9][a-z0-9_\-]*$", description="skill name (lowercase)"
    )
    version: str = Field(
        pattern=r"^\d+\.\d+\.\d+(?:[-+][0-9A-Za-z.\-]+)?$",
        description="the skill's own semantic version",
    )
    instruction: str = Field(min_length=1, description="the task instruction")
    objects: SkillObjects
    geometry: Geometry = Field(description="g, the target geometry type shared by all phases")
    phases: list[Phase] = Field(
        min_length=1, description="psi_1..psi_K: ordered, contiguous source-frame windows"
    )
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


class GraspUncertainty(StrictModel):
    """How well the cues pin a grasp down (``strep.grounding.grasps``; 1-sigma values).

    Angles in degrees, lengths in metres, TCP frame axes (x along the gripped part,
    y the jaws' opening direction, z the approach).
    """

    opening_sigma_deg: float = Field(
        ge=0, description="the opening direction's angle about the approach axis"
    )
    approach_sigma_deg: float = Field(ge=0, description="tilt of the approach axis")
    position_sigma_m: float = Field(ge=0, description="the anchor point's position")
    cue_separation_px: float | None = Field(
        None, ge=0, description="distance of the two opening pixels (None: normal cue)"
    )
    depth_noise_m: float = Field(ge=0, description="the scene's depth noise at the cue pixels")
    width_m: float | None = Field(None, description="object width across the jaws")
    width_worst_m: float | None = Field(
        None, description="largest width with the opening turned by up to 2 sigma"
    )
    jaw_margin_m: float | None = Field(
        None, description="jaw range minus width_worst_m (negative: may not fit)"
    )
    along_m: list[float] = Field(
        default_factory=lambda: [0.0, 0.0],
        min_length=2,
        max_length=2,
        description="how far the TCP can slide along x and stay on the gripped part [lo, hi]",
    )
    ill_posed: bool = False
    why: list[str] = Field(default_factory=list, description="what makes it ill-posed")


class GraspCandidateRecord(StrictModel):
    """One grasp candidate reconstructed in the deployment scene (TCP pose, world frame)."""

    proposal: int = Field(ge=0, description="index of the VLM proposal it came from")
    flipped: bool = Field(description="rotated 180 deg about the approach axis z")
    pose: Pose | None = None
    feasible: bool = True
    reason: str | None = None
    uncertainty: GraspUncertainty | None = None


class DeploymentBinding(StrictModel):
    """``deployment.yaml``: the adapted representation phi^d and grounding G^d of one scene."""

    strep: int = Field(
        ge=BINDING_FORMAT_VERSION, le=BINDING_FORMAT_VERSION, description="file-format version"
    )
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
