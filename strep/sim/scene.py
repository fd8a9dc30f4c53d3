"""The deployment scene of a world case, built into the Panda's ``MjSpec``.

From the truth (:mod:`strep.world.truth`): the table is the plane z = 0 (as in the
bench's release settling, :mod:`strep.bench.physics`); every other body of the
deployment scene is built from the same primitives the world renders. The manipulated
body is

- a **free body** (apple, bottle, bar, sponge, lemon) with the bench's density and
  friction, rolling friction included;
- an **articulated fixture** part: the upper drawer on a prismatic joint along the
  cabinet's outward normal (range, damping and dry friction of a drawer slide), or the
  microwave door on a revolute joint about its hinge (range, damping, friction).

A compliant body (the sponge) is two bodies: the held part and its contact layer (the
scrub pad) on a slide joint along the body's z, sprung and damped by the foam between
them (:data:`COMPLIANT`): pressed onto the table, the layer gives like foam and pushes
back with k = E A / h times the compression, up to the foam's travel, where it bottoms
out. Everything else is static. Fixture parts do not collide with their own carcass (the
drawer tray runs inside the cabinet box). Frames: world = Panda base, metres; masses kg.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from strep.bench.checks import SPONGE_COMPLIANCE_M
from strep.bench.physics import DENSITY
from strep.geometry.target import pose_to_matrix
from strep.sim.panda import SCENE_CONAFFINITY, SCENE_CONTYPE, panda_spec
from strep.world.truth import BodyTruth, WorldTruth

Kind = Literal["free", "slide", "hinge"]

#: Sliding, torsional, rolling friction of static scene geoms and of the table (bench values).
STATIC_FRICTION = (0.9, 0.01, 0.001)
#: Free bodies: the bench's released-body friction (rolling friction for fruit and bottles).
FREE_FRICTION = (0.9, 0.01, 0.004)


@dataclass(frozen=True)
class Fixture:
    """Joint of an articulated part: type, body-frame axis, range, damping, dry friction."""

    kind: Kind
    axis_body: tuple[float, float, float]
    range: tuple[float, float]
    damping: float
    frictionloss: float
    mass_kg: float


#: The articulated tasks' moving part: a drawer on ball-bearing slides (x = pull
#: direction, 25 cm of travel, 5 N s/m, 1 N dry friction, 1.5 kg) and a microwave door
#: (hinge along body z; opening is negative yaw; 0.1 N m s/rad, 0.05 N m, 0.8 kg).
FIXTURES: dict[str, Fixture] = {
    "drawer_matching": Fixture("slide", (1.0, 0.0, 0.0), (-0.002, 0.25), 5.0, 1.0, 1.5),
    "microwave_opening": Fixture("hinge", (0.0, 0.0, 1.0), (-1.9, 0.01), 0.1, 0.05, 0.8),
}


@dataclass(frozen=True)
class FoamLayer:
    """A body's compliant contact layer: the ``pad`` part on a slide joint along body z,
    sprung by the ``foam`` part: stiffness k = E A / h (E the foam's compressive modulus,
    A its footprint, h its thickness), damping ``damping_ratio`` of critical for the
    pad's mass, travel ``travel_m`` (then the layer bottoms out on a joint limit)."""

    pad: str
    foam: str
    modulus_pa: float
    damping_ratio: float
    travel_m: float


#: Compliant bodies by label: a kitchen sponge's polyurethane foam (compressive modulus
#: ~20 kPa at small strain; a 95 x 62 mm, 25 mm thick foam gives k = 4.7 N/mm), the
#: scrub pad under it, and the bench's compliance window (SPONGE_COMPLIANCE_M).
COMPLIANT: dict[str, FoamLayer] = {
    "sponge": FoamLayer("scrub", "foam", 20e3, 0.7, SPONGE_COMPLIANCE_M),
}
#: Collision bits of a foam layer: the scene and the table, not the robot (the fingers
#: hold the body above it; the layer's motion is inside the foam they squeeze).
PAD_CONTYPE, PAD_CONAFFINITY = 4, 1


def foam_stiffness(body: BodyTruth, layer: FoamLayer) -> float:
    """k = E A / h of ``layer``'s foam part (N/m): A its x-y footprint, h its z size."""
    foam = next(p for p in body.parts if p.name == layer.foam)
    sx, sy, sz = foam.size
    return float(layer.modulus_pa * sx * sy / sz)


#: Static bodies an articulated part may overlap (its carcass and neighbours).
FIXTURE_EXCLUDES = {
    "drawer_matching": ("cabinet", "lower_drawer"),
    "microwave_opening": ("microwave",),
}


