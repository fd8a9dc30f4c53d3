"""Accuracy of grounding on raycast RGB-D scenes with realistic depth damage (conftest).

Bounds (brief of issue 6): point < 1 cm; normal and axis direction < 3 deg; object
frame and full 6D pose < 1 cm and < 3 deg; grasp anchor < 1 cm from the true surface.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strep.grounding import (
    deployment_object_frame,
    draw_overlay,
    estimate_table_plane,
    grasp_candidates,
    ground_target,
    ground_target_pair,
    lift_pixel,
    object_frame,
    register_object,
    segment_object,
)
from strep.skill.models import AxisCue, GraspReply, ManipulatedCue, TargetCue


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def rot_err_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude()))


def body_point(r, name: str, local) -> np.ndarray:
    T = r.body_by_name(name).T_world_body
    return T[:3, :3] @ np.asarray(local, float) + T[:3, 3]


def manip_cue(r, name: str) -> ManipulatedCue:
    return ManipulatedCue(
        label=name, point=r.pixel_of(r.body_by_name(name).T_world_body[:3, 3]), box=r.box_of(name)
    )


def motion(src, dep, name: str) -> np.ndarray:
    """True rigid motion of a body from the source to the deployment world."""
    return dep.body_by_name(name).T_world_body @ np.linalg.inv(src.body_by_name(name).T_world_body)


def test_table_plane(tabletop) -> None:
    p, n = estimate_table_plane(tabletop["source"].scene)
    assert angle_deg(n, np.array([0.0, 0.0, 1.0])) < 0.5
    assert abs(p[2]) < 0.002


def test_lift_pixel_on_every_body(tabletop) -> None:
    r = tabletop["source"]
    for name in ("box", "bottle", "cabinet", "wide", "table"):
        vv, uu = np.nonzero(r.mask(name))
        i = len(vv) // 2
        p = lift_pixel(r.scene, [int(uu[i]), int(vv[i])], cue="test")
        assert np.linalg.norm(p - r.points[vv[i], uu[i]]) < 0.01, name


def test_point_target(tabletop) -> None:
    r = tabletop["source"]
    p_true = body_point(r, "wide", [0.02, -0.01, 0.025])
    cue = TargetCue(label="wide", box=r.box_of("wide"), point=r.pixel_of(p_true))
    t = ground_target(r.scene, "point", cue)
    assert np.linalg.norm(t.point - p_true) < 0.01


@pytest.mark.parametrize("kind", ["point_normal", "plane"])
def test_surface_targets_on_a_tilted_ramp(tabletop, kind) -> None:
    r = tabletop["source"]
    T = r.body_by_name("ramp").T_world_body
    n_true = T[:3, 2]
    face = [
        body_point(r, "ramp", [x, y, 0.015])
        for x, y in [(-0.05, -0.04), (0.05, -0.04), (0.0, 0.05)]
    ]
    cue = TargetCue(label="ramp", box=r.box_of("ramp"), surface=[r.pixel_of(p) for p in face])
    t = ground_target(r.scene, kind, cue)
    assert angle_deg(t.normal, n_true) < 3.0  # oriented: up / toward the camera
    assert abs(float((t.point - face[0]) @ n_true)) < 0.005  # on the true plane
    assert np.linalg.norm(t.point - np.mean(face, axis=0)) < 0.01


def test_axis_target_on_a_vertical_edge(tabletop) -> None:
    r = tabletop["source"]
    T = r.body_by_name("cabinet").T_world_body
    along = [
        r.pixel_of(body_point(r, "cabinet", [0.067, -0.105, z])) for z in (-0.06, -0.02, 0.02, 0.06)
    ]
    origin = r.pixel_of(body_point(r, "cabinet", [0.067, -0.105, 0.0]))
    cue = TargetCue(label="door", box=r.box_of("cabinet"), axis=AxisCue(along=along, origin=origin))
    t = ground_target(r.scene, "axis", cue)
    d_true = T[:3, 2]
    assert t.direction @ d_true > 0  # sign: first -> last along pixel (bottom -> top)
    assert angle_deg(t.direction, d_true) < 3.0
    edge = body_point(r, "cabinet", [0.07, -0.11, 0.0])
    rel = t.point - edge
    assert np.linalg.norm(rel - (rel @ d_true) * d_true) < 0.01
    # reversing the along pixels flips the sign
    cue_rev = TargetCue(label="door", box=cue.box, axis=AxisCue(along=along[::-1], origin=origin))
    assert ground_target(r.scene, "axis", cue_rev).direction @ d_true < 0


@pytest.mark.parametrize("name", ["box", "bottle", "cabinet", "wide"])
def test_object_frame_at_the_centroid(tabletop, name) -> None:
    r = tabletop["source"]
    f = object_frame(r.scene, manip_cue(r, name))
    truth = r.points[r.mask(name)].mean(axis=0)  # centroid of the visible surface
    assert np.linalg.norm(f.origin - truth) < 0.01
    np.testing.assert_allclose(f.T_world_obj[:3, :3], np.eye(3))
    iou = (f.mask & r.mask(name)).sum() / (f.mask | r.mask(name)).sum()
    assert iou > 0.85
    assert 0 < len(f.points_obj) <= 2000
    np.testing.assert_allclose(f.points_obj.mean(axis=0), 0.0, atol=0.003)
    # contact offset: origin height above the table (every body rests on z = 0)
    assert abs(f.contact_offset_m - truth[2]) < 0.01


@pytest.mark.parametrize("name", ["box", "cabinet", "wide"])
def test_deployment_object_frame_is_the_carried_source_frame(tabletop, name) -> None:
    src, dep = tabletop["source"], tabletop["deploy"]
    fs = object_frame(src.scene, manip_cue(src, name))
    fd = deployment_object_frame(src.scene, manip_cue(src, name), dep.scene, manip_cue(dep, name))
    truth = motion(src, dep, name) @ fs.T_world_obj
    assert np.linalg.norm(fd.origin - truth[:3, 3]) < 0.01
    assert rot_err_deg(fd.T_world_obj, truth) < 3.0
    assert fd.registration is not None and fd.registration.n_inliers >= 6
    assert abs(fd.contact_offset_m - fs.contact_offset_m) < 0.01


def test_symmetric_bottle_registration_keeps_position_and_tilt(tabletop) -> None:
    """A cylinder's spin about its axis is only seen through texture (measured <= 1.2 deg
    over 5 noise seeds with the joint refinement; plain ICP spins it by ~10 deg)."""
    src, dep = tabletop["source"], tabletop["deploy"]
    fs = object_frame(src.scene, manip_cue(src, "bottle"))
    fd = deployment_object_frame(
        src.scene, manip_cue(src, "bottle"), dep.scene, manip_cue(dep, "bottle")
    )
    truth = motion(src, dep, "bottle") @ fs.T_world_obj
    assert np.linalg.norm(fd.origin - truth[:3, 3]) < 0.01
    assert angle_deg(fd.T_world_obj[:3, 2], truth[:3, 2]) < 3.0
    assert rot_err_deg(fd.T_world_obj, truth) < 3.0


def test_register_object_maps_source_points(tabletop) -> None:
    src, dep = tabletop["source"], tabletop["deploy"]
    reg = register_object(src.scene, src.box_of("wide"), dep.scene, dep.box_of("wide"))
    M = motion(src, dep, "wide")
    pts = src.points[src.mask("wide")][::50]
    err = np.linalg.norm(
        pts @ reg.T_dep_src[:3, :3].T + reg.T_dep_src[:3, 3] - (pts @ M[:3, :3].T + M[:3, 3]),
        axis=1,
    )
    assert err.max() < 0.01
    assert reg.rmse_m < 0.005 and reg.n_inliers <= reg.n_matches


def test_full_6d_pose_pair(tabletop) -> None:
    src, dep = tabletop["source"], tabletop["deploy"]
    cs = TargetCue(label="cabinet", box=src.box_of("cabinet"))
    cd = TargetCue(label="cabinet", box=dep.box_of("cabinet"))
    ts, td = ground_target_pair(src.scene, cs, dep.scene, cd, "full_6D_pose")
    truth_src = src.points[src.mask("cabinet")].mean(axis=0)
    assert np.linalg.norm(ts.pose[:3, 3] - truth_src) < 0.01
    truth = motion(src, dep, "cabinet") @ ts.pose
    assert np.linalg.norm(td.pose[:3, 3] - truth[:3, 3]) < 0.01
    assert rot_err_deg(td.pose, truth) < 3.0


def test_pair_of_other_geometries_grounds_each_scene(tabletop) -> None:
    src, dep = tabletop["source"], tabletop["deploy"]
    cues = [
        TargetCue(
            label="wide",
            box=r.box_of("wide"),
            point=r.pixel_of(body_point(r, "wide", [0, 0, 0.025])),
        )
        for r in (src, dep)
    ]
    ts, td = ground_target_pair(src.scene, cues[0], dep.scene, cues[1], "point")
    assert np.linalg.norm(ts.point - body_point(src, "wide", [0, 0, 0.025])) < 0.01
    assert np.linalg.norm(td.point - body_point(dep, "wide", [0, 0, 0.025])) < 0.01


def _box_reply(r) -> GraspReply:
    top = body_point(r, "box", [0, 0, 0.05])
    ya, yb = body_point(r, "box", [0, -0.04, 0.05]), body_point(r, "box", [0, 0.04, 0.05])
    return GraspReply.model_validate(
        {
            "proposals": [
                {
                    "anchor": r.pixel_of(top),
                    "pointing": "down",
                    "opening": {"cue": "pixels", "pixels": [r.pixel_of(ya), r.pixel_of(yb)]},
                },
                {"anchor": r.pixel_of(top), "pointing": "down", "opening": {"cue": "normal"}},
                {
                    "anchor": r.pixel_of(body_point(r, "box", [0.0, 0.0, 0.0])),
                    "pointing": "inward",
                    "opening": {"cue": "pixels", "pixels": [r.pixel_of(ya), r.pixel_of(yb)]},
                },
            ]
        }
    )


def test_down_grasp_on_the_box(tabletop, tmp_path) -> None:
    r = tabletop["source"]
    top = body_point(r, "box", [0, 0, 0.05])
    mask = segment_object(r.scene, r.box_of("box"), point=r.pixel_of(top))
    gs = grasp_candidates(r.scene, _box_reply(r), mask)
    assert [(g.proposal, g.flipped) for g in gs] == [
        (i, f) for i in range(3) for f in (False, True)
    ]
    g, gf = gs[0], gs[1]
    assert g.feasible and gf.feasible
    T = g.T_world_tcp
    R_box = r.body_by_name("box").T_world_body[:3, :3]
    # anchor on the true top surface; TCP 2 cm below it at the box's centre line
    assert abs(g.anchor_world[2] - 0.10) < 0.01
    assert np.linalg.norm(T[:3, 3] - body_point(r, "box", [0, 0, 0.03])) < 0.01
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1], atol=1e-9)  # z_i down
    assert angle_deg(T[:3, 1], R_box[:, 1]) < 3.0  # y_i along the two pixels' direction
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert np.linalg.det(T[:3, :3]) > 0.999
    np.testing.assert_allclose(gf.T_world_tcp[:3, :2], -T[:3, :2])  # flipped about z
    assert abs(g.width_m - 0.05) < 0.01  # the box is 5 cm across y
    # normal cue on the top face is parallel to the down approach: rejected with a reason
    assert not gs[2].feasible and "approach" in gs[2].reason
    assert gs[2].reason.startswith("grasps.proposals[1].opening")
    draw_overlay(r.scene, grasps=gs, mask=mask, path=tmp_path / "g.png")
    assert (tmp_path / "g.png").stat().st_size > 1000


def test_inward_grasp_on_the_bottle_side(tabletop) -> None:
    r = tabletop["source"]
    T_b = r.body_by_name("bottle").T_world_body
    cam = r.scene.camera.T_wc[:3, 3]
    toward = (cam - T_b[:3, 3])[:2]
    toward = np.array([*toward / np.linalg.norm(toward), 0.0])
    across = np.cross([0, 0, 1.0], toward)
    side = T_b[:3, 3] + 0.032 * toward + [0, 0, 0.02]
    pix = [r.pixel_of(T_b[:3, 3] + s * 0.05 * across + [0, 0, 0.02]) for s in (1, -1)]
    reply = GraspReply.model_validate(
        {
            "proposals": [
                {
                    "anchor": r.pixel_of(side),
                    "pointing": "inward",
                    "opening": {"cue": "pixels", "pixels": pix},
                }
            ]
        }
    )
    mask = segment_object(r.scene, r.box_of("bottle"), point=r.pixel_of(side))
    g = grasp_candidates(r.scene, reply, mask)[0]
    assert g.feasible
    # p_i on the true cylinder surface
    radial = np.linalg.norm(g.anchor_world[:2] - T_b[:2, 3])
    assert abs(radial - 0.032) < 0.01
    assert angle_deg(-g.T_world_tcp[:3, 2], toward) < 10.0  # z_i = -n, into the bottle
    # TCP near the bottle axis at the anchor's height
    assert np.linalg.norm(g.T_world_tcp[:2, 3] - T_b[:2, 3]) < 0.01
    assert 0.04 < g.width_m < 0.075


def test_too_wide_object_and_table_anchor_are_rejected(tabletop) -> None:
    r = tabletop["source"]
    top = body_point(r, "wide", [0, 0, 0.025])
    ya, yb = body_point(r, "wide", [0, -0.08, 0.025]), body_point(r, "wide", [0, 0.08, 0.025])
    table_px = r.pixel_of(body_point(r, "wide", [0.0, 0.11, -0.025]))
    reply = GraspReply.model_validate(
        {
            "proposals": [
                {
                    "anchor": r.pixel_of(top),
                    "pointing": "down",
                    "opening": {"cue": "pixels", "pixels": [r.pixel_of(ya), r.pixel_of(yb)]},
                },
                {
                    "anchor": table_px,
                    "pointing": "down",
                    "opening": {"cue": "pixels", "pixels": [r.pixel_of(ya), r.pixel_of(yb)]},
                },
            ]
        }
    )
    mask = segment_object(r.scene, r.box_of("wide"), point=r.pixel_of(top))
    sloppy = mask.copy()  # a segment that leaks onto the table around the anchor
    u, v = table_px
    sloppy[v - 6 : v + 7, u - 6 : u + 7] = True
    gs = grasp_candidates(r.scene, reply, sloppy)
    assert not gs[0].feasible and "0.08 m jaws" in gs[0].reason
    assert gs[0].width_m is not None and abs(gs[0].width_m - 0.12) < 0.015
    assert gs[0].T_world_tcp is not None
    assert not gs[2].feasible and "table plane" in gs[2].reason


def test_attached_door_is_cut_out_of_its_cabinet(cabinet_door) -> None:
    r = cabinet_door
    door = r.mask("door") | r.mask("handle")
    vv, uu = np.nonzero(door)
    box = [int(uu.min()) - 2, int(vv.min()) - 2, int(uu.max()) + 2, int(vv.max()) + 2]
    centre = r.pixel_of(r.body_by_name("door").T_world_body[:3, 3] + [0.0, -0.04, 0.03])
    m = segment_object(r.scene, box, point=centre)
    iou = (m & door).sum() / (m | door).sum()
    assert iou > 0.8
    assert (m & r.mask("cabinet")).sum() < 0.05 * m.sum()


@pytest.mark.parametrize("name", ["bottle", "box"])
def test_tight_box_around_a_free_object_is_not_treated_as_attached(tabletop, name) -> None:
    r = tabletop["source"]
    tight = r.box_of(name, pad=0)
    cue = ManipulatedCue(
        label=name, point=r.pixel_of(r.body_by_name(name).T_world_body[:3, 3]), box=tight
    )
    f = object_frame(r.scene, cue)
    iou = (f.mask & r.mask(name)).sum() / (f.mask | r.mask(name)).sum()
    assert iou > 0.85
