"""Physics after release: MuJoCo settles the released object on the deployment scene.

The benchmark's criteria for placement tasks are physical (the apple stays on the plate,
the bottle stays upright). From the release pose of the manipulated body, MuJoCo
simulates it as a free body among the scene's static bodies (rebuilt from the truth's
primitives) on the table plane z = 0, and reports where it comes to rest.
Frames: world = Panda base, metres; poses are T_world_body (4, 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from strep.geometry.target import pose_to_matrix
from strep.world.truth import BodyTruth, WorldTruth

#: Density of the released object, kg/m^3 (a filled bottle, an apple, a wooden bar).
DENSITY = 700.0


@dataclass(frozen=True)
class SettleResult:
    """Final pose of the released body and whether it came to rest."""

    T_world_body: np.ndarray
    at_rest: bool
    max_speed_end: float
    trajectory: np.ndarray  # (S, 4, 4) body poses during the simulation


def _quat_wxyz(R: np.ndarray) -> str:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return f"{w:.9f} {x:.9f} {y:.9f} {z:.9f}"


def _geoms(body: BodyTruth, *, dynamic: bool) -> str:
    out = []
    for part in body.parts:
        T = pose_to_matrix(part.pose)
        pos = " ".join(f"{v:.9f}" for v in T[:3, 3])
        quat = _quat_wxyz(T[:3, :3])
        if part.shape == "box":
            size = " ".join(f"{v / 2:.9f}" for v in part.size)
            kind = "box"
        elif part.shape == "cylinder":
            size = f"{part.size[0]:.9f} {part.size[1] / 2:.9f}"
            kind = "cylinder"
        elif part.shape == "sphere":
            size = f"{part.size[0]:.9f}"
            kind = "sphere"
        else:
            size = " ".join(f"{v:.9f}" for v in part.size)
            kind = "ellipsoid"
        # the released body gets rolling friction (condim 6): fruit and bottles are not
        # ideal rigid spheres and cylinders that roll forever on a flat plate
        extra = (
            f' density="{DENSITY}" condim="6" friction="0.9 0.01 0.004"'
            if dynamic
            else (' condim="4" friction="0.9 0.01 0.001"')
        )
        out.append(
            f'<geom name="{body.name}_{part.name}" type="{kind}" size="{size}" pos="{pos}" '
            f'quat="{quat}"{extra}/>'
        )
    return "\n".join(out)


def scene_xml(truth: WorldTruth, body_name: str, T_world_body: np.ndarray) -> str:
    """MJCF of the deployment scene with ``body_name`` free at ``T_world_body``."""
    static = []
    for name, pose in truth.deploy.poses.items():
        if name in (body_name, "table") or name not in truth.bodies:
            continue
        T = pose_to_matrix(pose)
        pos = " ".join(f"{v:.9f}" for v in T[:3, 3])
        static.append(
            f'<body name="{name}" pos="{pos}" quat="{_quat_wxyz(T[:3, :3])}">'
            f"{_geoms(truth.bodies[name], dynamic=False)}</body>"
        )
    pos = " ".join(f"{v:.9f}" for v in T_world_body[:3, 3])
    return f"""<mujoco model="strep_release">
  <option timestep="0.002" gravity="0 0 -9.81" integrator="implicitfast"/>
  <worldbody>
    <geom name="table" type="plane" size="2 2 0.1" friction="0.9 0.01 0.001" condim="4"/>
    {"".join(static)}
    <body name="released" pos="{pos}" quat="{_quat_wxyz(T_world_body[:3, :3])}">
      <freejoint/>
      {_geoms(truth.bodies[body_name], dynamic=True)}
    </body>
  </worldbody>
</mujoco>"""


def settle(
    truth: WorldTruth,
    body_name: str,
    T_world_body_release: np.ndarray,
    *,
    duration_s: float = 2.5,
    linear_velocity: np.ndarray | None = None,
) -> SettleResult:
    """Simulate the released body for ``duration_s`` and return where it rests."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(scene_xml(truth, body_name, T_world_body_release))
    data = mujoco.MjData(model)
    if linear_velocity is not None:
        data.qvel[:3] = linear_velocity
    steps = round(duration_s / model.opt.timestep)
    poses = []
    for i in range(steps):
        mujoco.mj_step(model, data)
        if i % 25 == 0:
            poses.append(_pose_of(data))
    final = _pose_of(data)
    speed = float(np.linalg.norm(data.qvel[:3]))
    # at rest: it has not travelled more than 5 mm over the last 0.5 s (a rounded body may
    # keep rocking in place, which is not leaving the support)
    history = np.stack(poses) if poses else final[None]
    back = max(1, round(0.5 / (25 * model.opt.timestep)))
    drift = float(np.linalg.norm(final[:3, 3] - history[-min(back, len(history))][:3, 3]))
    return SettleResult(
        T_world_body=final,
        at_rest=drift < 0.005,
        max_speed_end=speed,
        trajectory=history,
    )


def _pose_of(data: object) -> np.ndarray:
    qpos = np.asarray(data.qpos)  # type: ignore[attr-defined]
    T = np.eye(4)
    T[:3, 3] = qpos[:3]
    w, x, y, z = qpos[3:7]
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    return T
