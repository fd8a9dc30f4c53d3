"""Execute a plan in the simulated scene and record what the robot and the world did.

The plan is streamed at its own rate: at every simulation step (1 ms) the controller
reads the reference interpolated between the plan's knots (:mod:`strep.sim.control`);
the gripper follows the plan's gripper channel at the hand's finger speed with its
force saturating at the continuous grip force. Before the first knot the controller
holds ``q[0]`` for ``preroll_s`` while the scene settles (not recorded); after the last
knot it holds the final configuration for ``settle_s``. Recording happens at the plan's
knots (and at the same rate during settling): joints, commanded torques, finger
opening, TCP pose, the manipulated body's pose and joint value, and contact forces.
MuJoCo is deterministic: the same plan and scene give the same record, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from strep.optimize.robot import load_panda
from strep.sim.control import PlanStream, joint_torque, reference_at, speed_limited
from strep.sim.panda import (
    JOINT_KD,
    JOINT_KP,
    TORQUE_LIMITS,
    TORQUE_RATE_LIMIT,
    finger_speed,
    finger_target,
)
from strep.sim.scene import SimScene


@dataclass(frozen=True)
class SimRecord:
    """What happened, sampled at ``t`` (K,) s (the plan's knots, then settling).

    ``q`` (K, 7) rad, ``qd`` (K, 7) rad/s and ``q_ref`` (K, 7) the reference; ``tau`` (K, 7)
    N m commanded torque, ``saturated`` (K,) whether a torque limit clipped it; ``finger``
    (K,) jaw opening m; ``tcp`` (K, 4, 4) T_world_tcp; ``body`` (K, 4, 4) T_world_body of
    the manipulated body, ``joint`` (K,) its fixture joint value (m or rad; 0 for a free
    body); forces, N: ``grip_force`` (K,) the squeeze, half the fingers' summed normal force
    on the body, ``hand_force`` (K, 3) world force of the whole hand on the body,
    ``support_force`` (K,) normal force of the body on the table and static bodies,
    ``collision_force`` (K,) normal force of robot geoms on anything but the manipulated
    body (plus finger contacts with other bodies), ``collision_with`` the bodies touched
    that way. ``plan_samples`` = number of plan knots (the rest is settling).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    tau: np.ndarray
    saturated: np.ndarray
    finger: np.ndarray
    tcp: np.ndarray
    body: np.ndarray
    joint: np.ndarray
    grip_force: np.ndarray
    hand_force: np.ndarray
    support_force: np.ndarray
    collision_force: np.ndarray
    collision_with: tuple[str, ...]
    plan_samples: int
    sim_steps: int

    def arrays(self) -> dict[str, np.ndarray]:
        """The record as npz arrays (``collision_with`` as a string array)."""
        out = {
            k: np.asarray(getattr(self, k))
            for k in (
                "t",
                "q",
                "qd",
                "q_ref",
                "tau",
                "saturated",
                "finger",
                "tcp",
                "body",
                "joint",
                "grip_force",
                "hand_force",
                "support_force",
                "collision_force",
            )
        }
        out["collision_with"] = np.array(self.collision_with, dtype=str)
        out["plan_samples"] = np.array(self.plan_samples)
        return out


def _pose(xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(xmat).reshape(3, 3)
    T[:3, 3] = xpos
    return T


def _contacts(
    scene: SimScene, data: Any, touched: set[str]
) -> tuple[float, np.ndarray, float, float]:
    """(grip normal force, hand force on body (3,), support force, collision force)."""
    import mujoco

    model = scene.model
    f6 = np.zeros(6)
    grip, support, collide = 0.0, 0.0, 0.0
    hand = np.zeros(3)
    obj, robot, fingers = scene.object_geoms, scene.robot_geoms, scene.finger_geoms
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        mujoco.mj_contactForce(model, data, i, f6)
        normal = float(f6[0])
        frame = np.asarray(c.frame).reshape(3, 3)
        world = frame.T @ f6[:3]  # force on geom2 from geom1, world frame
        r1, r2 = g1 in robot, g2 in robot
        o1, o2 = g1 in obj, g2 in obj
        if (r1 and o2) or (r2 and o1):
            hand += world if r1 else -world
            if g1 in fingers or g2 in fingers:
                grip += normal
        elif o1 or o2:
            support += normal
        elif r1 or r2:
            collide += normal
            other = g2 if r1 else g1
            touched.add(
                "table" if other == scene.table_geom else model.body(model.geom_bodyid[other]).name
            )
    return grip, hand, support, collide


def simulate(
    scene: SimScene,
    stream: PlanStream,
    *,
    settle_s: float = 1.5,
    preroll_s: float = 0.3,
    progress: Any = None,
) -> SimRecord:
    """Run ``stream`` on ``scene`` and return the :class:`SimRecord`."""
    import mujoco

    model = scene.model
    data = mujoco.MjData(model)
    dt = float(model.opt.timestep)
    arm = scene.arm_dofs
    grip_act = model.nu - 1
    data.qpos[:7] = stream.q[0]
    data.qpos[7:9] = finger_target(float(stream.gripper[0]))
    mujoco.mj_forward(model, data)
    finger_cmd = float(data.qpos[7])
    tau = np.asarray(data.qfrc_bias[arm], float).copy()
    site = model.site("tcp").id
    mass = np.zeros(model.nv)
    acc = np.zeros(model.nv)

    v_max = load_panda().v_max
    q_cmd = np.asarray(stream.q[0], float).copy()

    def control(time: float) -> tuple[np.ndarray, bool]:
        nonlocal tau, finger_cmd, q_cmd
        q_ref, qd_ref, qdd_ref, opening = reference_at(stream, time)
        q_cmd, qd_ref = speed_limited(q_cmd, q_ref, qd_ref, v_max, dt)
        if np.any(np.abs(q_cmd - q_ref) > 1e-9):
            qdd_ref = np.zeros(7)  # lagging: no feedforward of a motion it cannot make
        q_ref = q_cmd
        acc[:] = 0.0
        acc[arm] = qdd_ref
        mujoco.mj_mulM(model, data, mass, acc)
        ff = mass[arm] + data.qfrc_bias[arm]
        tau, clipped = joint_torque(
            data.qpos[arm],
            data.qvel[arm],
            q_ref,
            qd_ref,
            ff,
            tau,
            kp=JOINT_KP,
            kd=JOINT_KD,
            tau_max=TORQUE_LIMITS,
            rate_max=TORQUE_RATE_LIMIT,
            dt=dt,
        )
        finger_cmd = finger_speed(finger_target(opening), float(data.qpos[7]))
        data.ctrl[arm] = tau
        data.ctrl[grip_act] = finger_cmd
        return q_ref, clipped

    def step(time: float) -> tuple[np.ndarray, bool]:
        mujoco.mj_step1(model, data)
        out = control(time)
        mujoco.mj_step2(model, data)
        return out

    t0 = float(stream.t[0])
    for _ in range(round(preroll_s / dt)):
        step(t0)
    data.time = 0.0
    M = stream.t.shape[0]
    period = float(np.median(np.diff(stream.t)))
    n_settle = round(settle_s / period)
    sample_times = np.concatenate([stream.t, stream.t[-1] + period * np.arange(1, n_settle + 1)])
    K = sample_times.shape[0]
    rec: dict[str, np.ndarray] = {
        "q": np.zeros((K, 7)),
        "qd": np.zeros((K, 7)),
        "q_ref": np.zeros((K, 7)),
        "tau": np.zeros((K, 7)),
        "saturated": np.zeros(K, bool),
        "finger": np.zeros(K),
        "tcp": np.zeros((K, 4, 4)),
        "body": np.zeros((K, 4, 4)),
        "joint": np.zeros(K),
        "grip_force": np.zeros(K),
        "hand_force": np.zeros((K, 3)),
        "support_force": np.zeros(K),
        "collision_force": np.zeros(K),
    }
    touched: set[str] = set()
    steps = 0
    time = t0
    clipped_since = False
    for i, ts in enumerate(sample_times):
        while time < ts - 1e-9:
            _, clipped = step(time)
            clipped_since |= clipped
            time += dt
            steps += 1
        mujoco.mj_forward(model, data)
        rec["q"][i] = data.qpos[:7]
        rec["qd"][i] = data.qvel[:7]
        rec["q_ref"][i] = reference_at(stream, ts)[0]
        rec["tau"][i] = tau
        rec["saturated"][i] = clipped_since
        clipped_since = False
        rec["finger"][i] = data.qpos[7] + data.qpos[8]
        rec["tcp"][i] = _pose(data.site_xpos[site], data.site_xmat[site])
        rec["body"][i] = _pose(data.xpos[scene.body_id], data.xmat[scene.body_id])
        rec["joint"][i] = data.qpos[scene.qpos_adr] if scene.kind != "free" else 0.0
        g, h, s, c = _contacts(scene, data, touched)
        rec["grip_force"][i], rec["hand_force"][i] = g / 2.0, h
        rec["support_force"][i], rec["collision_force"][i] = s, c
        if progress is not None and i % 100 == 0:
            progress(i, K)
    return SimRecord(
        t=sample_times - t0,
        collision_with=tuple(sorted(touched)),
        plan_samples=M,
        sim_steps=steps,
        **rec,
    )
