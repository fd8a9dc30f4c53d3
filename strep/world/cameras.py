"""Camera mounts of the synthetic world: the fixed default one, or one sampled by seed.

A sampled camera stands where a person could put a tripod or a wall mount: around the
workspace at azimuth ``azimuth_deg`` (world xy, from +x, about the look-at point),
``elevation_deg`` above the horizontal and ``distance_m`` from the look-at point, with
the image x axis level (roll-free :func:`strep.scene.camera.look_at`), never behind the
back wall nor inside the robot's working volume. It is accepted only when, in the scene
it films, the manipulated object and the target are in the image, sizeable and mostly
unoccluded, and the points a VLM has to mark (target cues, the grasp anchors) are seen
directly (:func:`visibility`, a ray cast at a quarter of the image resolution): not
hidden, and not on a face seen at a grazing angle (|cos incidence| below the sensor's
``GRAZING_COS``, where the world's depth sensor drops most readings and lifting a cue
pixel is ill-conditioned). World frame = Panda base, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.scene import Camera
from strep.world.render import GRAZING_COS, look_at_camera
from strep.world.tasks.base import Layout, Task

#: Sampling ranges of a mount (a person's tripod or wall mount around the table).
AZIMUTH_DEG = (-150.0, 150.0)
ELEVATION_DEG = (22.0, 68.0)
DISTANCE_M = (0.75, 1.35)
#: look-at jitter around the workspace centre [m]
AIM_JITTER_M = 0.04
#: the back wall's face is at x = -0.375; a mount stays this far in front of it
MIN_X = -0.25
#: the robot's working volume: no mount within this xy radius of its base axis [m]
ROBOT_CLEARANCE_M = 0.45
#: acceptance: pixels (full resolution) of the manipulated object and the target body
MIN_OBJECT_PX = 500
MIN_TARGET_PX = 1500
#: acceptance: visible share of the body's silhouette rendered alone (occlusion by others;
#: a drawer's tray inside its cabinet counts as occluded: 0.55-0.6 from the default camera)
MIN_UNOCCLUDED = 0.45
#: a key point counts as seen when the ray towards it first hits within this distance
SEEN_TOL_M = 0.012
#: ray-cast subsampling of the image (4 = a quarter of the resolution)
STEP = 4


@dataclass(frozen=True)
class Mount:
    """Where a camera stands: spherical coordinates about ``aim`` (world, metres)."""

    azimuth_deg: float
    elevation_deg: float
    distance_m: float
    aim: tuple[float, float, float]

    @property
    def eye(self) -> np.ndarray:
        az, el = np.deg2rad(self.azimuth_deg), np.deg2rad(self.elevation_deg)
        d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        return np.asarray(self.aim) + self.distance_m * d

    def camera(self) -> Camera:
        return look_at_camera(tuple(self.eye), self.aim)

    def plausible(self) -> bool:
        """Not behind the wall, not in the robot's working volume, above the table."""
        e = self.eye
        return bool(e[0] >= MIN_X and np.hypot(e[0], e[1]) >= ROBOT_CLEARANCE_M and e[2] > 0.25)


@dataclass(frozen=True)
class Visibility:
    """What a camera sees of one layout; ``ok`` when every requirement holds."""

    object_px: int
    target_px: int
    object_unoccluded: float
    target_unoccluded: float
    in_frame: bool
    unseen_points: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return (
            self.in_frame
            and self.object_px >= MIN_OBJECT_PX
            and self.target_px >= MIN_TARGET_PX
            and self.object_unoccluded >= MIN_UNOCCLUDED
            and self.target_unoccluded >= MIN_UNOCCLUDED
            and not self.unseen_points
        )

    def why_not(self) -> str:
        parts = []
        if not self.in_frame:
            parts.append("a body leaves the image")
        if self.object_px < MIN_OBJECT_PX:
            parts.append(f"object {self.object_px} px < {MIN_OBJECT_PX}")
        if self.target_px < MIN_TARGET_PX:
            parts.append(f"target {self.target_px} px < {MIN_TARGET_PX}")
        if min(self.object_unoccluded, self.target_unoccluded) < MIN_UNOCCLUDED:
            parts.append("occluded")
        if self.unseen_points:
            parts.append("unseen: " + ", ".join(self.unseen_points))
        return "; ".join(parts) or "ok"


