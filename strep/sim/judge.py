"""Judging a simulated execution: the bench's task checks on the simulated state, plus the
physical reasons a plan that looks right kinematically fails on a robot.

The task check (:func:`strep.bench.checks.check_task`) reads the simulated object poses
(the body the fingers really held, or let go) and, for placement and tapping, where the
simulation left the body at rest. Physical criteria of the execution itself:

- **tracking lag**: the simulated TCP leaves the planned TCP by more than
  ``tracking_tol_m`` (the controller cannot follow the plan at its timing);
- **slip**: the held object moves in the hand, relative to where the grasp closed, by
  more than ``slip_tol_m`` / ``slip_tol_deg`` before release;
- **fixture fighting the hand**: the hand's force on an articulated part across its
  joint's motion (the slide's or hinge's reaction) exceeds ``fight_tol_n``;
- **lost contact**: a wipe whose sponge presses on the table with less than
  ``wipe_force_n`` for more than half of the samples where the plan's reference puts
  the sponge on the table (its lowest point within 3 mm of it, the kinematic check's
  contact); and **too light a wipe**: the median force over those samples is below
  ``wipe_scrub_force_n``, the force a wipe needs to scrub (~5 N; people wipe a table
  with 5-20 N);
- **collision**: robot geoms push on something other than the held object with more
  than ``collision_tol_n``.

A simulation whose arm moves faster than ``diverged_speed_ratio`` times the joints'
rated speed, which the speed-limited controller never commands, has lost the arm (a
numerical blow-up, typically after a hard collision): the trial fails with that reason
first and ``sim_diverged`` = 1, and is not a verdict on the plan.

Frames: world = Panda base; metres, degrees in messages, newtons.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from strep.bench.checks import Execution, TaskOutcome, check_task
from strep.sim.control import PlanStream
from strep.sim.execute import SimRecord
from strep.sim.scene import SimScene


@dataclass(frozen=True)
class PhysicsTolerances:
    tracking_tol_m: float = 0.01
    slip_tol_m: float = 0.015
    slip_tol_deg: float = 15.0
    fight_tol_n: float = 60.0
    wipe_force_n: float = 1.0
    wipe_scrub_force_n: float = 5.0
    collision_tol_n: float = 5.0
    rest_drift_m: float = 0.005
    diverged_speed_ratio: float = 2.0


@dataclass
class PhysicalOutcome:
    """The task check on the simulated state plus the execution's physical criteria."""

    success: bool
    reasons: list[str] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)
    task: TaskOutcome | None = None


def simulated_execution(
    scene: SimScene, stream: PlanStream, rec: SimRecord, tol: PhysicsTolerances
) -> Execution:
    """The simulated state as an :class:`Execution` (object frame from the simulated body)."""
    M = rec.plan_samples
    T_obj = rec.body[:M] @ scene.T_body_obj
    period = float(rec.t[1] - rec.t[0])
    back = max(1, round(0.5 / period))
    drift = float(np.linalg.norm(rec.body[-1, :3, 3] - rec.body[-1 - back, :3, 3]))
    return Execution(
        t=rec.t[:M],
        q=rec.q[:M],
        T_world_obj=T_obj,
        grasp_index=stream.grasp_index,
        release_index=stream.release_index,
        phase=stream.phase,
        rest=(rec.body[-1], drift < tol.rest_drift_m),
    )


def _rotation_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def task_start(stream: PlanStream) -> int:
    """First sample of the task motion (after the gripper closed), else the grasp index."""
    idx = np.flatnonzero(
        (stream.phase >= 0) & (np.arange(stream.phase.shape[0]) > stream.grasp_index)
    )
    return int(idx[0]) if idx.size else stream.grasp_index


def _fail(out: PhysicalOutcome, reason: str) -> None:
    """Mark ``out`` failed for ``reason`` (appended to its reasons)."""
    out.success = False
    out.reasons.append(reason)