@dataclass
class SimScene:
    """A compiled MuJoCo model of robot + scene and the indices the executor needs."""

    model: Any
    truth: WorldTruth
    manipulated: str
    kind: Kind
    body_id: int
    qpos_adr: int
    dof_adr: int
    T_body_obj: np.ndarray
    robot_geoms: frozenset[int]
    finger_geoms: frozenset[int]
    object_geoms: frozenset[int]
    static_bodies: dict[str, int] = field(default_factory=dict)
    table_geom: int = -1
    arm_dofs: np.ndarray = field(default_factory=lambda: np.arange(7))
    #: qpos address of a compliant body's foam joint (-1: rigid) and its stiffness, N/m
    foam_qpos_adr: int = -1
    foam_stiffness_n_per_m: float = 0.0


def _quat_wxyz(R: np.ndarray) -> list[float]:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return [float(w), float(x), float(y), float(z)]


def _volume(shape: str, size: list[float]) -> float:
    if shape == "box":
        return float(np.prod(size))
    if shape == "cylinder":
        return float(np.pi * size[0] ** 2 * size[1])
    if shape == "sphere":
        return float(4.0 / 3.0 * np.pi * size[0] ** 3)
    return float(4.0 / 3.0 * np.pi * np.prod(size))


def _add_geoms(
    mj_body: Any,
    body: BodyTruth,
    *,
    friction: tuple[float, float, float],
    condim: int,
    mass_kg: float | None = None,
    parts: tuple[str, ...] | None = None,
) -> list[Any]:
    """The body's primitives (those named in ``parts``, default all) as MuJoCo geoms
    (``mass_kg`` split by volume, else density); returns the geom specs."""
    import mujoco

    chosen = [p for p in body.parts if parts is None or p.name in parts]
    volumes = [_volume(p.shape, p.size) for p in chosen]
    total = sum(volumes)
    made = []
    for part, vol in zip(chosen, volumes, strict=True):
        T = pose_to_matrix(part.pose)
        g = mj_body.add_geom()
        g.name = f"{body.name}_{part.name}"
        if part.shape == "box":
            g.type = mujoco.mjtGeom.mjGEOM_BOX
            g.size = [v / 2 for v in part.size]
        elif part.shape == "cylinder":
            g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            g.size = [part.size[0], part.size[1] / 2, 0.0]
        elif part.shape == "sphere":
            g.type = mujoco.mjtGeom.mjGEOM_SPHERE
            g.size = [part.size[0], 0.0, 0.0]
        else:
            g.type = mujoco.mjtGeom.mjGEOM_ELLIPSOID
            g.size = list(part.size)
        g.pos = T[:3, 3].tolist()
        g.quat = _quat_wxyz(T[:3, :3])
        g.friction = list(friction)
        g.condim = condim
        g.contype, g.conaffinity = SCENE_CONTYPE, SCENE_CONAFFINITY
        if mass_kg is not None:
            g.mass = mass_kg * vol / total
        else:
            g.density = DENSITY
        made.append(g)
    return made


def _add_foam_layer(spec_body: Any, body: BodyTruth, layer: FoamLayer) -> tuple[str, float]:
    """The held part's geoms on ``spec_body`` and the pad on its sprung slide joint.

    Returns the joint's name and its stiffness, N/m.
    """
    import mujoco

    held = tuple(p.name for p in body.parts if p.name != layer.pad)
    _add_geoms(spec_body, body, friction=FREE_FRICTION, condim=6, parts=held)
    pad = spec_body.add_body()
    pad.name = f"{body.name}_{layer.pad}_layer"
    (g,) = _add_geoms(pad, body, friction=FREE_FRICTION, condim=6, parts=(layer.pad,))
    g.contype, g.conaffinity = PAD_CONTYPE, PAD_CONAFFINITY
    part = next(p for p in body.parts if p.name == layer.pad)
    mass = DENSITY * _volume(part.shape, part.size)
    k = foam_stiffness(body, layer)
    j = pad.add_joint()
    j.name = f"{body.name}_foam"
    j.type = mujoco.mjtJoint.mjJNT_SLIDE
    j.axis = [0.0, 0.0, 1.0]
    j.limited = True
    j.range = [0.0, layer.travel_m]
    j.stiffness = [k, 0.0, 0.0]
    j.damping = [2.0 * layer.damping_ratio * float(np.sqrt(k * mass)), 0.0, 0.0]
    return j.name, k


