"""Pictures of a compiled plan for ``OUT_DIR/plots/`` (matplotlib, Agg backend).

* ``object_path.png`` — the reference and the achieved object path in 3D (world frame,
  metres) with the deployment target geometry;
* ``joints.png`` — joint positions and velocities against their limits;
* ``tracking.png`` — position and orientation tracking error over time, phases shaded;
* ``grasp.png`` — the deployment image with the grounding cues, every grasp candidate
  (projected TCP frame) and the chosen one.

:func:`render_plots` draws all four from a published compile output directory alone
(``plan.json``, ``trajectory.npz``, ``deployment.yaml`` and the scene ``plan.json``
names): ``strep compile`` calls it after the plan is published, ``strep plot OUT_DIR``
on demand. matplotlib and OpenCV are imported inside the functions (slow to import).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from strep.plan.assemble import LimitUsage, Plan
from strep.plan.tracking import orientation_errors
from strep.transfer.reference import PhaseSpec

_PHASE_COLOURS = ["#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3", "#937860"]


PLOT_FILES = ("grasp.png", "object_path.png", "joints.png", "tracking.png")


@dataclass(frozen=True)
class PlanArrays:
    """The parts of a :class:`Plan` the plots need, as read back from ``trajectory.npz``."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    object_reference: np.ndarray
    object_achieved: np.ndarray
    phase: np.ndarray
    grasp_index: int
    release_index: int
    limits: LimitUsage


PlanLike = Plan | PlanArrays


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _shade_phases(ax: Any, plan: PlanLike, phases: Sequence[PhaseSpec]) -> None:
    for k, spec in enumerate(phases):
        sel = np.flatnonzero(plan.phase == k)
        if sel.size:
            ax.axvspan(
                plan.t[sel[0]],
                plan.t[sel[-1]],
                color=_PHASE_COLOURS[k % len(_PHASE_COLOURS)],
                alpha=0.12,
                lw=0,
                label=spec.name,
            )


def plot_object_path(path: Path, plan: PlanLike, target: Any | None, title: str) -> None:
    """3D reference vs achieved object path (while grasped) and the target geometry."""
    plt = _plt()
    fig = plt.figure(figsize=(6.4, 5.2), dpi=100)
    ax = fig.add_subplot(projection="3d")
    g, r = plan.grasp_index, plan.release_index
    ref = plan.object_reference[g : r + 1, :3, 3]
    ach = plan.object_achieved[g : r + 1, :3, 3]
    ax.plot(*ref.T, color="0.3", lw=2.0, ls="--", label="reference")
    ax.plot(*ach.T, color="#C44E52", lw=1.4, label="achieved")
    ax.scatter(*ach[0], color="#55A868", s=30, label="grasp")
    ax.scatter(*ach[-1], color="#8172B3", s=30, label="release")
    pts = [ref, ach]
    if target is not None:
        p = np.asarray(target.reference_point, dtype=float)
        ax.scatter(*p, color="k", marker="x", s=50, label=f"target ({target.kind})")
        pts.append(p[None])
        direction = target.normal if target.normal is not None else target.direction
        if target.pose is not None:
            for i, c in enumerate("rgb"):
                ax.quiver(*p, *(0.06 * target.pose[:3, i]), color=c, lw=1.5)
        elif direction is not None:
            ax.quiver(*p, *(0.08 * np.asarray(direction)), color="k", lw=1.5)
    allp = np.concatenate(pts)
    c = 0.5 * (allp.max(0) + allp.min(0))
    half = max(float(np.max(allp.max(0) - allp.min(0))) * 0.6, 0.05)
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(c[2] - half, c[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.subplots_adjust(left=0.0, right=0.95, top=0.93, bottom=0.05)
    fig.savefig(path)
    plt.close(fig)


def plot_joints(path: Path, plan: PlanLike, panda: Any) -> None:
    """Joint positions, velocities and accelerations as fractions of their limits.

    Position: (q - mid) / half-range, so the limits are at +-1; velocity dq / v_max and
    acceleration ddq / a_max, limits at +-1 too. One line per joint; grasp and release
    marked.
    """
    plt = _plt()
    mid = 0.5 * (panda.q_lower + panda.q_upper)
    half = 0.5 * (panda.q_upper - panda.q_lower)
    rows = (
        ("position / limit", (plan.q - mid) / half),
        ("velocity / limit", plan.qd / panda.v_max),
        ("acceleration / limit", plan.qdd / panda.a_max),
    )
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), dpi=80, sharex=True)
    for ax, (label, values) in zip(axes, rows, strict=True):
        for j in range(values.shape[1]):
            ax.plot(plan.t, values[:, j], lw=1.0, label=f"q{j + 1}")
        ax.axhline(1.0, color="r", lw=0.8, ls=":")
        ax.axhline(-1.0, color="r", lw=0.8, ls=":")
        for idx in (plan.grasp_index, plan.release_index):
            ax.axvline(plan.t[idx], color="0.5", lw=0.6)
        ax.set_ylim(-1.1, 1.1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=7, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, 1.25))
    axes[-1].set_xlabel("t [s] (grey: grasp, release)")
    lim = plan.limits
    fig.suptitle(
        f"joint limits used: position {lim.position:.0%}, velocity {lim.velocity:.0%}, "
        f"acceleration {lim.acceleration:.0%}",
        fontsize=10,
    )
    fig.subplots_adjust(left=0.1, right=0.98, top=0.88, bottom=0.08, hspace=0.15)
    fig.savefig(path)
    plt.close(fig)


