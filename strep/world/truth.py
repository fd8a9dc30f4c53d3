"""Ground truth of a generated case (``truth.json``), kept OUTSIDE the scene directories.

The pipeline never reads this file; tests and the benchmark do. Poses are
``{position, quaternion [x, y, z, w]}`` (world frame = Panda base, metres).

Object frame convention (SPEC section 2): ``T_body_obj`` places the SPEC object frame
in the manipulated body's frame: its origin is the centroid of the body's surface
points visible in the noise-free source frame 0 (what a perfect depth cloud of the
segment gives; a real, noisy, hole-ridden cloud is within a few millimetres of it),
its axes are the world axes at source frame 0. ``trajectory`` is
``T_world_obj(t) = T_world_body(t) @ T_body_obj`` (N, 4, 4). In the deployment scene the
initial object frame is the same body-frame offset carried by the body's deployment
pose (for the ``lemon`` reuse, where the deployment object is another body, the lemon's
own visible centroid with world axes).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from strep.errors import StrepInputError
from strep.geometry.target import matrix_to_pose, pose_to_matrix
from strep.skill.models import Pose, TargetGeometry

TRUTH_FORMAT = 1


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PrimitiveTruth(_M):
    """One primitive of a body (see :mod:`strep.world.bodies` for ``size``), body frame."""

    name: str
    shape: Literal["box", "cylinder", "sphere", "ellipsoid"]
    size: list[float]
    pose: Pose = Field(description="T_body_part")
    rgb: list[float] = Field(description="mean albedo, [0, 1]")


class BodyTruth(_M):
    name: str
    label: str
    parts: list[PrimitiveTruth]


class GraspTruth(_M):
    """What the oracle meant by proposal ``index`` of ``vlm/grasps.json`` (deploy scene)."""

    index: int
    quality: Literal["good", "ok", "poor"]
    anchor: list[float] = Field(description="world anchor point on the surface")
    tcp: Pose = Field(description="intended T_world_tcp (z approach, y opening)")
    width: float
    note: str


class SceneTruth(_M):
    instruction: str
    manipulated: str
    target: str
    distractors: list[str] = Field(default_factory=list)
    poses: dict[str, Pose] = Field(description="T_world_body of every body")
    object_frame: Pose = Field(description="initial object frame T_world_obj(0) (SPEC section 2)")
    visible_centroid: list[float]
    visible_pixels: int
    target_geometry: TargetGeometry
    success: dict[str, Any] = Field(default_factory=dict)


class PhaseTruth(_M):
    name: str
    frames: list[int]


class WorldTruth(_M):
    """Everything the generator knows about one case."""

    format: int = TRUTH_FORMAT
    task: str
    geometry: str
    variant: int
    demo: int
    seed: int
    reuse: str | None
    fps: float
    n_frames: int
    phases: list[PhaseTruth]
    grasp_frame: int
    release_frame: int
    demo_params: dict[str, Any]
    T_body_obj: Pose
    trajectory: list[list[list[float]]] = Field(description="T_world_obj (N, 4, 4), source")
    body_trajectory: list[list[list[float]]] = Field(description="T_world_body (N, 4, 4)")
    flow: dict[str, Any] = Field(description="how flow.npz was made: track roles, depth error")
    source: SceneTruth
    deploy: SceneTruth
    grasps: list[GraspTruth]
    bodies: dict[str, BodyTruth]
    axes: dict[str, Any] = Field(
        default_factory=dict,
        description="the world's sampled axes: camera mounts and layout configs per scene",
    )

    # -------------------------------------------------------------- numpy accessors

    def trajectory_array(self) -> np.ndarray:
        """(N, 4, 4) source object-frame trajectory T_world_obj."""
        return np.asarray(self.trajectory, float)

    def body_trajectory_array(self) -> np.ndarray:
        return np.asarray(self.body_trajectory, float)

    def pose(self, body: str, scene: Literal["source", "deploy"] = "source") -> np.ndarray:
        """(4, 4) T_world_body of ``body`` in a scene."""
        st = self.source if scene == "source" else self.deploy
        return pose_to_matrix(st.poses[body])

    def object_frame(self, scene: Literal["source", "deploy"] = "source") -> np.ndarray:
        st = self.source if scene == "source" else self.deploy
        return pose_to_matrix(st.object_frame)

    def body_meshes(self, body: str) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per primitive of ``body``: vertices (V, 3) in the body frame, triangles (F, 3)."""
        from strep.world.bodies import Part
        from strep.world.texture import Texture

        out = []
        for p in self.bodies[body].parts:
            part = Part(
                p.name,
                p.shape,
                tuple(p.size),
                Texture((0, 0, 0), (0, 0, 0)),
                pose_to_matrix(p.pose),
            )
            out.append(part.mesh_vertices_triangles())
        return out


def pose(T: np.ndarray) -> Pose:
    """A (4, 4) pose as the file form ``{position [m], quaternion [x, y, z, w]}``."""
    return matrix_to_pose(np.asarray(T, float))


def matrices(T: np.ndarray) -> list[list[list[float]]]:
    """Poses (N, 4, 4) as nested lists for JSON, rounded to 1e-9 (metres for positions)."""
    return [[[round(float(x), 9) for x in row] for row in M] for M in np.asarray(T)]


def load_truth(case_dir: str | Path) -> WorldTruth:
    """Read ``truth.json`` of a case directory (or the file itself) into :class:`WorldTruth`."""
    path = Path(case_dir)
    if path.is_dir():
        path = path / "truth.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise StrepInputError(f"{path}: cannot read truth file: {exc}") from None
    try:
        return WorldTruth.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first["loc"]) or "<root>"
        raise StrepInputError(
            f"{path}: not a world truth file ({exc.error_count()} errors; {where}: {first['msg']})"
        ) from None
