"""A plan straight from a case's truth: the demonstrated object motion, the oracle's grasp.

For testing the simulation independently of the compiler: the object trajectory of the
truth (the source demonstration; the deployment of variant 0 is the source
configuration) from the grasp frame to the release frame, carried by the truth's grasp
``grasp`` (its intended TCP pose), solved by IK knot by knot and assembled into a full
plan (approach, close, task, release, retreat) by :func:`strep.plan.assemble.assemble_plan`.
``edit(T_world_tcp (N, 4, 4), s (N,) in [0, 1]) -> (N, 4, 4)`` bends the TCP path (to
make a plan physics should reject). Frames: world = Panda base; metres, seconds.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from strep.plan.outputs import trajectory_arrays
from strep.world.truth import WorldTruth

Edit = Callable[[np.ndarray, np.ndarray], np.ndarray]


def truth_plan(
    truth: WorldTruth, *, grasp: int = 0, edit: Edit | None = None, stride: int = 1
) -> dict[str, np.ndarray]:
    """The arrays of a ``trajectory.npz`` for the truth's motion (see the module docstring)."""
    from strep.geometry.target import pose_to_matrix
    from strep.optimize.ik import solve_ik, solve_ik_multistart
    from strep.optimize.robot import load_panda
    from strep.plan.assemble import PlanSettings, TaskMotion, assemble_plan
    from strep.transfer.reference import ObjectReference, PhaseSpec
    from strep.vocab import MotionSource, OrientationMode

    if truth.variant != 0:
        raise ValueError("truth_plan: only variant 0 replays the demonstration in place")
    panda = load_panda()
    T_obj = truth.trajectory_array()
    T_grasp = pose_to_matrix(truth.grasps[grasp].tcp)
    T_tcp_obj = np.linalg.inv(T_grasp) @ truth.object_frame("deploy")
    frames = np.arange(truth.grasp_frame, truth.release_frame + 1, stride)
    if frames[-1] != truth.release_frame:
        frames = np.append(frames, truth.release_frame)
    T_tcp = T_obj[frames] @ np.linalg.inv(T_tcp_obj)
    if edit is not None:
        s = (frames - frames[0]) / max(frames[-1] - frames[0], 1)
        T_tcp = edit(T_tcp, s)
    start = solve_ik_multistart(panda, T_tcp[0])
    if not start.success:
        raise ValueError("truth_plan: the grasp pose has no IK solution")
    q = [start.q]
    for T in T_tcp[1:]:
        q.append(solve_ik(panda, T, q[-1]).q)
    motion = TaskMotion(
        q=np.stack(q),
        knot_time_s=frames / truth.fps,
        knot_sample_index=frames,
        T_tcp_obj=T_tcp_obj,
    )
    reference = ObjectReference(
        T_world_obj=T_obj,
        phase=np.zeros(len(T_obj), dtype=int),
        phases=(PhaseSpec("task", MotionSource.retain_video, OrientationMode.full_tracking),),
        fps=truth.fps,
    )
    settings = PlanSettings(return_to_start=False)  # short plans: no way back to ready
    plan = assemble_plan(panda, motion, reference, truth.object_frame("deploy"), settings=settings)
    return trajectory_arrays(plan)