def _check_divergence(out: PhysicalOutcome, rec: SimRecord, M: int, tol: PhysicsTolerances) -> None:
    """Joint speed over the plan's ``M`` samples against the rated speed: a simulation
    beyond ``diverged_speed_ratio`` lost the arm, its reason goes first."""
    from strep.optimize.robot import load_panda

    speed = float(np.max(np.abs(rec.qd[:M]) / load_panda().v_max))
    out.metrics["joint_speed_max_ratio"] = speed
    out.metrics["sim_diverged"] = float(speed > tol.diverged_speed_ratio)
    if speed > tol.diverged_speed_ratio:
        out.success = False
        out.reasons.insert(
            0,
            f"simulation diverged: a joint moved at {speed:.1f}x its rated speed (the arm "
            "was lost after a collision; not a verdict on the plan)",
        )


def _check_tracking(
    out: PhysicalOutcome,
    rec: SimRecord,
    planned_tcp: np.ndarray,
    M: int,
    tol: PhysicsTolerances,
) -> None:
    """Tracking lag: the simulated TCP position against the planned one (m), and the
    fraction of samples where a torque limit clipped the command."""
    err = np.linalg.norm(rec.tcp[:M, :3, 3] - planned_tcp[:M, :3, 3], axis=1)
    k = int(err.argmax())
    out.metrics["tcp_error_max_m"] = float(err.max())
    out.metrics["tcp_error_rms_m"] = float(np.sqrt(np.mean(err**2)))
    out.metrics["torque_saturated_fraction"] = float(rec.saturated[:M].mean())
    if err.max() > tol.tracking_tol_m:
        _fail(
            out,
            f"tracking lag: the TCP is {err.max() * 1000:.0f} mm off the plan at t = "
            f"{rec.t[k]:.2f} s (torque limits hit on {rec.saturated[:M].mean() * 100:.0f}% "
            "of the samples)",
        )


def _check_slip(
    out: PhysicalOutcome, rec: SimRecord, held: slice, start: int, tol: PhysicsTolerances
) -> None:
    """Slip: the object's pose in the hand over the ``held`` samples, relative to the
    first (m, deg), and the grip force (N)."""
    T_tcp_obj = np.linalg.inv(rec.tcp[held]) @ rec.body[held]
    d = np.linalg.norm(T_tcp_obj[:, :3, 3] - T_tcp_obj[0, :3, 3], axis=1)
    ang = np.array([_rotation_deg(T_tcp_obj[0, :3, :3].T @ T[:3, :3]) for T in T_tcp_obj])
    out.metrics["slip_max_m"] = float(d.max())
    out.metrics["slip_max_deg"] = float(ang.max())
    grip = rec.grip_force[held]
    out.metrics["grip_force_min_n"] = float(grip.min())
    out.metrics["grip_force_median_n"] = float(np.median(grip))
    if d.max() > tol.slip_tol_m or ang.max() > tol.slip_tol_deg:
        lost = np.flatnonzero(grip < 0.5)
        where = f"; the fingers lost it at t = {rec.t[start + lost[0]]:.2f} s" if lost.size else ""
        _fail(
            out,
            f"slip: the object moved {d.max() * 1000:.0f} mm / {ang.max():.0f} deg in the "
            f"hand{where}",
        )


def _check_fixture(
    out: PhysicalOutcome,
    scene: SimScene,
    rec: SimRecord,
    held: slice,
    start: int,
    tol: PhysicsTolerances,
) -> None:
    """An articulated part fighting the hand: the hand's force across the joint's motion
    (N) over the ``held`` samples."""
    F = rec.hand_force[held]
    across = _across_joint(scene, rec, held, F)
    out.metrics["fixture_force_across_max_n"] = float(across.max())
    if across.max() > tol.fight_tol_n:
        i = int(across.argmax())
        _fail(
            out,
            f"the {scene.manipulated.replace('_', ' ')} fights the hand: "
            f"{across.max():.0f} N across its {scene.kind} at t = {rec.t[start + i]:.2f} s",
        )


