"""Gamma_g: the reconstructed target geometry as numpy arrays (paper Sec. III.C).

``point`` is p_g (target position, plane reference point); for ``axis`` the reference
point is the axis origin. All vectors are in the world frame, metres; directions are
unit vectors. Conversion to and from the file model ``TargetGeometry`` lives here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from strep.skill.models import Pose, TargetGeometry
from strep.vocab import Geometry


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


def _vec(values: list[float] | None) -> np.ndarray | None:
    return None if values is None else np.asarray(values, dtype=float)


def _unit(values: list[float] | None) -> np.ndarray | None:
    v = _vec(values)
    return None if v is None else v / np.linalg.norm(v)


@dataclass(frozen=True)
class Target:
    """Target geometry of one scene. Which fields are set depends on ``kind``:

    point -> point; point_normal, plane -> point, normal; axis -> point (origin),
    direction; full_6D_pose -> pose (4, 4) T_world_target.
    """

    kind: Geometry
    point: np.ndarray | None = None
    normal: np.ndarray | None = None
    direction: np.ndarray | None = None
    pose: np.ndarray | None = None

    @property
    def reference_point(self) -> np.ndarray:
        """p_g^x: target position, plane reference point, axis origin or frame origin."""
        if self.kind is Geometry.full_6D_pose:
            assert self.pose is not None
            return np.asarray(self.pose[:3, 3], dtype=float)
        assert self.point is not None
        return self.point

    def to_model(self) -> TargetGeometry:
        def r(v: np.ndarray | None) -> list[float] | None:
            return None if v is None else [round(float(x), 9) for x in v]

        if self.kind is Geometry.point:
            return TargetGeometry(point=r(self.point))
        if self.kind in (Geometry.point_normal, Geometry.plane):
            return TargetGeometry(point=r(self.point), normal=r(self.normal))
        if self.kind is Geometry.axis:
            return TargetGeometry(origin=r(self.point), direction=r(self.direction))
        assert self.pose is not None
        return TargetGeometry(pose=matrix_to_pose(self.pose))

    @classmethod
    def from_model(cls, kind: Geometry, model: TargetGeometry) -> Target:
        if kind is Geometry.point:
            return cls(kind, point=_vec(model.point))
        if kind in (Geometry.point_normal, Geometry.plane):
            return cls(kind, point=_vec(model.point), normal=_unit(model.normal))
        if kind is Geometry.axis:
            return cls(kind, point=_vec(model.origin), direction=_unit(model.direction))
        assert model.pose is not None
        return cls(kind, pose=pose_to_matrix(model.pose))
