"""Success checks of the world's new tasks (``strep.world.NEW_TASKS``), on an execution.

The criteria are the paper's, stated for supports that are raised or tilted and for
hinges in other orientations:

- ``block_on_stand``: the block rests on the raised stand's top (centroid within 5 cm of
  its centre, lowest point within 6 mm of the top): :func:`check_placement`.
- ``tin_on_ramp``: the tin comes to rest on the sloped board: centroid within 7 cm of the
  board's centre in the board's plane, bottom within 6 mm of the board, axis within
  15 deg of the board's normal (:func:`check_support_placement`).
- ``lid_opening``: the lid opens beyond 2/3 of the demonstrated angle, the handle on its
  circle about the hinge (15 mm): :func:`check_door`.
- ``board_wiping``: the sponge, in contact with the sloped board (over it, bottom within
  +3/-12 mm of its plane), sweeps at least 25 % of the mark's stroke
  (:func:`check_plane_wiping`).
- ``box_stacking``: the tea box rests on the crate's top, centred within 1.5 cm, edges
  aligned within 8 deg (either way round), tilted less than 8 deg
  (:func:`check_support_placement`).

Frames: world = Panda base; a support's frame has its origin at the top face's centre
and z along its normal. Metres, radians.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from strep.bench.checks import (
    Execution,
    TaskOutcome,
    _body_from_obj,
    _body_vertices,
    _settled,
    check_door,
    check_placement,
)
from strep.world.truth import WorldTruth


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return float(np.arccos(np.clip(a @ b, -1.0, 1.0)))


def check_support_placement(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """The released object rests on a (tilted or raised) support, aligned with it."""
    s = truth.deploy.success
    F = np.asarray(s["support_frame"], float)
    T_final, at_rest = _settled(truth, ex)
    verts = _body_vertices(truth, truth.deploy.manipulated)
    world = verts @ T_final[:3, :3].T + T_final[:3, 3]
    local = (world - F[:3, 3]) @ F[:3, :3]  # in the support's frame
    gap = float(local[:, 2].min())
    dist = float(np.linalg.norm(local.mean(0)[:2]))
    axis = T_final[:3, :3] @ np.asarray(s["upright_axis_body"], float)
    tilt = _angle(axis, F[:3, 2])
    out = TaskOutcome(
        success=True,
        metrics={
            "distance_to_center_m": dist,
            "support_gap_m": gap,
            "tilt_to_normal_deg": float(np.degrees(tilt)),
            "at_rest": float(at_rest),
        },
    )
    radius = float(s["target_radius"])
    if dist > radius or abs(gap) > 0.006:
        out.success = False
        out.reasons.append(
            f"not resting on the {truth.deploy.target} after release ({dist * 100:.1f} cm "
            f"from its centre, {gap * 1000:.0f} mm off its surface; {radius * 100:.1f} cm "
            "allowed)"
        )
    if tilt > float(s["max_tilt_rad"]):
        out.success = False
        out.reasons.append(
            f"not flat on the {truth.deploy.target} ({np.degrees(tilt):.0f} deg from its normal)"
        )
    if not at_rest:
        out.success = False
        out.reasons.append(f"still moving on the {truth.deploy.target} after release")
    if "max_yaw_error_rad" in s:
        x = T_final[:3, :3][:, 0]
        xl = F[:3, :3].T @ x
        period = 2.0 * np.pi / int(s.get("yaw_symmetry", 1))
        yaw = float(np.arctan2(xl[1], xl[0]))
        err = abs((yaw + period / 2) % period - period / 2)
        out.metrics["yaw_error_deg"] = float(np.degrees(err))
        if err > float(s["max_yaw_error_rad"]):
            out.success = False
            out.reasons.append(
                f"edges not aligned with the {truth.deploy.target} ({np.degrees(err):.0f} deg)"
            )
    return out


def check_plane_wiping(truth: WorldTruth, ex: Execution) -> TaskOutcome:
    """Sponge in contact with the plane (any orientation) sweeps part of the mark."""
    s = truth.deploy.success
    F = np.asarray(s["plane_frame"], float)
    mark = s["marks"][int(s.get("selected_mark", 0))]
    poly = np.asarray(mark["polyline"], float)
    poly_w = np.c_[poly, np.zeros(len(poly))] @ F[:3, :3].T + F[:3, 3]
    sx, sy = (float(v) for v in s["sponge_footprint"])
    T_body = ex.T_world_obj[ex.held] @ _body_from_obj(truth)
    verts = _body_vertices(truth, truth.deploy.manipulated)
    local = [((verts @ T[:3, :3].T + T[:3, 3]) - F[:3, 3]) @ F[:3, :3] for T in T_body]
    gap = np.array([float(v[:, 2].min()) for v in local])
    # over the support: the sponge's centre within the plane's extent (infinite for a table)
    half = np.asarray(s.get("plane_size", [np.inf, np.inf]), float) / 2
    over = np.array([bool((np.abs(v.mean(0)[:2]) <= half).all()) for v in local])
    contact = over & (gap <= 0.003) & (gap >= -0.012)
    covered = np.zeros(len(poly), bool)
    for T, c in zip(T_body, contact, strict=True):
        if c:
            local = (poly_w - T[:3, 3]) @ T[:3, :3]
            covered |= (np.abs(local[:, 0]) <= sx / 2) & (np.abs(local[:, 1]) <= sy / 2)
    fraction = float(covered.mean()) if len(poly) else 0.0
    out = TaskOutcome(
        success=True,
        metrics={
            "mark_covered_fraction": fraction,
            "contact_fraction": float(contact.mean()),
            "max_penetration_m": float(max(-gap[over].min(), 0.0)) if over.any() else 0.0,
        },
    )
    if fraction < 0.25:
        out.success = False
        out.reasons.append(
            f"the sponge in contact sweeps only {fraction * 100:.0f}% of the mark (25% needed)"
        )
    return out


NEW_TASK_CHECKS: dict[str, Callable[[WorldTruth, Execution], TaskOutcome]] = {
    "block_on_stand": check_placement,
    "tin_on_ramp": check_support_placement,
    "lid_opening": check_door,
    "board_wiping": check_plane_wiping,
    "box_stacking": check_support_placement,
}