def plot_tracking(path: Path, plan: PlanLike, phases: Sequence[PhaseSpec]) -> None:
    """Position (mm) and orientation (deg) error per sample during the task motion."""
    plt = _plt()
    fig, (ax_p, ax_r) = plt.subplots(2, 1, figsize=(8, 5), dpi=90, sharex=True)
    sel = np.flatnonzero(plan.phase >= 0)
    if sel.size:
        t = plan.t[sel]
        dp = np.linalg.norm(
            plan.object_achieved[sel, :3, 3] - plan.object_reference[sel, :3, 3], axis=1
        )
        dr = np.zeros(sel.size)
        for k, spec in enumerate(phases):
            m = plan.phase[sel] == k
            if np.any(m) and spec.mode.value != "free":
                dr[m] = orientation_errors(
                    plan.object_achieved[sel][m, :3, :3],
                    plan.object_reference[sel][m, :3, :3],
                    spec,
                )
            elif np.any(m):
                dr[m] = np.nan  # free: nothing to track
        ax_p.plot(t, dp * 1000.0, color="#C44E52", lw=1.2)
        ax_r.plot(t, np.degrees(dr), color="#4C72B0", lw=1.2)
    for ax in (ax_p, ax_r):
        _shade_phases(ax, plan, phases)
        ax.grid(alpha=0.3)
    ax_p.set_ylabel("position error [mm]")
    ax_r.set_ylabel("orientation error [deg]")
    ax_r.set_xlabel("t [s] (plan clock)")
    ax_p.legend(fontsize=8, loc="upper right")
    ax_p.set_title("object tracking: achieved vs reference (orientation: constrained part)")
    fig.subplots_adjust(left=0.1, right=0.98, top=0.92, bottom=0.1, hspace=0.1)
    fig.savefig(path)
    plt.close(fig)


