"""Collisions of an executed plan with the scene, the same check for every method.

The robot's links (the exact collision meshes of example-robot-data) and the held object
(its exact primitives) against every static body of the deployment scene, which the world builds
from exact primitives (box, cylinder, sphere, ellipsoid): plate, board, drawer cabinet
and the other drawer, microwave body, shelf, distractors, the table's wall. Coal (hpp-fcl):
a link's convex hull first (GJK/EPA signed distance, a cheap conservative test); where the
hull penetrates, the exact mesh's triangles against the primitive give the depth.

The robot is also checked against the manipulated body's own parts other than the one
it grasps (a finger turned into the drawer front beside the handle it holds); the grasped
part itself is never checked against the robot.

Not checked here: the table top (the link-height check of :mod:`strep.bench.robot_checks`
and the task checks' contact rules handle it), the robot's base against the table's
robot mount, the robot against the grasped part of the manipulated body, and, for
articulated tasks, the held body against its own fixture (the drawer slides inside its
cabinet; the task check judges that motion). Frames: world = Panda base, metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from strep.geometry.target import pose_to_matrix
from strep.world.truth import PrimitiveTruth, WorldTruth

#: Penetration tolerated before a contact counts as a collision, metres (the same 5 mm as
#: the table check: resampling, mesh tessellation, a finger brushing a surface).
SCENE_TOLERANCE_M = 0.005
#: Scene parts never checked (see the module docstring): (body, part).
SKIPPED_PARTS = (("table", "top"), ("table", "robot_base"))
#: Links that stand on the table's robot mount.
BASE_LINKS = ("panda_link0", "panda_link1")


def _tcp_frame() -> tuple[str, float]:
    """The Panda's TCP frame name and jaw maximum (the fingers' locked opening), m."""
    from strep.optimize.robot import load_panda

    panda = load_panda()
    return str(panda.model.frames[panda.tcp_frame_id].name), float(panda.gripper_max_opening)


def _placements(
    model: Any,
    data: Any,
    geom: Any,
    gdata: Any,
    hulls: list[tuple[int, str, Any, Any]],
    q: np.ndarray,
    open_m: float | None,
) -> dict[int, np.ndarray]:
    """World placement (4, 4) of every checked geometry at ``q``, the fingers moved along
    the TCP y axis from their locked (fully open) position to the opening ``open_m``."""
    import pinocchio as pin

    pin.updateGeometryPlacements(model, data, geom, gdata, q)
    out = {g: np.asarray(gdata.oMg[g].homogeneous) for g, _, _, _ in hulls}
    if open_m is None:
        return out
    frame, jaw = _tcp_frame()
    fid = model.getFrameId(frame)
    pin.updateFramePlacement(model, data, fid)
    T_tcp = np.asarray(data.oMf[fid].homogeneous)
    y = T_tcp[:3, 1]
    for g, link, _, _ in hulls:
        if "finger" not in link:
            continue
        side = np.sign(float((out[g][:3, 3] - T_tcp[:3, 3]) @ y))
        T = out[g].copy()
        T[:3, 3] += side * 0.5 * (float(open_m) - jaw) * y
        out[g] = T
    return out


@dataclass
class SceneCollisions:
    """Collisions found: readable ``violations``, the number of checked samples in
    collision per kind, and the deepest penetration (m, positive = into the body)."""

    violations: list[str] = field(default_factory=list)
    robot_samples: int = 0
    object_samples: int = 0
    max_penetration_m: float = 0.0
    checked_samples: int = 0

    @property
    def ok(self) -> bool:
        return not self.violations


def primitive_shape(part: PrimitiveTruth) -> Any:
    """The coal shape of a world primitive (sizes as in :mod:`strep.world.bodies`)."""
    import coal

    size = [float(v) for v in part.size]
    if part.shape == "box":
        return coal.Box(*size)
    if part.shape == "cylinder":
        return coal.Cylinder(size[0], size[1])
    if part.shape == "sphere":
        return coal.Sphere(size[0])
    return coal.Ellipsoid(*size)


def static_parts(truth: WorldTruth) -> list[tuple[str, Any, np.ndarray]]:
    """(``body/part``, shape, T_world_part) of every static scene part that is checked."""
    out = []
    for name, pose in truth.deploy.poses.items():
        if name == truth.deploy.manipulated or name not in truth.bodies:
            continue
        T_body = pose_to_matrix(pose)
        for part in truth.bodies[name].parts:
            if (name, part.name) in SKIPPED_PARTS:
                continue
            out.append(
                (f"{name}/{part.name}", primitive_shape(part), T_body @ pose_to_matrix(part.pose))
            )
    return out


@lru_cache(maxsize=1)
def _robot_hulls() -> tuple[Any, Any, list[tuple[int, str, Any, Any]]]:
    """Reduced model, geometry model and (index, name, convex hull, exact mesh or None)
    of every link."""
    from strep.bench.robot_checks import _collision_setup

    model, geom, names = _collision_setup()
    hulls = []
    for g, obj in enumerate(geom.geometryObjects):
        if any(obj.name.startswith(b) for b in BASE_LINKS):
            continue
        shape, mesh = obj.geometry, None
        if hasattr(shape, "buildConvexRepresentation"):
            mesh = shape
            shape.buildConvexRepresentation(False)
            shape = shape.convex
        hulls.append((g, names[g].rsplit("_", 1)[0], shape, mesh))
    return model, geom, hulls


def _tf(T: np.ndarray) -> Any:
    import coal

    return coal.Transform3s(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def _signed_distance(a: Any, Ta: Any, b: Any, Tb: Any) -> float:
    import coal

    return float(coal.distance(a, Ta, b, Tb, coal.DistanceRequest(), coal.DistanceResult()))


def _mesh_depth(mesh: Any, Tm: Any, b: Any, Tb: Any) -> float:
    """Deepest penetration of the exact mesh's triangles into the primitive, m (0: none)."""
    import coal

    req = coal.CollisionRequest()
    req.num_max_contacts = 1000
    req.enable_contact = True
    res = coal.CollisionResult()
    if not coal.collide(mesh, Tm, b, Tb, req, res):
        return 0.0
    return float(max(-c.penetration_depth for c in res.getContacts()))