def _check_wipe(
    out: PhysicalOutcome,
    scene: SimScene,
    rec: SimRecord,
    planned_object: np.ndarray | None,
    start: int,
    release: int,
    tol: PhysicsTolerances,
) -> None:
    """A wipe's contact: the sponge's support force (N) on the samples after ``start``
    up to ``release`` where the plan puts it on the table; lost contact or too light."""
    wiping = np.flatnonzero(intended_contact(scene, planned_object))
    wiping = wiping[(wiping > start) & (wiping <= release)]
    pressed = rec.support_force[wiping] >= tol.wipe_force_n
    frac = float(pressed.mean()) if wiping.size else 0.0
    out.metrics["wipe_contact_fraction"] = frac
    out.metrics["wipe_force_median_n"] = (
        float(np.median(rec.support_force[wiping])) if wiping.size else 0.0
    )
    if frac < 0.5:
        _fail(
            out,
            f"lost contact: the sponge presses on the table with >= {tol.wipe_force_n:.0f} N "
            f"during only {frac * 100:.0f}% of the wipe",
        )
    elif out.metrics["wipe_force_median_n"] < tol.wipe_scrub_force_n:
        _fail(
            out,
            "too light a wipe: the sponge presses with "
            f"{out.metrics['wipe_force_median_n']:.1f} N (median), below the "
            f"{tol.wipe_scrub_force_n:.0f} N a wipe needs to scrub",
        )


def judge(
    scene: SimScene,
    stream: PlanStream,
    rec: SimRecord,
    planned_tcp: np.ndarray,
    planned_object: np.ndarray | None = None,
    tol: PhysicsTolerances | None = None,
) -> PhysicalOutcome:
    """The physical outcome of ``rec`` (see the module docstring for the criteria).

    ``planned_object`` (M, 4, 4): the object poses the plan means (its reference; needed
    for wiping, where it says when the sponge should be on the table).
    """
    tol = tol or PhysicsTolerances()
    truth = scene.truth
    M = rec.plan_samples
    ex = simulated_execution(scene, stream, rec, tol)
    task = check_task(truth, ex)
    out = PhysicalOutcome(success=task.success, reasons=list(task.reasons), task=task)
    out.metrics.update({f"sim_{k}": v for k, v in task.metrics.items()})
    _check_divergence(out, rec, M, tol)
    _check_tracking(out, rec, planned_tcp, M, tol)
    start, release = task_start(stream), stream.release_index
    held = slice(start, release + 1)
    _check_slip(out, rec, held, start, tol)
    if scene.kind != "free":
        _check_fixture(out, scene, rec, held, start, tol)
    if truth.task == "table_wiping":
        _check_wipe(out, scene, rec, planned_object, start, release, tol)
    coll = float(rec.collision_force[:M].max())
    out.metrics["collision_force_max_n"] = coll
    if coll > tol.collision_tol_n:
        _fail(
            out,
            f"collision: the robot pushes on {', '.join(rec.collision_with)} with {coll:.0f} N",
        )
    return out


def intended_contact(scene: SimScene, T_world_obj: np.ndarray | None) -> np.ndarray:
    """(M,) bool: the planned object's lowest point within 3 mm above (or below) the table."""
    if T_world_obj is None:
        return np.zeros(0, bool)
    verts = np.concatenate([v for v, _ in scene.truth.body_meshes(scene.manipulated)], axis=0)
    T_body = T_world_obj @ np.linalg.inv(scene.T_body_obj)
    z = np.einsum("nj,mj->mn", verts, T_body[:, 2, :3]) + T_body[:, 2, 3][:, None]
    table_z = float(scene.truth.deploy.success.get("plane_point", [0, 0, 0])[2])
    return z.min(axis=1) - table_z <= 0.003


def _across_joint(scene: SimScene, rec: SimRecord, held: slice, F: np.ndarray) -> np.ndarray:
    """Norm of the hand force (N, 3) orthogonal to the articulated part's motion direction."""
    model = scene.model
    jid = model.body_jntadr[scene.body_id]
    axis_body = np.asarray(model.jnt_axis[jid], float)
    R = rec.body[held, :3, :3]
    axis = R @ axis_body
    if scene.kind == "slide":
        direction = axis
    else:
        anchor = rec.body[held, :3, 3]
        p = rec.tcp[held, :3, 3] - anchor
        direction = np.cross(axis, p)
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
    along = np.einsum("ij,ij->i", F, direction)
    return np.linalg.norm(F - along[:, None] * direction, axis=1)


def kinematic_outcome(truth: Any, data: Any) -> TaskOutcome:
    """The bench's kinematic check of the plan (object welded to the TCP while held)."""
    from strep.bench.checks import execution_from_npz

    return check_task(truth, execution_from_npz(data))
