"""The typed robot description: what the compiler needs to know about an arm.

A description is a YAML file validated by :class:`RobotDescription` (unknown fields are
refused). The shipped ones live beside this module (``strep/robots/<name>.yaml``); any
other file can be given by path (``strep compile --robot FILE``). URDF and SRDF paths are
relative to example-robot-data's ``robots`` share directory. Frames: the world frame is
the robot's base frame (the URDF root, z up, on the table top); the TCP frame has its z
axis along the approach direction and its y axis along the jaws' opening direction.
Units: metres, radians, seconds.

Loading never imports Pinocchio; a bad file is a :class:`StrepInputError` (exit 2) whose
message names the file, the line and the field.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from strep.errors import StrepInputError

#: The robot compile uses when none is given.
DEFAULT_ROBOT = "panda"
_HERE = Path(__file__).parent

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TcpSpec(_Strict):
    """The tool centre point: an existing URDF frame, or one added at an offset.

    With ``parent`` set, a frame ``frame`` is added to the model at ``xyz`` (m) and
    ``rpy`` (rad, fixed-axis roll-pitch-yaw) in the ``parent`` frame; without it
    ``frame`` must exist in the URDF. z = approach direction, y = jaw opening direction.
    """

    frame: str
    parent: str | None = None
    xyz: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])


class PadBox(_Strict):
    """A collision box added to the model (gripper parts the URDF lacks).

    ``size`` full edge lengths (m); ``xyz``/``rpy`` the box centre pose in ``parent``.
    The box counts as a link of its own named ``name`` (for self-collision pairs).
    """

    name: str
    parent: str
    size: Annotated[list[float], Field(min_length=3, max_length=3)]
    xyz: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    @model_validator(mode="after")
    def _positive(self) -> PadBox:
        if min(self.size) <= 0.0:
            raise ValueError(f"size: every edge must be > 0 m, got {self.size}")
        return self


class GripperSpec(_Strict):
    """The parallel gripper: jaw range (m), its joints (locked for planning) and pads."""

    jaw_min_m: float = Field(0.0, ge=0.0)
    jaw_max_m: float = Field(gt=0.0, le=0.3)
    #: finger joints and the value (m or rad) they are locked at for planning
    locked_joints: dict[str, float] = Field(default_factory=dict)
    #: links that may touch the table plane (no safety margin), e.g. hand and fingers
    links: list[str] = Field(default_factory=list)
    pads: list[PadBox] = Field(default_factory=list)
    #: gripper links whose (concave) mesh the open-gripper fit check covers by this many
    #: convex hulls, one per slab along the mesh's principal axis (default one hull)
    fit_slabs: dict[str, Annotated[int, Field(ge=1, le=32)]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _range(self) -> GripperSpec:
        if self.jaw_min_m >= self.jaw_max_m:
            raise ValueError(f"jaw_min_m {self.jaw_min_m} must be < jaw_max_m {self.jaw_max_m}")
        return self


class LimitsSpec(_Strict):
    """Per-joint limits beyond the URDF's: acceleration (rad/s^2), jerk (rad/s^3) and,
    optionally, velocity (rad/s) replacing the URDF's."""

    acceleration: list[Annotated[float, Field(gt=0.0)]]
    jerk: list[Annotated[float, Field(gt=0.0)]]
    velocity: list[Annotated[float, Field(gt=0.0)]] | None = None


class CollisionSpec(_Strict):
    """Sphere model of the links (``strep.optimize.collision``).

    ``spheres_per_link``: spheres covering each link's collision geometry, in this order
    (links not listed are not modelled); ``base_links``: links that never leave the base
    (exempt from the table term and from the robot checks' table test);
    ``table_term_exempt``: further links the optimizer's sphere table term ignores because
    their spheres reach below the table around a joint that never leaves it (the UR5's
    upper arm around the shoulder, 0.09 m up); the exact mesh check still tests them.
    ``disabled_pairs``: link pairs never checked, on top of the SRDF's (or, without an
    SRDF, of the adjacent links'); ``disabled_sphere_pairs``: pairs only the sphere model
    skips (their conservative spheres overlap in every configuration, e.g. two servos
    stacked across a tiny link), still tested on the exact meshes by the robot checks.
    """

    spheres_per_link: dict[str, Annotated[int, Field(ge=1, le=12)]]
    base_links: list[str]
    table_term_exempt: list[str] = Field(default_factory=list)
    #: cover the mesh surfaces (triangles sampled every ``surface_step_m``), not only the
    #: vertices: a long thin triangle crossing slabs otherwise pokes out of the spheres
    surface_sampling: bool = True
    surface_step_m: float = Field(0.004, gt=0.0005, le=0.05)
    disabled_pairs: list[Annotated[list[str], Field(min_length=2, max_length=2)]] = Field(
        default_factory=list
    )
    disabled_sphere_pairs: list[Annotated[list[str], Field(min_length=2, max_length=2)]] = Field(
        default_factory=list
    )