def _own_parts(
    body_parts: list[tuple[str, Any, np.ndarray]],
    hulls: list[tuple[int, str, Any, Any]],
    model: Any,
    data: Any,
    geom: Any,
    gdata: Any,
    q: np.ndarray,
    T_world_obj: np.ndarray,
    grasp_index: int,
    open_m: float | None = None,
) -> list[tuple[str, Any, np.ndarray]]:
    """The manipulated body's parts the robot must not enter: all but the grasped one.

    The grasped part is the one both fingers are nearest to at the grasp sample (the
    smallest of the two fingers' signed distances' maximum): a handle between the jaws,
    not the drawer front one finger was turned into. A one-part body has nothing to check.
    Each part is given in the object frame (``body_parts``: name, shape, T_obj_part)."""
    fingers = [(g, shape) for g, link, shape, _ in hulls if "finger" in link]
    if len(body_parts) < 2 or len(fingers) < 2:
        return []
    k = min(max(grasp_index, 0), len(q) - 1)
    placed = _placements(model, data, geom, gdata, hulls, q[k], open_m)
    worst = []
    for _, pshape, T_obj_part in body_parts:
        Ts = _tf(T_world_obj[k] @ T_obj_part)
        worst.append(
            max(_signed_distance(shape, _tf(placed[g]), pshape, Ts) for g, shape in fingers)
        )
    grasped = int(np.argmin(worst))
    return [p for j, p in enumerate(body_parts) if j != grasped]


def _manipulated_parts(truth: WorldTruth) -> list[tuple[str, Any, np.ndarray]]:
    """(``body/part``, shape, T_obj_part) of every part of the manipulated body, in the
    deployment object frame."""
    name = truth.deploy.manipulated
    T_obj_body = np.linalg.inv(truth.object_frame("deploy")) @ truth.pose(name, "deploy")
    return [
        (f"{name}/{p.name}", primitive_shape(p), T_obj_body @ pose_to_matrix(p.pose))
        for p in truth.bodies[name].parts
    ]


