"""The task interface of the synthetic world: layouts, demonstrations, cues, grasps.

A :class:`Task` knows how to lay out its scene (source configuration and the five
deployment variants), how a person demonstrates it (the manipulated body's trajectory
``T_world_body`` (N, 4, 4) plus the hand's), what its target geometry is, which
phases the paper's representation has, and where a VLM would point (target cues and
three grasp proposals, as body-frame points the oracle projects to pixels). World
frame = Panda base, table top z = 0, metres.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike

from strep.skill.models import OrientationPolicy, TargetGeometry
from strep.vocab import Geometry, MotionSource, Pointing, Reference
from strep.world.bodies import Body, Part, make_T
from strep.world.texture import Texture

Quality = Literal["good", "ok", "poor"]


@dataclass(frozen=True)
class GraspSpec:
    """One grasp proposal in the manipulated body's frame (what the oracle will draw).

    ``anchor`` a surface point (3,); ``opening`` "normal" or two points (2, 3) across the
    grasp width; ``T_body_tcp`` the TCP pose a person means by it (z approach, y opening);
    ``width`` the object width between the jaws [m].
    """

    quality: Quality
    anchor: np.ndarray
    pointing: Pointing
    opening: Literal["normal"] | np.ndarray
    T_body_tcp: np.ndarray
    width: float
    note: str


@dataclass(frozen=True)
class SurfaceCue:
    """Where target-surface pixels may be drawn: ``body``'s pixels whose normal is within
    ~15 deg of ``normal`` and that lie within ``radius`` of ``center`` (world)."""

    body: str
    center: np.ndarray
    normal: np.ndarray
    radius: float


@dataclass(frozen=True)
class TargetCues:
    """World-frame points the oracle projects: by geometry type (SPEC section 6)."""

    body: str
    label: str
    point: np.ndarray | None = None
    surface: SurfaceCue | None = None
    along: np.ndarray | None = None
    origin: np.ndarray | None = None


@dataclass
class Layout:
    """One scene: bodies, their poses ``T_world_body``, roles and task parameters."""

    bodies: list[Body]
    poses: dict[str, np.ndarray]
    manipulated: str
    target: str
    instruction: str
    target_geometry: TargetGeometry
    cues: TargetCues
    success: dict[str, Any] = field(default_factory=dict)
    distractors: list[str] = field(default_factory=list)

    def body(self, name: str) -> Body:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)

    def index(self, name: str) -> int:
        return [b.name for b in self.bodies].index(name)

    def pose_list(self) -> list[np.ndarray]:
        return [self.poses[b.name] for b in self.bodies]


@dataclass
class Demo:
    """A scripted demonstration in the source scene.

    ``T_world_body`` (N, 4, 4) of the manipulated body; ``T_world_hand`` (N, 4, 4) of the
    hand with ``hand_present`` (N,) (False before it enters the picture); ``phases``
    [(name, first, last)] inclusive frame windows.
    """

    fps: float
    T_world_body: np.ndarray
    T_world_hand: np.ndarray
    hand_present: np.ndarray
    phases: list[tuple[str, int, int]]
    grasp_frame: int
    release_frame: int
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.T_world_body.shape[0])


@dataclass(frozen=True)
class PhasePolicy:
    name: str
    motion: MotionSource
    reference: Reference | None = None
    orientation: OrientationPolicy | None = None


def free() -> OrientationPolicy:
    return OrientationPolicy.model_validate({"mode": "free"})


def upright(reference: str) -> OrientationPolicy:
    """axis_constrained: object [0, 0, 1] aligned with ``reference``, residual free."""
    return OrientationPolicy.model_validate(
        {
            "mode": "axis_constrained",
            "axis": {"object_axis": [0, 0, 1], "reference": reference, "relation": "aligned"},
            "residual": "free",
        }
    )


def full_tracking() -> OrientationPolicy:
    return OrientationPolicy.model_validate({"mode": "full_tracking"})


# ----------------------------------------------------------------------- shared bodies

WOOD = Texture((0.55, 0.38, 0.22), (0.80, 0.62, 0.42), seed=11, scales=(0.05, 0.012, 0.004))


def table_body(marks: tuple = ()) -> Body:
    """Table top (z = 0 is its upper face), a back wall and the robot's base."""
    return Body(
        name="table",
        label="table",
        parts=(
            Part(
                "top",
                "box",
                (1.4, 1.6, 0.04),
                Texture(
                    (0.62, 0.58, 0.52),
                    (0.83, 0.80, 0.74),
                    seed=3,
                    scales=(0.06, 0.015, 0.005),
                    spots=0.0,
                    speckle=0.02,
                    marks=tuple(marks),
                ),
                make_T((0.45, 0.0, -0.02)),
            ),
            Part(
                "wall",
                "box",
                (0.05, 2.4, 1.6),
                Texture(
                    (0.50, 0.55, 0.60),
                    (0.66, 0.70, 0.74),
                    seed=5,
                    scales=(0.2, 0.05, 0.01),
                    spots=0.0,
                ),
                make_T((-0.40, 0.0, 0.6)),
            ),
            Part(
                "robot_base",
                "cylinder",
                (0.09, 0.16),
                Texture(
                    (0.85, 0.85, 0.86), (0.93, 0.93, 0.94), seed=7, scales=(0.05, 0.01), spots=0.0
                ),
                make_T((0.0, 0.0, 0.08)),
            ),
        ),
        cacheable=True,
    )


