"""Gamma_g: the reconstructed target geometry as numpy arrays (paper Sec. III.C).

``point`` is p_g (target position, plane reference point); for ``axis`` the reference
point is the axis origin. All vectors are in the world frame, metres; directions are
unit vectors. Which fields a kind has, its reference point and direction, and the
conversion to and from the file model ``TargetGeometry`` belong to the kind's module in
the registry ``strep.skill.geometries``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from strep.skill.geometries import get as get_geometry
from strep.skill.models import Pose, TargetGeometry


def pose_to_matrix(pose: Pose) -> np.ndarray:
    """A file pose {position, quaternion xyzw} as a (4, 4) matrix."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(pose.quaternion).as_matrix()
    T[:3, 3] = pose.position
    return T


def matrix_to_pose(T: np.ndarray) -> Pose:
    """A (4, 4) rigid transform as a file pose, rounded to 1e-9 for stable files."""
    quat = Rotation.from_matrix(np.asarray(T)[:3, :3]).as_quat()
    if quat[3] < 0:  # canonical sign: w >= 0, so equal rotations write equal files
        quat = -quat
    return Pose(
        position=[round(float(x), 9) for x in np.asarray(T)[:3, 3]],
        quaternion=[round(float(x), 9) for x in quat],
    )


@dataclass(frozen=True)
class Target:
    """Target geometry of one scene. Which fields are set depends on ``kind``, the name of
    a registered geometry (its ``fields``, ``strep.skill.geometries``):

    point -> point; point_normal, plane -> point, normal; axis -> point (origin),
    direction; full_6D_pose -> pose (4, 4) T_world_target.
    """

    kind: str
    point: np.ndarray | None = None
    normal: np.ndarray | None = None
    direction: np.ndarray | None = None
    pose: np.ndarray | None = None

    def __post_init__(self) -> None:
        # Accept lists; store float arrays of the right shapes (frozen: object.__setattr__).
        for name, shape in (
            ("point", (3,)),
            ("normal", (3,)),
            ("direction", (3,)),
            ("pose", (4, 4)),
        ):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != shape:
                raise ValueError(f"Target.{name} must have shape {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        get_geometry(self.kind)  # a registered kind, else a StrepInputError naming the known

    def missing(self) -> list[str]:
        """Names of the fields this kind needs but does not have (empty when complete)."""
        return [f for f in get_geometry(self.kind).fields if getattr(self, f) is None]

    @property
    def reference_point(self) -> np.ndarray:
        """p_g^x: target position, plane reference point, axis origin or frame origin."""
        return get_geometry(self.kind).reference_point(self)

    @property
    def axis_vector(self) -> np.ndarray | None:
        """The target's direction v: n (point_normal, plane), a (axis), pose z (6D), else None."""
        return get_geometry(self.kind).direction(self)

    def transformed(self, T: np.ndarray) -> Target:
        """The same geometry moved by the rigid transform T (4, 4): points and frames by T,
        directions by its rotation."""
        T = np.asarray(T, dtype=float)
        R, p = T[:3, :3], T[:3, 3]
        return Target(
            self.kind,
            point=None if self.point is None else R @ self.point + p,
            normal=None if self.normal is None else R @ self.normal,
            direction=None if self.direction is None else R @ self.direction,
            pose=None if self.pose is None else T @ self.pose,
        )

    def to_model(self) -> TargetGeometry:
        """The file model (keys by geometry, vectors rounded to 1e-9)."""
        return get_geometry(self.kind).target_to_file(self)

    @classmethod
    def from_model(cls, kind: str, model: TargetGeometry) -> Target:
        """Gamma_g from the file model; a key the kind needs but lacks is a StrepInputError."""
        return get_geometry(kind).target_from_file(model)
