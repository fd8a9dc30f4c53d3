"""Task success checks on an executed plan (paper Sec. IV.A criteria).

An :class:`Execution` is what the robot did: the plan's clock, joints and the object's
world pose while it is held (rigid grasp from the gripper closing to it opening). After
release, placement tasks settle the object with MuJoCo (:mod:`strep.bench.physics`).
Each check returns a :class:`TaskOutcome` with the measured quantities and, when it
fails, the reasons in words. Frames: world = Panda base, metres, radians.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from strep.bench.physics import settle
from strep.geometry.se3 import rotation_about
from strep.geometry.target import pose_to_matrix
from strep.world.truth import WorldTruth


@dataclass(frozen=True)
class Execution:
    """An executed plan: ``t`` (M,), ``q`` (M, 7), ``T_world_obj`` (M, 4, 4) object poses
    (held between ``grasp_index`` and ``release_index``), ``phase`` (M,) skill phase per
    sample (-1 before, -2 after the task motion; baselines without phases use 0)."""

    t: np.ndarray
    q: np.ndarray
    T_world_obj: np.ndarray
    grasp_index: int
    release_index: int
    phase: np.ndarray
    #: where a physics simulation of the whole execution left the manipulated body
    #: (T_world_body (4, 4), at rest); None: settle it from the release pose
    rest: tuple[np.ndarray, bool] | None = None
    #: what the method chose (grasp candidate, 180-deg twin, its criterion's values)
    info: dict[str, Any] = field(default_factory=dict)
    #: the widest opening the plan commands the gripper to, m (None: the jaw maximum)
    gripper_open_m: float | None = None

    @property
    def held(self) -> slice:
        return slice(self.grasp_index, self.release_index + 1)


@dataclass
class TaskOutcome:
    success: bool
    reasons: list[str] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)


def _body_from_obj(truth: WorldTruth) -> np.ndarray:
    """T_obj_body in the deployment scene (the object frame relative to the body)."""
    name = truth.deploy.manipulated
    T_world_body = truth.pose(name, "deploy")
    T_world_obj = truth.object_frame("deploy")
    return np.linalg.inv(T_world_obj) @ T_world_body


def _body_vertices(truth: WorldTruth, name: str) -> np.ndarray:
    return np.concatenate([v for v, _ in truth.body_meshes(name)], axis=0)


def _tilt(T_world_body: np.ndarray, axis_body: list[float]) -> float:
    a = T_world_body[:3, :3] @ np.asarray(axis_body, float)
    return float(np.arccos(np.clip(a[2] / np.linalg.norm(a), -1.0, 1.0)))


def _release_pose(truth: WorldTruth, ex: Execution) -> np.ndarray:
    """T_world_body of the manipulated body at the planned release (the held object
    frame at ``release_index`` composed with the object-to-body offset)."""
    return ex.T_world_obj[ex.release_index] @ _body_from_obj(truth)


def _settled(truth: WorldTruth, ex: Execution) -> tuple[np.ndarray, bool]:
    if ex.rest is not None:
        return ex.rest
    result = settle(truth, truth.deploy.manipulated, _release_pose(truth, ex))
    return result.T_world_body, result.at_rest


def _on_support(
    truth: WorldTruth, T_world_body: np.ndarray, center: list[float], radius: float
) -> tuple[bool, float, float]:
    """Resting on a support of top height center[2] within radius: (ok, xy dist, gap)."""
    verts = _body_vertices(truth, truth.deploy.manipulated)
    world = verts @ T_world_body[:3, :3].T + T_world_body[:3, 3]
    lowest = float(world[:, 2].min())
    centroid = world.mean(0)
    dist = float(np.linalg.norm(centroid[:2] - np.asarray(center[:2])))
    gap = lowest - float(center[2])
    return dist <= radius and abs(gap) <= 0.006, dist, gap


def check_placement(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """Apple / bottle: stays on the plate after release (bottle: upright when required).

    Metrics: ``distance_to_center_m`` (the settled body's centroid from the plate centre,
    xy, m) and, not judged, ``release_distance_to_center_m`` (the same of the body at the
    planned release, before it settles: where the plan put it)."""
    s = truth.deploy.success
    center = s.get("plate_center") or s["target_center"]
    radius = float(s.get("plate_radius") or s["target_radius"])
    T_final, at_rest = _settled(truth, ex)
    on, dist, gap = _on_support(truth, T_final, center, radius)
    _, release_dist, _ = _on_support(truth, _release_pose(truth, ex), center, radius)
    out = TaskOutcome(
        success=True,
        metrics={
            "distance_to_center_m": dist,
            "release_distance_to_center_m": release_dist,
            "support_gap_m": gap,
        },
    )
    if not on:
        out.success = False
        out.reasons.append(
            f"not resting on the {truth.deploy.target} after release "
            f"({dist * 100:.1f} cm from its centre, {gap * 1000:.0f} mm above its top)"
        )
    out.metrics["at_rest"] = float(at_rest)
    if "upright_axis_body" in s:
        tilt = _tilt(T_final, s["upright_axis_body"])
        out.metrics["final_tilt_deg"] = float(np.degrees(tilt))
        if s.get("upright_required", True) and tilt > float(s["max_tilt_rad"]):
            out.success = False
            out.reasons.append(f"not upright after release (tilt {np.degrees(tilt):.0f} deg)")
    return out


#: How far the sponge's foam gives: pressed deeper into the table than this, the scrub
#: layer is pushed through the foam (the contact window's lower bound), metres.
SPONGE_COMPLIANCE_M = 0.012
#: A drawer slides without turning: its handle may rotate at most this much, radians.
MAX_HANDLE_ROTATION_RAD = np.radians(5.0)


def count_taps(height: np.ndarray, *, touch: float, rise: float = 0.01) -> int:
    """Distinct taps in ``height``: dips to <= touch, each followed by rising above
    touch + rise again. A last dip that never rises (setting the bar down at the end,
    the final placement) is not a tap."""
    taps, down = 0, False
    for h in height:
        if not down and h <= touch:
            down = True
        elif down and h > touch + rise:
            taps += 1
            down = False
    return taps


def check_tapping(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """Bar: at least the demonstrated number of taps within 1 cm above the board, upright."""
    s = truth.deploy.success
    T_obj_body = _body_from_obj(truth)
    tip_body = np.append(np.asarray(s["tip_body"], float), 1.0)
    tips = np.einsum("nij,j->ni", ex.T_world_obj[ex.held] @ T_obj_body, tip_body)[:, :3]
    center = np.asarray(s["board_center"], float)
    board_top = float(center[2])
    c, si = np.cos(float(s["board_yaw"])), np.sin(float(s["board_yaw"]))
    rel = tips[:, :2] - center[:2]
    local = np.c_[c * rel[:, 0] + si * rel[:, 1], -si * rel[:, 0] + c * rel[:, 1]]
    over = (np.abs(local) <= np.asarray(s["board_size"], float) / 2).all(axis=1)
    # over the board: height above its top; elsewhere the board is not under the tip
    height = np.where(over, tips[:, 2] - board_top, np.inf)
    tol = float(s["tap_tolerance"])
    required = int(truth.demo_params.get("n_taps", 1))
    taps = count_taps(height, touch=tol)
    out = TaskOutcome(
        success=True,
        metrics={"taps": float(taps), "required_taps": float(required)},
    )
    if taps < required:
        out.success = False
        out.reasons.append(f"{taps} distinct taps within {tol * 100:.0f} cm, {required} required")
    penetration = float(-height[over].min()) if over.any() else 0.0
    out.metrics["max_penetration_m"] = max(penetration, 0.0)
    if penetration > 0.005:
        out.success = False
        out.reasons.append(f"the bar tip goes {penetration * 1000:.0f} mm into the board")
    T_final, _ = _settled(truth, ex)
    tilt = _tilt(T_final, s["upright_axis_body"])
    out.metrics["final_tilt_deg"] = float(np.degrees(tilt))
    if tilt > float(s["max_tilt_rad"]):
        out.success = False
        out.reasons.append(f"the bar does not stay upright (tilt {np.degrees(tilt):.0f} deg)")
    return out


def check_drawer(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """Upper drawer: extension > 2/3 of the lower one's, without leaving the slide axis."""
    s = truth.deploy.success
    axis = np.asarray(s["slide_axis"], float)
    R = ex.T_world_obj[ex.held, :3, :3]
    # the handle's rotation relative to its grasped orientation (a drawer does not turn)
    cos = (np.einsum("ij,nij->n", R[0], R) - 1.0) / 2.0
    turned = float(np.arccos(np.clip(cos, -1.0, 1.0)).max())
    p = ex.T_world_obj[ex.held, :3, 3]
    d = p - p[0]
    along = d @ axis
    lateral = np.linalg.norm(d - along[:, None] * axis, axis=1)
    extension = float(along[-1])
    need = float(s["required_fraction"]) * float(s["lower_extension"])
    out = TaskOutcome(
        success=True,
        metrics={
            "extension_m": extension,
            "required_m": need,
            "max_lateral_m": float(lateral.max()),
            "max_handle_rotation_deg": float(np.degrees(turned)),
        },
    )
    if extension < need:
        out.success = False
        out.reasons.append(f"extension {extension * 100:.1f} cm < required {need * 100:.1f} cm")
    if lateral.max() > 0.01:
        out.success = False
        out.reasons.append(f"leaves the slide direction by {lateral.max() * 1000:.0f} mm")
    if turned > MAX_HANDLE_ROTATION_RAD:
        out.success = False
        out.reasons.append(
            f"the handle turns {np.degrees(turned):.1f} deg "
            f"(a sliding drawer allows {np.degrees(MAX_HANDLE_ROTATION_RAD):.0f})"
        )
    return out