def _add_table_and_statics(world: Any, truth: WorldTruth) -> None:
    """The table plane z = 0 and every static body of the deployment scene (all but the
    manipulated body and the table), each at its deployment pose."""
    import mujoco

    table = world.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_PLANE
    table.size = [2.0, 2.0, 0.1]
    table.friction = list(STATIC_FRICTION)
    table.condim = 4
    table.contype, table.conaffinity = SCENE_CONTYPE, SCENE_CONAFFINITY
    name = truth.deploy.manipulated
    for other, pose in truth.deploy.poses.items():
        if other in (name, "table") or other not in truth.bodies:
            continue
        T = pose_to_matrix(pose)
        b = world.add_body()
        b.name = other
        b.pos = T[:3, 3].tolist()
        b.quat = _quat_wxyz(T[:3, :3])
        _add_geoms(b, truth.bodies[other], friction=STATIC_FRICTION, condim=4)


def _add_fixture_part(spec: Any, body: Any, truth: WorldTruth, fixture: Fixture) -> None:
    """The articulated part on ``body``: its slide or hinge joint, its geoms (the
    fixture's mass split by volume) and no contact with its carcass and neighbours."""
    import mujoco

    name = truth.deploy.manipulated
    j = body.add_joint()
    j.name = f"{name}_joint"
    j.type = mujoco.mjtJoint.mjJNT_SLIDE if fixture.kind == "slide" else mujoco.mjtJoint.mjJNT_HINGE
    j.axis = list(fixture.axis_body)
    j.limited = True
    j.range = list(fixture.range)
    j.damping = [fixture.damping, 0.0, 0.0]
    j.frictionloss = fixture.frictionloss
    _add_geoms(
        body, truth.bodies[name], friction=STATIC_FRICTION, condim=4, mass_kg=fixture.mass_kg
    )
    for other in FIXTURE_EXCLUDES[truth.task]:
        if other in truth.deploy.poses:
            ex = spec.add_exclude()
            ex.bodyname1, ex.bodyname2 = name, other


def _add_manipulated(spec: Any, truth: WorldTruth) -> tuple[Kind, str | None, float]:
    """The manipulated body at its deployment pose: a free body (with its foam layer if
    it is compliant) or an articulated fixture part. Returns its kind, the foam joint's
    name (None: rigid) and the foam's stiffness, N/m."""
    name = truth.deploy.manipulated
    T0 = truth.pose(name, "deploy")
    body = spec.worldbody.add_body()
    body.name = name
    body.pos = T0[:3, 3].tolist()
    body.quat = _quat_wxyz(T0[:3, :3])
    fixture = FIXTURES.get(truth.task)
    layer = COMPLIANT.get(truth.bodies[name].label)
    foam_joint, foam_k = None, 0.0
    if fixture is not None:
        _add_fixture_part(spec, body, truth, fixture)
        return fixture.kind, foam_joint, foam_k
    body.add_freejoint()
    if layer is not None:
        foam_joint, foam_k = _add_foam_layer(body, truth.bodies[name], layer)
    else:
        _add_geoms(body, truth.bodies[name], friction=FREE_FRICTION, condim=6)
    return "free", foam_joint, foam_k


def build_scene(truth: WorldTruth) -> SimScene:
    """Robot + deployment scene of ``truth`` as a compiled MuJoCo model."""
    spec = panda_spec()
    _add_table_and_statics(spec.worldbody, truth)
    kind, foam_joint, foam_k = _add_manipulated(spec, truth)
    name = truth.deploy.manipulated
    T0 = truth.pose(name, "deploy")
    model = spec.compile()
    bid = model.body(name).id
    jid = model.body_jntadr[bid]
    geoms = np.arange(model.ngeom)
    gbody = model.geom_bodyid
    robot = {int(g) for g in geoms if model.body(gbody[g]).name.startswith("panda_")}
    fingers = {
        int(g)
        for g in geoms
        if model.body(gbody[g]).name in ("panda_leftfinger", "panda_rightfinger")
    }
    T_world_obj0 = truth.object_frame("deploy")
    # the manipulated body and its foam layer (a child body) are the object
    own = {int(bid)} | {b for b in range(model.nbody) if model.body_parentid[b] == bid}
    foam_adr = int(model.jnt_qposadr[model.joint(foam_joint).id]) if foam_joint else -1
    return SimScene(
        model=model,
        truth=truth,
        manipulated=name,
        kind=kind,
        body_id=int(bid),
        qpos_adr=int(model.jnt_qposadr[jid]),
        dof_adr=int(model.jnt_dofadr[jid]),
        T_body_obj=np.linalg.inv(T0) @ T_world_obj0,
        robot_geoms=frozenset(robot),
        finger_geoms=frozenset(fingers),
        object_geoms=frozenset(int(g) for g in geoms if int(gbody[g]) in own),
        static_bodies={
            n: int(model.body(n).id)
            for n in truth.deploy.poses
            if n not in (name, "table") and n in truth.bodies
        },
        table_geom=int(model.geom("table").id),
        foam_qpos_adr=foam_adr,
        foam_stiffness_n_per_m=foam_k,
    )
