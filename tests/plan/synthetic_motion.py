"""A synthetic, exactly reachable task motion for the plan tests (no optimizer needed).

The TCP points down above the table, lifts an object and carries it along an arc; the
joint knots come from chained IK, the object reference from forward kinematics, so the
plan's achieved object path must match the reference to IK accuracy.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from strep.optimize.ik import solve_ik, solve_ik_multistart
from strep.optimize.robot import load_panda, tcp_pose
from strep.plan.assemble import TaskMotion
from strep.transfer.reference import ObjectReference, PhaseSpec
from strep.vocab import MotionSource, OrientationMode


def synthetic_motion(
    n: int = 60, fps: float = 30.0, *, speed: float = 1.0
) -> tuple[TaskMotion, ObjectReference, np.ndarray]:
    """(motion, reference, T_world_obj0): ``speed`` > 1 makes the demonstration faster."""
    panda = load_panda()
    T_tcp_obj = np.eye(4)
    T_tcp_obj[:3, 3] = [0.0, 0.0, 0.03]
    s = np.linspace(0.0, 1.0, n)
    ease = 0.5 - 0.5 * np.cos(np.pi * s)
    R_down = Rotation.from_euler("xyz", [np.pi, 0.0, 0.0]).as_matrix()
    T_tcp = np.repeat(np.eye(4)[None], n, axis=0)
    yaw = Rotation.from_euler("z", (0.6 * ease * speed)[:, None]).as_matrix()
    T_tcp[:, :3, :3] = yaw @ R_down
    T_tcp[:, 0, 3] = 0.5 + 0.05 * np.sin(np.pi * ease) * speed
    T_tcp[:, 1, 3] = -0.15 + 0.30 * ease * speed
    T_tcp[:, 2, 3] = 0.10 + 0.12 * np.sin(np.pi * ease)
    data = panda.new_data()
    q0 = solve_ik_multistart(panda, T_tcp[0]).q
    qs = [q0]
    for k in range(1, n):
        r = solve_ik(panda, T_tcp[k], qs[-1], data=data)
        assert r.success
        qs.append(r.q)
    q = np.stack(qs)
    T_obj = np.stack([tcp_pose(panda, qq, data) @ T_tcp_obj for qq in q])
    phase = np.zeros(n, dtype=int)
    phase[n // 3 :] = 1
    phases = (
        PhaseSpec("lift", MotionSource.transition, OrientationMode.free),
        PhaseSpec("carry", MotionSource.retain_video, OrientationMode.full_tracking),
    )
    reference = ObjectReference(T_world_obj=T_obj, phase=phase, phases=phases, fps=fps)
    motion = TaskMotion(
        q=q,
        knot_time_s=np.arange(n) / fps,
        knot_sample_index=np.arange(n),
        T_tcp_obj=T_tcp_obj,
    )
    return motion, reference, T_obj[0]