def check_door(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """Microwave: opening at release > 2/3 of the demonstrated angle (a door pulled open
    and pushed back before release has not been opened), the handle kept on its circle."""
    s = truth.deploy.success
    o = np.asarray(s["hinge_origin"], float)
    a = np.asarray(s["hinge_direction"], float)
    a = a / np.linalg.norm(a)
    p = ex.T_world_obj[ex.held, :3, 3] - o
    axial = p @ a
    radial = p - axial[:, None] * a
    r = np.linalg.norm(radial, axis=1)
    r0 = radial[0]
    turn = np.arctan2(np.cross(r0, radial) @ a, radial @ r0)  # signed, about a
    ang = turn * float(s.get("opening_sign", 1.0))
    opened = float(ang[-1])  # at release (the held slice ends at the release sample)
    # the held handle turns with the door: R(t) R(0)^T against R(a, turn(t)); recorded,
    # not judged (a hand that does not turn with the handle fights the door)
    R = ex.T_world_obj[ex.held, :3, :3]
    E = np.swapaxes(rotation_about(a, turn), 1, 2) @ R @ R[0].T  # R(a, turn)^T R(t) R(0)^T
    cos = (np.einsum("nii->n", E) - 1.0) / 2.0
    turn_error = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())
    demonstrated = float(truth.demo_params.get("opening_angle_rad", 1.0))
    need = float(s["required_fraction"]) * demonstrated
    radius_dev = float(np.abs(r - r[0]).max())
    axial_dev = float(np.abs(axial - axial[0]).max())
    out = TaskOutcome(
        success=True,
        metrics={
            "opening_deg": float(np.degrees(opened)),
            "max_opening_deg": float(np.degrees(ang.max())),
            "required_deg": float(np.degrees(need)),
            "radius_deviation_m": radius_dev,
            "axial_deviation_m": axial_dev,
            "handle_turn_error_deg": turn_error,
        },
    )
    if opened < need:
        out.success = False
        out.reasons.append(
            f"door open {np.degrees(opened):.0f} deg at release < required "
            f"{np.degrees(need):.0f} deg"
        )
    if radius_dev > 0.015 or axial_dev > 0.015:
        out.success = False
        out.reasons.append(
            f"handle leaves its circle (radius {radius_dev * 1000:.0f} mm, "
            f"axial {axial_dev * 1000:.0f} mm)"
        )
    return out