class RobotDescription(_Strict):
    """One arm: model files, joints, TCP, ready pose, gripper, limits, collision model."""

    name: str = Field(pattern=r"^[a-z][a-z0-9_]*$")
    urdf: str
    srdf: str | None = None
    arm_joints: list[str] = Field(min_length=1, max_length=12)
    tcp: TcpSpec
    ready: list[float]
    gripper: GripperSpec
    limits: LimitsSpec
    collision: CollisionSpec
    #: horizontal distance from the base within which the world's tasks must lie, m
    reach_m: float = Field(gt=0.0, le=3.0)
    #: factor the synthetic world is scaled by about the base for this arm
    #: (``strep world --robot``): 1 for Panda-sized arms, < 1 for small ones
    world_scale: float = Field(1.0, gt=0.0, le=1.0)
    #: factor the world's free manipulated objects are scaled by for this arm (arms with
    #: the Panda's reach but narrower jaws; ``strep.world.jaws``)
    world_object_scale: float = Field(1.0, gt=0.0, le=1.0)
    #: IK accepts a pose within this rotation error at least, rad: 0 for 6+ joint arms; a
    #: 5-joint arm meets a 6D pose only up to the tilt its wrist cannot produce
    ik_rotation_tolerance_rad: float = Field(0.0, ge=0.0, le=0.2)
    #: weight of the rotation error against the position error (m per rad) in IK: 1 for
    #: 6+ joint arms; below 1 a 5-joint arm keeps the position and gives up tilt first
    ik_rotation_weight: float = Field(1.0, gt=0.0, le=1.0)
    #: extra IK seeds (full arm configurations), tried after the ready pose
    ik_seeds: list[list[float]] = Field(default_factory=list)
    #: the default turned-wrist IK seeds rotate this joint (index) by +-pi/2; None = none
    wrist_joint: int | None = None
    source: str = Field("", description="where the numbers come from (data sheets)")

    @model_validator(mode="after")
    def _lengths(self) -> RobotDescription:
        n = len(self.arm_joints)
        checks = {
            "ready": self.ready,
            "limits.acceleration": self.limits.acceleration,
            "limits.jerk": self.limits.jerk,
            **({"limits.velocity": self.limits.velocity} if self.limits.velocity else {}),
            **{f"ik_seeds[{i}]": s for i, s in enumerate(self.ik_seeds)},
        }
        for field_name, values in checks.items():
            if len(values) != n:
                raise ValueError(
                    f"{field_name}: {len(values)} values for the {n} arm joints "
                    f"({', '.join(self.arm_joints)})"
                )
        if self.wrist_joint is not None and not 0 <= self.wrist_joint < n:
            raise ValueError(
                f"wrist_joint: {self.wrist_joint} is not an arm joint index 0..{n - 1}"
            )
        return self

    @property
    def n_joints(self) -> int:
        return len(self.arm_joints)


def shipped_robots() -> list[str]:
    """Names of the descriptions shipped with strep."""
    return sorted(p.stem for p in _HERE.glob("*.yaml"))


def description_path(name_or_file: str | Path) -> Path:
    """The YAML file of a shipped robot name or a path; exit 2 when neither."""
    text = str(name_or_file)
    shipped = _HERE / f"{text}.yaml"
    if "/" not in text and not text.endswith((".yaml", ".yml")):
        if shipped.is_file():
            return shipped
        raise StrepInputError(
            f"--robot {text}: no such robot (shipped: {', '.join(shipped_robots())}; "
            "or give a description file path)"
        )
    path = Path(text)
    if not path.is_file():
        raise StrepInputError(f"{path}: robot description file not found")
    return path


def load_description(name_or_file: str | Path = DEFAULT_ROBOT) -> RobotDescription:
    """The validated description of a shipped robot name or a YAML file path.

    Raises :class:`StrepInputError` naming the file, line and field of the first problems.
    """
    path = description_path(name_or_file)
    return _load_file(str(path.resolve()), path.stat().st_mtime_ns)


@lru_cache(maxsize=16)
def _load_file(path: str, _mtime_ns: int) -> RobotDescription:
    from strep.skill.issues import format_path
    from strep.skill.yamlio import ParseFailed, parse_yaml, position_of, to_plain

    try:
        doc = parse_yaml(Path(path).read_bytes(), path)
        plain = to_plain(doc, path)
    except ParseFailed as exc:
        raise StrepInputError(f"robot description {exc.issue}") from None
    except OSError as exc:
        raise StrepInputError(f"{path}: cannot read the robot description: {exc}") from None
    if not isinstance(plain, dict):
        raise StrepInputError(f"{path}: a robot description must be a mapping")
    try:
        return RobotDescription.model_validate(plain)
    except ValidationError as exc:
        lines = []
        for err in exc.errors()[:8]:
            loc = tuple(err["loc"])
            line, col = position_of(doc, loc)
            where = f"{path}:{line}:{col}" if line is not None else path
            lines.append(f"{where}: {format_path(loc) or '<root>'}: {err['msg']}")
        raise StrepInputError("bad robot description:\n  " + "\n  ".join(lines)) from None