def _cast(scene: object, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t, gid, _ = _cast_normals(scene, origin, dirs)
    return t, gid


def _cast_normals(
    scene: object, origin: np.ndarray, dirs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(hit distance along each ray, geometry id, unit surface normal there)."""
    from strep._open3d import o3d

    rays = np.concatenate([np.broadcast_to(origin, dirs.shape), dirs], -1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))  # type: ignore[attr-defined]
    t = hit["t_hit"].numpy().astype(float)
    gid = hit["geometry_ids"].numpy().astype(np.int64)
    nrm = hit["primitive_normals"].numpy().astype(float)
    ok = np.isfinite(t) & (gid != o3d.t.geometry.RaycastingScene.INVALID_ID)
    return np.where(ok, t, np.inf), np.where(ok, gid, -1), nrm


def key_points(task: Task, layout: Layout, camera: Camera) -> dict[str, np.ndarray]:
    """World points a VLM must see: target cue points and the good grasp's anchor."""
    from strep.world.case import toward_camera

    cues = layout.cues
    pts: dict[str, np.ndarray] = {}
    if cues.point is not None:
        pts["target point"] = np.asarray(cues.point, float)
    if cues.surface is not None:
        pts["target surface"] = np.asarray(cues.surface.center, float)
    if cues.along is not None:
        pts["hinge cue (first)"] = np.asarray(cues.along[0], float)
        pts["hinge cue (last)"] = np.asarray(cues.along[-1], float)
    T = layout.poses[layout.manipulated]
    good = task.grasps(layout, toward_camera(camera, layout))[0]
    pts["good grasp anchor"] = T[:3, :3] @ good.anchor + T[:3, 3]
    return pts


def visibility(task: Task, layout: Layout, camera: Camera) -> Visibility:
    """Ray-cast ``layout`` from ``camera`` at 1/STEP resolution (see :class:`Visibility`)."""
    from strep.world.render import build_raycaster

    scene, ids = build_raycaster(layout.bodies, layout.pose_list())
    v, u = np.mgrid[STEP // 2 : camera.height : STEP, STEP // 2 : camera.width : STEP]
    d_cam = np.stack(
        [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(u.shape)], -1
    )
    T = camera.T_wc
    origin, dirs = T[:3, 3].copy(), d_cam @ T[:3, :3].T
    _, gid = _cast(scene, origin, dirs)
    body_of = np.array([bi for bi, _ in ids] + [-1])
    label = body_of[gid]  # gid -1 -> the appended -1
    scale = STEP * STEP
    counts: dict[str, tuple[int, float]] = {}
    in_frame = True
    for role, name in (("object", layout.manipulated), ("target", layout.cues.body)):
        bi = layout.index(name)
        px = int((label == bi).sum()) * scale
        # the body's silhouette alone, to tell occlusion from size
        alone, _ = build_raycaster([layout.bodies[bi]], [layout.poses[name]])
        _, g_alone = _cast(alone, origin, dirs)
        sil = int((g_alone >= 0).sum()) * scale
        if name != "table":  # the visible silhouette must not be cut by the image border
            m = label == bi
            border = m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any()
            in_frame = in_frame and not bool(border)
        counts[role] = (px, px / sil if sil else 0.0)
    unseen = []
    for what, p in key_points(task, layout, camera).items():
        uv = camera.project_world(p)
        zc = float(camera.world_to_camera(p)[2])
        if not (zc > 0.05 and 0 <= uv[0] < camera.width and 0 <= uv[1] < camera.height):
            unseen.append(what)
            continue
        ray = p - origin
        dist = float(np.linalg.norm(ray))
        t, _, nrm = _cast_normals(scene, origin, (ray / dist)[None])
        if t[0] < dist - SEEN_TOL_M:
            unseen.append(what)
        elif np.isfinite(t[0]) and abs(float(nrm[0] @ ray)) / dist < GRAZING_COS:
            # a face seen edge-on: the sensor drops most readings there and a pixel of
            # pointing error moves the lifted point by centimetres along the ray
            unseen.append(f"{what} (grazing view)")
    return Visibility(
        object_px=counts["object"][0],
        target_px=counts["target"][0],
        object_unoccluded=counts["object"][1],
        target_unoccluded=counts["target"][1],
        in_frame=in_frame,
        unseen_points=tuple(unseen),
    )


def _bbox_centre(layout: Layout, name: str) -> np.ndarray:
    T = layout.poses[name]
    v = np.concatenate([vv for vv, _ in layout.body(name).meshes]) @ T[:3, :3].T + T[:3, 3]
    return 0.5 * (v.min(0) + v.max(0))


def workspace_aim(layout: Layout) -> np.ndarray:
    """The point a camera aims at: midway between the centres of the manipulated body's
    and the target's bounding boxes (the target cue point for a target on the table)."""
    a = _bbox_centre(layout, layout.manipulated)
    if layout.target == "table":
        assert layout.cues.point is not None
        b = np.asarray(layout.cues.point, float)
    else:
        b = _bbox_centre(layout, layout.target)
    return 0.5 * (a + b)


def sample_mount(rng: np.random.Generator, aim: np.ndarray) -> Mount:
    """One plausible mount (rejection-sampled on :meth:`Mount.plausible`)."""
    for _ in range(1000):
        m = Mount(
            azimuth_deg=float(rng.uniform(*AZIMUTH_DEG)),
            elevation_deg=float(rng.uniform(*ELEVATION_DEG)),
            distance_m=float(rng.uniform(*DISTANCE_M)),
            aim=tuple(
                float(x) for x in np.asarray(aim) + rng.uniform(-AIM_JITTER_M, AIM_JITTER_M, 3)
            ),  # type: ignore[arg-type]
        )
        if m.plausible():
            return m
    raise RuntimeError("no plausible camera mount")  # pragma: no cover - ranges allow many


def sample_camera(
    task: Task, layout: Layout, rng: np.random.Generator, *, tries: int = 200
) -> tuple[Camera, Mount, int]:
    """A camera that sees ``layout`` (see the module docstring): (camera, mount, tries used).

    Raises RuntimeError when no mount of ``tries`` passes (never observed for the
    world's tasks; the property test in tests/world samples many seeds).
    """
    aim = workspace_aim(layout)
    last = ""
    for k in range(1, tries + 1):
        m = sample_mount(rng, aim)
        cam = m.camera()
        vis = visibility(task, layout, cam)
        if vis.ok:
            return cam, m, k
        last = vis.why_not()
    raise RuntimeError(f"no camera of {tries} sees the scene (last: {last})")