def plot_grasp_overlay(
    path: Path,
    scene: Any,
    grasps: Sequence[tuple[np.ndarray | None, bool]],
    chosen: int | None,
    *,
    grounding: Any | None = None,
    target: Any | None = None,
    object_pose: np.ndarray | None = None,
    mask: np.ndarray | None = None,
) -> None:
    """The deployment image with the grounding cues and every grasp candidate (OpenCV).

    The background is grounding's overlay (``strep.grounding.overlay``: the VLM cues,
    the reconstructed target, the object frame, the object mask). ``grasps``: (T_world_tcp
    (4, 4) or None, feasible) per candidate, drawn as the projected TCP frame (x red, y
    green, approach z blue, reaching back 8 cm along -z); the chosen one thick and
    labelled, infeasible ones thin and grey-labelled.
    """
    import cv2

    from strep.grounding.overlay import draw_overlay

    draw_overlay(
        scene,
        grounding=grounding,
        target=target,
        object_pose=object_pose,
        mask=mask,
        path=path,
    )
    read = cv2.imread(str(path), cv2.IMREAD_COLOR)
    img: Any = read if read is not None else np.ascontiguousarray(scene.rgb[..., ::-1]).copy()
    camera = scene.camera
    for i, (T, feasible) in enumerate(grasps):
        if T is None:
            continue
        p = T[:3, 3]
        ends = np.stack([p, p + 0.04 * T[:3, 0], p + 0.04 * T[:3, 1], p - 0.08 * T[:3, 2]])
        cam = camera.world_to_camera(ends)
        if np.any(cam[:, 2] <= 1e-3):
            continue
        uv = np.round(camera.project_camera(cam)).astype(int)
        thick = 3 if i == chosen else 1
        for k, bgr in ((1, (0, 0, 255)), (2, (0, 200, 0)), (3, (255, 80, 0))):
            cv2.line(img, tuple(uv[0]), tuple(uv[k]), bgr, thick, cv2.LINE_AA)
        label = f"g{i}" + (" chosen" if i == chosen else "") + ("" if feasible else " x")
        colour = (255, 255, 255) if feasible else (160, 160, 160)
        cv2.putText(
            img,
            label,
            (int(uv[0][0]) + 5, int(uv[0][1]) - 5 - 14 * (i % 2)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            colour,
            2 if i == chosen else 1,
            cv2.LINE_AA,
        )
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: cannot write the grasp picture")


# --------------------------------------------------------------------------- from files


def _plan_arrays(out_dir: Path, record: dict[str, Any]) -> PlanArrays:
    lim = record["plan"]["limits"]
    with np.load(out_dir / "trajectory.npz", allow_pickle=False) as z:
        return PlanArrays(
            t=z["t"],
            q=z["q"],
            qd=z["qd"],
            qdd=z["qdd"],
            object_reference=z["object_reference"],
            object_achieved=z["object_achieved"],
            phase=z["phase"],
            grasp_index=int(z["grasp_index"]),
            release_index=int(z["release_index"]),
            limits=LimitUsage(
                position=lim["position_ratio"],
                velocity=lim["velocity_ratio"],
                acceleration=lim["acceleration_ratio"],
                position_joint=lim["position_joint"],
                velocity_joint=lim["velocity_joint"],
                acceleration_joint=lim["acceleration_joint"],
                within=lim["within_limits"],
                jerk=lim.get("jerk_ratio") or 0.0,
            ),
        )


def _phase_specs(record: dict[str, Any]) -> list[PhaseSpec]:
    from strep.vocab import MotionSource, OrientationMode, Relation

    def vec(v: Any) -> np.ndarray | None:
        return None if v is None else np.asarray(v, dtype=float)

    return [
        PhaseSpec(
            name=p["name"],
            motion=MotionSource(p["motion"]),
            mode=OrientationMode(p["mode"]),
            axis_object=vec(p.get("axis_object")),
            axis_world=vec(p.get("axis_world")),
            relation=Relation(p["relation"]) if p.get("relation") else None,
            fixed_residual=bool(p.get("fixed_residual", False)),
        )
        for p in record["reference"]["phases"]
    ]


def _grasp_picture(path: Path, out_dir: Path, record: dict[str, Any], binding: Any) -> None:
    from strep.geometry.target import Target, pose_to_matrix
    from strep.scene import load_scene
    from strep.skill.models import Pose

    scene = load_scene(record["scene"]["path"])
    grasps = [
        (
            None if c.get("pose") is None else pose_to_matrix(Pose.model_validate(c["pose"])),
            bool(c["feasible"]),
        )
        for c in record["candidates"]
    ]
    plot_grasp_overlay(
        path,
        scene,
        grasps,
        record["chosen"],
        grounding=binding.grounding,
        target=Target.from_model(binding.geometry, binding.target),
        object_pose=pose_to_matrix(binding.object_pose),
    )


def _robot_of(record: dict[str, Any]) -> str:
    """The robot a ``plan.json`` was compiled for (its description file; default panda)."""
    robot = record.get("robot") or {}
    return str(robot.get("description") or robot.get("name") or "panda")


def render_plots(out_dir: str | Path) -> list[str]:
    """Draw ``OUT_DIR/plots/*.png`` from a compile output; returns warnings (one per
    picture that could not be drawn, e.g. the scene moved away). The pictures are drawn
    into a temporary directory and renamed into place together.
    """
    from strep.geometry.target import Target
    from strep.optimize.robot import load_robot
    from strep.skill import load_binding

    out = Path(out_dir)
    record = json.loads((out / "plan.json").read_text(encoding="utf-8"))
    binding = load_binding(out / "deployment.yaml")
    tmp = out / f".plots.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    jobs: list[tuple[str, Any]] = [("grasp.png", lambda p: _grasp_picture(p, out, record, binding))]
    if record.get("plan") is not None:
        plan = _plan_arrays(out, record)
        target = Target.from_model(binding.geometry, binding.target)
        title = f"{record['skill']['name']}: object path (world frame)"
        phases = _phase_specs(record)
        jobs += [
            ("object_path.png", lambda p: plot_object_path(p, plan, target, title)),
            ("joints.png", lambda p: plot_joints(p, plan, load_robot(_robot_of(record)))),
            ("tracking.png", lambda p: plot_tracking(p, plan, phases)),
        ]
    warnings: list[str] = []
    for name, draw in jobs:
        try:
            draw(tmp / name)
        except Exception as exc:  # a picture must never cost the plan
            warnings.append(f"plots/{name}: {type(exc).__name__}: {exc}")
    old = out / f".plots.old-{os.getpid()}"
    if (out / "plots").exists():
        os.replace(out / "plots", old)
    os.replace(tmp, out / "plots")
    shutil.rmtree(old, ignore_errors=True)
    return warnings