def check_wiping(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """Sponge: in contact with the table while it sweeps part of the selected mark."""
    s = truth.deploy.success
    mark = s["marks"][int(s.get("selected_mark", 0))]
    poly = np.asarray(mark["polyline"], float)
    sx, sy = (float(v) for v in s["sponge_footprint"])
    T_obj_body = _body_from_obj(truth)
    T_body = ex.T_world_obj[ex.held] @ T_obj_body
    verts = _body_vertices(truth, truth.deploy.manipulated)
    lowest = np.array([float((verts @ T[:3, :3].T + T[:3, 3])[:, 2].min()) for T in T_body])
    table_z = float(s.get("plane_point", [0, 0, 0])[2])
    gap = lowest - table_z
    contact = (gap <= 0.003) & (gap >= -SPONGE_COMPLIANCE_M)
    covered = np.zeros(len(poly), bool)
    for T, c in zip(T_body, contact, strict=True):
        if not c:
            continue
        local = (np.c_[poly, np.full(len(poly), table_z)] - T[:3, 3]) @ T[:3, :3]
        covered |= (np.abs(local[:, 0]) <= sx / 2) & (np.abs(local[:, 1]) <= sy / 2)
    fraction = float(covered.mean()) if len(poly) else 0.0
    out = TaskOutcome(
        success=True,
        metrics={
            "mark_covered_fraction": fraction,
            "contact_fraction": float(contact.mean()),
            "max_penetration_m": float(max(-gap.min(), 0.0)),
        },
    )
    if fraction < 0.25:
        out.success = False
        out.reasons.append(
            f"the sponge in contact sweeps only {fraction * 100:.0f}% of the mark (25% needed)"
        )
    depth = float(max(-gap.min(), 0.0))
    if depth > SPONGE_COMPLIANCE_M:
        out.success = False
        out.reasons.append(
            f"the sponge is pressed {depth * 1000:.0f} mm into the table, deeper than its "
            f"{SPONGE_COMPLIANCE_M * 1000:.0f} mm compliance"
        )
    return out


TASK_CHECKS: dict[str, Callable[[WorldTruth, Execution], TaskOutcome]] = {
    "apple_placement": check_placement,
    "bottle_placement": check_placement,
    "bar_tapping": check_tapping,
    "drawer_matching": check_drawer,
    "microwave_opening": check_door,
    "table_wiping": check_wiping,
}


def check_task(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """The success criterion of ``truth.task`` applied to an execution."""
    if truth.task not in TASK_CHECKS:  # the world's new tasks: strep/bench/new_task_checks.py
        from strep.bench.new_task_checks import NEW_TASK_CHECKS

        return NEW_TASK_CHECKS[truth.task](truth, ex)
    return TASK_CHECKS[truth.task](truth, ex)


def _open_m(data: Any) -> float | None:
    """The widest gripper command of a ``trajectory.npz``, m (None when not recorded)."""
    if "gripper" not in data or not np.size(data["gripper"]):
        return None
    return float(np.max(data["gripper"]))


def execution_from_npz(data: Any) -> Execution:
    """An :class:`Execution` from a compile ``trajectory.npz`` (SPEC section 7)."""
    return Execution(
        t=np.asarray(data["t"], float),
        q=np.asarray(data["q"], float),
        T_world_obj=np.asarray(data["object_achieved"], float),
        grasp_index=int(data["grasp_index"]),
        release_index=int(data["release_index"]),
        phase=np.asarray(data["phase"], int),
        gripper_open_m=_open_m(data),
    )


__all__ = ["Execution", "TaskOutcome", "check_task", "execution_from_npz", "pose_to_matrix"]
