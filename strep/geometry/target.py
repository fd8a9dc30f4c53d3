"""Gamma_g: the reconstructed target geometry as numpy arrays (paper Sec. III.C).

``point`` is p_g (target position, plane reference point); for ``axis`` the reference
point is the axis origin. All vectors are in the world frame, metres; directions are
unit vectors. Conversion to and from the file model ``TargetGeometry`` lives here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from strep.errors import StrepInputError
from strep.skill.models import Pose, TargetGeometry
from strep.vocab import Geometry

#: Which fields a Target of each kind needs (and which file keys hold them).
REQUIRED_FIELDS: dict[Geometry, tuple[str, ...]] = {
    Geometry.point: ("point",),
    Geometry.point_normal: ("point", "normal"),
    Geometry.plane: ("point", "normal"),
    Geometry.axis: ("point", "direction"),
    Geometry.full_6D_pose: ("pose",),
}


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

    def missing(self) -> list[str]:
        """Names of the fields this kind needs but does not have (empty when complete)."""
        return [f for f in REQUIRED_FIELDS[self.kind] if getattr(self, f) is None]

    @property
    def reference_point(self) -> np.ndarray:
        """p_g^x: target position, plane reference point, axis origin or frame origin."""
        if self.kind is Geometry.full_6D_pose:
            if self.pose is None:
                raise StrepInputError("full_6D_pose target has no 'pose'")
            return np.asarray(self.pose[:3, 3], dtype=float)
        if self.point is None:
            raise StrepInputError(f"{self.kind.value} target has no reference point")
        return self.point

    @property
    def axis_vector(self) -> np.ndarray | None:
        """The target's direction: n (point_normal, plane), a (axis), pose z (6D), else None."""
        if self.kind in (Geometry.point_normal, Geometry.plane):
            return self.normal
        if self.kind is Geometry.axis:
            return self.direction
        if self.kind is Geometry.full_6D_pose and self.pose is not None:
            return np.asarray(self.pose[:3, 2], dtype=float)
        return None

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
        """Gamma_g from the file model; a key the kind needs but lacks is a StrepInputError."""
        keys = {
            "point": model.point,
            "normal": model.normal,
            "origin": model.origin,
            "direction": model.direction,
            "pose": model.pose,
        }
        need = {
            Geometry.point: ("point",),
            Geometry.point_normal: ("point", "normal"),
            Geometry.plane: ("point", "normal"),
            Geometry.axis: ("origin", "direction"),
            Geometry.full_6D_pose: ("pose",),
        }[kind]
        lacking = [k for k in need if keys.get(k) is None]
        if lacking:
            raise StrepInputError(
                f"target geometry of kind {kind.value} needs {', '.join(need)}; missing: "
                f"{', '.join(lacking)}"
            )
        for k in ("normal", "direction"):
            if k in need and not np.linalg.norm(np.asarray(keys[k], dtype=float)) > 0:
                raise StrepInputError(f"target geometry '{k}' is the zero vector")
        if kind is Geometry.point:
            return cls(kind, point=_vec(model.point))
        if kind in (Geometry.point_normal, Geometry.plane):
            return cls(kind, point=_vec(model.point), normal=_unit(model.normal))
        if kind is Geometry.axis:
            return cls(kind, point=_vec(model.origin), direction=_unit(model.direction))
        assert model.pose is not None
        return cls(kind, pose=pose_to_matrix(model.pose))
