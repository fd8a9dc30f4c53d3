"""Synthetic object references and grasps for tests, benchmarks and examples.

``placement_reference``: a realistic upright placement — lift the object from its
start pose, carry it ``distance`` along world x, lower it onto a plate — as an
:class:`ObjectReference` with a transition (approach of the plate, lambda_m = 0.03)
and a retain_video placing phase with an upright axis constraint (object z aligned with
world z). ``top_grasps`` gives top-down TCP poses around the object's vertical axis.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from strep.transfer.reference import ObjectReference, PhaseSpec
from strep.vocab import MotionSource, OrientationMode, Relation


def _smoothstep(s: np.ndarray) -> np.ndarray:
    return s * s * s * (10 - 15 * s + 6 * s * s)  # quintic, zero velocity/accel at ends


def placement_trajectory(
    T_world_obj0: np.ndarray,
    n_samples: int,
    *,
    distance: float = 0.30,
    lift: float = 0.12,
    drop: float = 0.0,
    yaw_total: float = 0.0,
) -> np.ndarray:
    """(N, 4, 4) lift (first third), carry ``distance`` in +x (middle), lower (last third).

    ``drop``: final height change relative to the start (e.g. a plate top, m);
    ``yaw_total``: rotation about world z accumulated over the motion, rad.
    """
    u = np.linspace(0.0, 1.0, n_samples)
    z = np.where(
        u < 1 / 3,
        lift * _smoothstep(np.clip(3 * u, 0, 1)),
        np.where(u < 2 / 3, lift, lift + (drop - lift) * _smoothstep(np.clip(3 * u - 2, 0, 1))),
    )
    x = distance * _smoothstep(np.clip(3 * u - 1, 0, 1))
    yaw = yaw_total * _smoothstep(u)
    out = np.repeat(np.asarray(T_world_obj0, float)[None], n_samples, axis=0)
    R0 = T_world_obj0[:3, :3]
    out[:, :3, :3] = Rotation.from_euler("z", yaw[:, None]).as_matrix() @ R0
    out[:, :3, 3] = T_world_obj0[:3, 3] + np.stack([x, np.zeros_like(x), z], axis=1)
    return out


def placement_reference(
    T_world_obj0: np.ndarray,
    *,
    n_samples: int = 120,
    fps: float = 30.0,
    distance: float = 0.30,
    lift: float = 0.12,
    drop: float = 0.0,
    yaw_total: float = 0.0,
    place_mode: OrientationMode = OrientationMode.axis_constrained,
    transition_fraction: float = 0.5,
) -> ObjectReference:
    """Placement as an ObjectReference: ``transition`` then ``place`` (retain_video)."""
    T = placement_trajectory(
        T_world_obj0, n_samples, distance=distance, lift=lift, drop=drop, yaw_total=yaw_total
    )
    n_tr = round(transition_fraction * n_samples)
    phase = np.where(np.arange(n_samples) < n_tr, 0, 1)
    approach = PhaseSpec(name="approach", motion=MotionSource.transition, mode=OrientationMode.free)
    if place_mode == OrientationMode.axis_constrained:
        place = PhaseSpec(
            name="place",
            motion=MotionSource.retain_video,
            mode=place_mode,
            axis_object=np.array([0.0, 0.0, 1.0]),
            axis_world=np.array([0.0, 0.0, 1.0]),
            relation=Relation.aligned,
        )
    else:
        place = PhaseSpec(name="place", motion=MotionSource.retain_video, mode=place_mode)
    return ObjectReference(T_world_obj=T, phase=phase, phases=(approach, place), fps=fps)


def top_grasps(T_world_obj0: np.ndarray, n: int, *, height: float = 0.0) -> list[np.ndarray]:
    """n top-down TCP poses at the object origin (+``height``), yaw spread over 180 deg.

    TCP z (approach) points down; jaws open along the TCP y axis, rotated about z.
    """
    poses = []
    for k in range(n):
        yaw = np.pi * k / max(n, 1)
        R = Rotation.from_euler("z", yaw).as_matrix() @ np.diag([1.0, -1.0, -1.0])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = T_world_obj0[:3, 3] + np.array([0.0, 0.0, height])
        poses.append(T)
    return poses


def box_points(half_extents: tuple[float, float, float], n_per_axis: int = 5) -> np.ndarray:
    """(K, 3) points on the surface grid of a box centred at the object origin."""
    g = [np.linspace(-h, h, n_per_axis) for h in half_extents]
    pts = np.array(np.meshgrid(*g, indexing="ij")).reshape(3, -1).T
    on_surface = np.any(np.isclose(np.abs(pts), np.array(half_extents)), axis=1)
    return pts[on_surface]