def _robot_hits(
    out: SceneCollisions,
    first: dict[str, str],
    hulls: list[tuple[int, str, Any, Any]],
    placed: dict[int, np.ndarray],
    scene: list[tuple[str, Any, Any]],
    own_now: list[tuple[str, Any, Any]],
    t_s: float,
) -> bool:
    """Whether a link at its placement ``placed`` penetrates a static part (``scene``) or
    a part of the grasped body beside the grasped one (``own_now``) by more than the
    tolerance at time ``t_s``; records the deepest penetration in ``out`` and the first
    hit of each kind (``robot``, ``own``) in ``first``."""
    hit = False
    for g, link, shape, mesh in hulls:
        T_link = _tf(placed[g])
        for kind, parts in (("robot", scene), ("own", own_now)):
            for part_name, sshape, Ts in parts:
                d = _signed_distance(shape, T_link, sshape, Ts)
                if d < -SCENE_TOLERANCE_M and mesh is not None:
                    d = -_mesh_depth(mesh, T_link, sshape, Ts)
                if d >= -SCENE_TOLERANCE_M:
                    continue
                hit = True
                out.max_penetration_m = max(out.max_penetration_m, -d)
                beside = (
                    ", a part of the grasped body beside the grasped part" if kind == "own" else ""
                )
                first.setdefault(
                    kind, f"{link} / {part_name}{beside} ({-d * 1000:.0f} mm) at t={t_s:.2f} s"
                )
    return hit


def _object_hits(
    out: SceneCollisions,
    first: dict[str, str],
    held: str,
    held_parts: list[tuple[Any, np.ndarray]],
    T_world_obj: np.ndarray,
    scene: list[tuple[str, Any, Any]],
    t_s: float,
) -> bool:
    """Whether a part of the held object (``held_parts``: shape, T_obj_part; object frame
    ``T_world_obj`` (4, 4)) penetrates a static part by more than the tolerance at time
    ``t_s``; records the deepest penetration and the first ``object`` hit."""
    hit = False
    for oshape, T_obj_part in held_parts:
        T_o = _tf(T_world_obj @ T_obj_part)
        for part_name, sshape, Ts in scene:
            d = _signed_distance(oshape, T_o, sshape, Ts)
            if d < -SCENE_TOLERANCE_M:
                hit = True
                out.max_penetration_m = max(out.max_penetration_m, -d)
                first.setdefault(
                    "object",
                    f"held {held} / {part_name} ({-d * 1000:.0f} mm) at t={t_s:.2f} s",
                )
    return hit


def _add_violations(out: SceneCollisions, first: dict[str, str]) -> None:
    """The first hit of each kind as ``out``'s readable violations."""
    if "robot" in first:
        out.violations.append(
            f"scene collision: {first['robot']} ({out.robot_samples} checked samples)"
        )
    if "own" in first:
        out.violations.append(f"scene collision: {first['own']}")
    if "object" in first:
        out.violations.append(
            f"scene collision: {first['object']} ({out.object_samples} checked samples)"
        )


def check_scene_collisions(
    truth: WorldTruth,
    t: np.ndarray,
    q: np.ndarray,
    T_world_obj: np.ndarray,
    grasp_index: int,
    release_index: int,
    *,
    every: int = 5,
    open_m: float | None = None,
) -> SceneCollisions:
    """Robot links and the held object against the static scene on every ``every``-th
    sample (and the last). ``T_world_obj`` (M, 4, 4) the object frame per sample; the
    object is checked while held (``grasp_index`` to ``release_index``). ``open_m``: the
    widest opening the plan commands, m; the fingers are checked at it on every sample
    (None: at the jaw maximum, where the model locks them), never closer together: a
    conservative stand-in for fingers that close on the grasped part while held."""
    import pinocchio as pin

    out = SceneCollisions()
    scene = [(n, s, _tf(T)) for n, s, T in static_parts(truth)]
    if not scene:
        return out
    model, geom, hulls = _robot_hulls()
    data = model.createData()
    gdata = pin.GeometryData(geom)
    articulated = "T_world_fixture" in truth.deploy.success
    body_parts = _manipulated_parts(truth)
    held_parts = [] if articulated else [(s, T) for _, s, T in body_parts]
    own = _own_parts(
        body_parts, hulls, model, data, geom, gdata, q, T_world_obj, grasp_index, open_m
    )
    first: dict[str, str] = {}
    samples = sorted({*range(0, len(q), every), len(q) - 1})
    out.checked_samples = len(samples)
    for i in samples:
        placed = _placements(model, data, geom, gdata, hulls, q[i], open_m)
        own_now = [(n, sh, _tf(T_world_obj[i] @ T)) for n, sh, T in own]
        hit_robot = _robot_hits(out, first, hulls, placed, scene, own_now, t[i])
        hit_object = False
        if held_parts and grasp_index <= i <= release_index:
            hit_object = _object_hits(
                out, first, truth.deploy.manipulated, held_parts, T_world_obj[i], scene, t[i]
            )
        out.robot_samples += int(hit_robot)
        out.object_samples += int(hit_object)
    _add_violations(out, first)
    return out