def hand_body() -> Body:
    """A coarse human hand in the grasp frame (z = approach, y = opening): palm behind the
    grasp point, fingers reaching to it."""
    skin = Texture((0.80, 0.60, 0.48), (0.90, 0.72, 0.60), seed=13, scales=(0.03, 0.008), spots=0.0)
    sleeve = Texture(
        (0.20, 0.25, 0.45), (0.28, 0.34, 0.58), seed=14, scales=(0.04, 0.01), spots=0.0
    )
    parts = [
        Part("palm", "box", (0.085, 0.03, 0.09), skin, make_T((0.0, 0.045, -0.06))),
        Part("thumb", "box", (0.022, 0.02, 0.06), skin, make_T((0.0, -0.03, -0.02))),
        Part("fingers", "box", (0.08, 0.022, 0.075), skin, make_T((0.0, 0.035, 0.0))),
        Part("wrist", "cylinder", (0.03, 0.16), sleeve, make_T((0.0, 0.045, -0.18))),
    ]
    return Body(name="hand", label="hand", parts=tuple(parts))


def facing(layout: Layout, toward_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal unit vectors in the manipulated body's frame: ``c`` towards the camera and
    ``side`` = z x c, across the object as the camera sees it."""
    R = layout.poses[layout.manipulated][:3, :3]
    c = R.T @ np.asarray(toward_camera, float)
    c[2] = 0.0
    c /= np.linalg.norm(c)
    return c, np.array([-c[1], c[0], 0.0])


def T_tcp(position: ArrayLike, z: ArrayLike, y: ArrayLike) -> np.ndarray:
    """Grasp frame [y x z, y, z] at ``position`` (paper eq. R_i), y made orthogonal to z."""
    zz = np.asarray(z, float)
    zz = zz / np.linalg.norm(zz)
    yy = np.asarray(y, float)
    yy = yy - np.dot(yy, zz) * zz
    yy = yy / np.linalg.norm(yy)
    return make_T(np.asarray(position, float), R=np.stack([np.cross(yy, zz), yy, zz], axis=1))


class Task:
    """Base of the six tasks. Subclasses fill the class attributes and methods."""

    name: ClassVar[str]
    geometry: ClassVar[Geometry]
    fps: ClassVar[float]
    instruction: ClassVar[str]
    reuses: ClassVar[tuple[str, ...]] = ()
    rationale: ClassVar[str] = ""
    #: per variant (0 = source, 1..5 = deployment) the layout parameters of the task
    configs: ClassVar[list[tuple[float, ...]]]

    def sample_config(self, rng: np.random.Generator) -> tuple[float, ...]:
        """Layout parameters drawn from the task's whole reachable range (not one of the
        five fixed variants); same meaning as an entry of ``configs``."""
        raise NotImplementedError

    #: indices i of ``configs`` entries whose (i, i + 1) are a world (x, y) position [m]
    xy_slots: ClassVar[tuple[int, ...]] = (0,)

    def shifted_config(self, variant: int, dxy: np.ndarray) -> tuple[float, ...]:
        """``configs[variant]`` with every (x, y) position of ``xy_slots`` moved by ``dxy``
        (2,) [m]: the whole layout translated on the table."""
        cfg = list(self.configs[variant])
        for i in self.xy_slots:
            cfg[i] += float(dxy[0])
            cfg[i + 1] += float(dxy[1])
        return tuple(cfg)

    def with_configs(self, updates: dict[int, tuple[float, ...]]) -> Task:
        """A copy of this task whose ``configs[k]`` are replaced by ``updates[k]``."""
        out = copy.copy(self)
        configs = list(self.configs)
        for k, cfg in updates.items():
            configs[k] = tuple(float(x) for x in cfg)
        out.configs = configs  # type: ignore[misc]  # an instance attribute shadowing the class's
        return out

    def layout(self, variant: int, *, reuse: str | None = None, deploy: bool = False) -> Layout:
        """Scene layout: variant 0 is the source configuration; 1..5 deployment ones."""
        raise NotImplementedError

    def demo(
        self, layout: Layout, index: int, rng: np.random.Generator, *, tremor: float = 1.0
    ) -> Demo:
        raise NotImplementedError

    def phase_policies(self) -> list[PhasePolicy]:
        raise NotImplementedError

    def deploy_policies(self, reuse: str | None) -> list[PhasePolicy]:
        return self.phase_policies()

    def grasps(self, layout: Layout, toward_camera: np.ndarray) -> list[GraspSpec]:
        """Three proposals (good, ok, poor); ``toward_camera`` is the world unit vector from
        the manipulated object to the camera, so side grasps sit on the side in view."""
        raise NotImplementedError
