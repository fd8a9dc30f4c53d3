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

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from strep.optimize.robot import load_panda
from strep.sim.control import PlanStream, reference_table, speed_limited_table
from strep.sim.panda import (
    FINGER_BAND_M,
    FINGER_SPEED_MPS,
    JOINT_KD,
    JOINT_KP,
    TORQUE_LIMITS,
    TORQUE_RATE_LIMIT,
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
    compression: np.ndarray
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
                "compression",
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


@dataclass(frozen=True)
class _Timeline:
    """When things happen, s: ``sample_times`` (K,) the recorded samples (the plan's knots,
    then settling at the plan's median period), ``steps_before`` (K,) the simulation steps
    before each sample, ``step_times`` the reference time of every step (the preroll's
    ``n_pre`` steps hold the first knot)."""

    t0: float
    sample_times: np.ndarray
    steps_before: np.ndarray
    step_times: np.ndarray
    n_pre: int


def _timeline(stream: PlanStream, dt: float, settle_s: float, preroll_s: float) -> _Timeline:
    """The samples and simulation steps of ``stream`` at time step ``dt`` (s)."""
    t0 = float(stream.t[0])
    period = float(np.median(np.diff(stream.t)))
    n_settle = round(settle_s / period)
    sample_times = np.concatenate([stream.t, stream.t[-1] + period * np.arange(1, n_settle + 1)])
    # steps before sample i: those at t0 + k dt < t_i (k = 0, 1, ...)
    steps_before = np.maximum(np.ceil((sample_times - t0 - 1e-9) / dt), 0).astype(int)
    n_pre = round(preroll_s / dt)
    n_steps = int(steps_before[-1])
    step_times = np.concatenate([np.full(n_pre, t0), t0 + dt * np.arange(n_steps)])
    return _Timeline(t0, sample_times, steps_before, step_times, n_pre)


def _controller(
    scene: SimScene, data: Any, stream: PlanStream, step_times: np.ndarray, tau: np.ndarray
) -> Callable[[int], bool]:
    """The simulation step with the joint and gripper controllers: ``step(k)`` runs step
    ``k`` (index into ``step_times``) and returns True if a torque limit clipped the
    command. The reference, its speed limit and the gripper targets are tabled per step
    beforehand (:func:`strep.sim.control.reference_table`); ``tau`` (7,) N m holds the
    last commanded torque (the rate limit's start) and is updated in place."""
    import mujoco

    model = scene.model
    dt = float(model.opt.timestep)
    grip_act = model.nu - 1
    mass = np.zeros(model.nv)
    acc = np.zeros(model.nv)
    q_ref, qd_ref, qdd_ref, opening = reference_table(stream, step_times)
    q_cmd, qd_cmd, qdd_cmd = speed_limited_table(q_ref, qd_ref, qdd_ref, load_panda().v_max, dt)
    finger_goal = np.clip(opening / 2.0, 0.0, 0.04)  # finger_target, per step
    has_acc = np.any(qdd_cmd != 0.0, axis=1)
    rate = TORQUE_RATE_LIMIT * dt
    kp, kd, tau_max = JOINT_KP, JOINT_KD, TORQUE_LIMITS
    qpos, qvel, bias, ctrl = data.qpos, data.qvel, data.qfrc_bias, data.ctrl
    band, v_finger = FINGER_BAND_M, FINGER_SPEED_MPS
    step1, step2, mul_m = mujoco.mj_step1, mujoco.mj_step2, mujoco.mj_mulM

    def step(k: int) -> bool:
        """One simulation step with the controller of step ``k``; True if a limit clipped."""
        step1(model, data)
        if has_acc[k]:
            acc[:7] = qdd_cmd[k]
            mul_m(model, data, mass, acc)
            ff = mass[:7] + bias[:7]
        else:
            ff = bias[:7].copy()
        raw = ff + kp * (q_cmd[k] - qpos[:7]) + kd * (qd_cmd[k] - qvel[:7])
        lim = np.minimum(np.maximum(raw, tau - rate), tau + rate)
        lim = np.minimum(np.maximum(lim, -tau_max), tau_max)
        tau[:] = lim
        ctrl[:7] = lim
        v = (finger_goal[k] - qpos[7]) / band * v_finger
        ctrl[grip_act] = v_finger if v > v_finger else (-v_finger if v < -v_finger else v)
        step2(model, data)
        return bool(np.any(np.abs(lim - raw) > 1e-9))

    return step


def _empty_record(K: int, q_ref: np.ndarray) -> dict[str, np.ndarray]:
    """The :class:`SimRecord` arrays for ``K`` samples, zeros but the reference ``q_ref``."""
    return {
        "q": np.zeros((K, 7)),
        "qd": np.zeros((K, 7)),
        "q_ref": q_ref,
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
        "compression": np.zeros(K),
    }


def _record_sample(
    rec: dict[str, np.ndarray],
    i: int,
    scene: SimScene,
    data: Any,
    tau: np.ndarray,
    touched: set[str],
) -> None:
    """Sample ``i`` of the record from the simulated state (after ``mj_forward``): joints,
    torque, fingers, TCP and body poses, the body's joint and foam, contact forces."""
    qpos, qvel = data.qpos, data.qvel
    site = scene.model.site("tcp").id
    rec["q"][i] = qpos[:7]
    rec["qd"][i] = qvel[:7]
    rec["tau"][i] = tau
    rec["finger"][i] = qpos[7] + qpos[8]
    rec["tcp"][i] = _pose(data.site_xpos[site], data.site_xmat[site])
    rec["body"][i] = _pose(data.xpos[scene.body_id], data.xmat[scene.body_id])
    rec["joint"][i] = qpos[scene.qpos_adr] if scene.kind != "free" else 0.0
    if scene.foam_qpos_adr >= 0:
        rec["compression"][i] = qpos[scene.foam_qpos_adr]
    g, h, s, c = _contacts(scene, data, touched)
    rec["grip_force"][i], rec["hand_force"][i] = g / 2.0, h
    rec["support_force"][i], rec["collision_force"][i] = s, c


def simulate(
    scene: SimScene,
    stream: PlanStream,
    *,
    settle_s: float = 1.5,
    preroll_s: float = 0.3,
    progress: Any = None,
) -> SimRecord:
    """Run ``stream`` on ``scene`` and return the :class:`SimRecord`.

    The reference, the drives' speed limit and the gripper targets depend on the plan
    only, so they are computed for every simulation step before stepping
    (:func:`strep.sim.control.reference_table`); the loop itself only closes the joint
    controller (feedforward from the simulated state, PD, torque limits) around MuJoCo.
    """
    import mujoco

    model = scene.model
    data = mujoco.MjData(model)
    data.qpos[:7] = stream.q[0]
    data.qpos[7:9] = finger_target(float(stream.gripper[0]))
    mujoco.mj_forward(model, data)
    tau = np.asarray(data.qfrc_bias[:7], float).copy()
    line = _timeline(stream, float(model.opt.timestep), settle_s, preroll_s)
    step = _controller(scene, data, stream, line.step_times, tau)
    for k in range(line.n_pre):
        step(k)
    data.time = 0.0
    K = line.sample_times.shape[0]
    rec = _empty_record(K, reference_table(stream, line.sample_times)[0])
    touched: set[str] = set()
    k = 0
    for i in range(K):
        clipped_since = False
        while k < line.steps_before[i]:
            clipped_since |= step(line.n_pre + k)
            k += 1
        mujoco.mj_forward(model, data)
        _record_sample(rec, i, scene, data, tau, touched)
        rec["saturated"][i] = clipped_since
        if progress is not None and i % 100 == 0:
            progress(i, K)
    return SimRecord(
        t=line.sample_times - line.t0,
        collision_with=tuple(sorted(touched)),
        plan_samples=stream.t.shape[0],
        sim_steps=k,
        **rec,
    )
