"""Pinhole camera model of ``camera.yaml`` (SPEC section 3).

Camera frame: x right, y down, z forward (optical axis). Pixels ``[u, v]`` =
``[column, row]``, origin at the centre of the top-left pixel. Depth is measured
along the optical axis, in metres.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

#: Bounds of a plausible camera.yaml: image side, focal length [px], camera position [m].
MAX_SIDE_PX = 16384
MAX_FOCAL_PX = 1.0e6
MAX_TRANSLATION_M = 1.0e3


def look_at(
    eye: np.ndarray | list[float] | tuple[float, float, float],
    target: np.ndarray | list[float] | tuple[float, float, float],
) -> np.ndarray:
    """``T_world_camera`` (4, 4) of a camera at ``eye`` looking at ``target`` (world, metres).

    Camera frame as above: z along the line of sight (``target - eye``), x level
    (perpendicular to world z, x = z x e_z), y = z x x pointing down in the image.
    The line of sight must not be vertical.
    """
    eye_a = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye_a
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye_a
    return T


class Camera(BaseModel):
    """Intrinsics and extrinsics of one RGB-D camera."""

    model_config = ConfigDict(extra="forbid")

    width: int = Field(gt=0, le=MAX_SIDE_PX, description="pixels")
    height: int = Field(gt=0, le=MAX_SIDE_PX, description="pixels")
    fx: float = Field(gt=0, le=MAX_FOCAL_PX, allow_inf_nan=False, description="pixels")
    fy: float = Field(gt=0, le=MAX_FOCAL_PX, allow_inf_nan=False, description="pixels")
    cx: float = Field(allow_inf_nan=False, description="pixels")
    cy: float = Field(allow_inf_nan=False, description="pixels")
    depth_scale: float = Field(
        gt=0, le=1.0, allow_inf_nan=False, description="metres per depth unit, e.g. 0.001"
    )
    T_world_camera: list[list[float]] = Field(description="4x4, camera frame in world frame")

    @model_validator(mode="after")
    def _principal_point_near_image(self) -> Camera:
        # a principal point far off the image is a typo (or a different unit), not a lens
        for name, c, n in (("cx", self.cx, self.width), ("cy", self.cy, self.height)):
            if not (-n <= c <= 2 * n):
                raise ValueError(f"{name} = {c} px is far outside the {n}-pixel image")
        return self

    @field_validator("T_world_camera")
    @classmethod
    def _rigid(cls, value: list[list[float]]) -> list[list[float]]:
        T = np.asarray(value, dtype=float)
        if T.shape != (4, 4):
            raise ValueError(f"T_world_camera must be 4x4, got shape {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("T_world_camera holds NaN or inf")
        if np.abs(T[:3, 3]).max() > MAX_TRANSLATION_M:
            raise ValueError(
                f"T_world_camera translation {T[:3, 3].tolist()} m is beyond "
                f"{MAX_TRANSLATION_M:g} m (wrong units?)"
            )
        R = T[:3, :3]
        if np.abs(R).max() > 1.0 + 1e-4:  # entries of a rotation lie in [-1, 1]
            raise ValueError("T_world_camera rotation is not a proper rotation matrix")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
            raise ValueError("T_world_camera rotation is not a proper rotation matrix")
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError("T_world_camera last row must be [0, 0, 0, 1]")
        return value

    @classmethod
    def looking_at(
        cls,
        eye: np.ndarray | list[float] | tuple[float, float, float],
        target: np.ndarray | list[float] | tuple[float, float, float],
        *,
        width: int = 640,
        height: int = 480,
        fx: float = 600.0,
        fy: float | None = None,
        cx: float | None = None,
        cy: float | None = None,
        depth_scale: float = 0.001,
        decimals: int | None = None,
    ) -> Camera:
        """A pinhole camera at ``eye`` looking at ``target`` (world, metres; see :func:`look_at`).

        ``fy`` defaults to ``fx`` and the principal point to the image centre;
        ``decimals`` rounds ``T_world_camera`` for stable files.
        """
        T = look_at(eye, target)
        rows = [[float(a) if decimals is None else round(float(a), decimals) for a in r] for r in T]
        return cls(
            width=width,
            height=height,
            fx=fx,
            fy=fx if fy is None else fy,
            cx=(width - 1) / 2 if cx is None else cx,
            cy=(height - 1) / 2 if cy is None else cy,
            depth_scale=depth_scale,
            T_world_camera=rows,
        )

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def T_wc(self) -> np.ndarray:
        """(4, 4) world-from-camera transform as a numpy array."""
        return np.asarray(self.T_world_camera, dtype=float)

    def in_image(self, uv: np.ndarray) -> np.ndarray:
        """Mask of pixels ``(..., 2)`` that lie inside the image grid."""
        uv = np.asarray(uv, dtype=float)
        return (
            (uv[..., 0] >= -0.5)
            & (uv[..., 0] <= self.width - 0.5)
            & (uv[..., 1] >= -0.5)
            & (uv[..., 1] <= self.height - 0.5)
        )

    def pixels_to_camera(self, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Back-project pixels ``(..., 2)`` with depths ``(...)`` [m] to camera-frame points."""
        uv = np.asarray(uv, dtype=float)
        z = np.asarray(depth_m, dtype=float)
        x = (uv[..., 0] - self.cx) / self.fx * z
        y = (uv[..., 1] - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=-1)

    def pixels_to_world(self, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Back-project pixels with depths [m] to world-frame points ``(..., 3)``."""
        return self.camera_to_world(self.pixels_to_camera(uv, depth_m))

    def camera_to_world(self, points_camera: np.ndarray) -> np.ndarray:
        T = self.T_wc
        return np.asarray(points_camera) @ T[:3, :3].T + T[:3, 3]

    def world_to_camera(self, points_world: np.ndarray) -> np.ndarray:
        T = self.T_wc
        return (np.asarray(points_world) - T[:3, 3]) @ T[:3, :3]

    def project_camera(self, points_camera: np.ndarray) -> np.ndarray:
        """Project camera-frame points ``(..., 3)`` to pixels ``(..., 2)`` (float)."""
        p = np.asarray(points_camera, dtype=float)
        z = p[..., 2]
        return np.stack([self.fx * p[..., 0] / z + self.cx, self.fy * p[..., 1] / z + self.cy], -1)

    def project_world(self, points_world: np.ndarray) -> np.ndarray:
        """Project world-frame points ``(..., 3)`` to pixels ``(..., 2)`` (float)."""
        return self.project_camera(self.world_to_camera(points_world))

    def depth_image_to_world(self, depth_m: np.ndarray) -> np.ndarray:
        """Lift a whole (H, W) depth image [m] to world points (H, W, 3); 0 depth gives NaN."""
        v, u = np.mgrid[0 : self.height, 0 : self.width]
        d = np.where(depth_m > 0, depth_m, np.nan)
        return self.pixels_to_world(np.stack([u, v], -1), d)
