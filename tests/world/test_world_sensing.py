"""The world's sensors against its ground truth: depth, flow tracks, oracle pixels."""

from __future__ import annotations

import numpy as np
import pytest

from strep.scene import load_scene
from strep.skill.models import DeployReply
from strep.world import WorldCase, load_truth
from strep.world.oracle import Pointer, grasp_reply, grounding
from strep.world.render import build_raycaster, default_camera, render
from strep.world.tasks import TASK_DEFS


def test_depth_backprojects_onto_true_surfaces(bottle_case: WorldCase) -> None:
    from strep._open3d import o3d

    scene = load_scene(bottle_case.source)
    task = TASK_DEFS["bottle_placement"]
    lay = task.layout(0)
    exact = render(scene.camera, lay.bodies, lay.pose_list())
    both = (scene.depth > 0) & (exact.depth > 0)
    assert both.sum() > 0.85 * (exact.depth > 0).sum()  # most pixels have a reading
    z = exact.depth[both]
    err = scene.depth[both] - z
    sigma = 0.0015 * z**2  # the noise model: std grows with distance squared
    assert np.abs(np.median(err)) < 5e-4
    assert np.mean(np.abs(err) < 4 * sigma + 6e-4) > 0.99
    assert 0.6 < np.std(err / sigma) < 1.6  # the noise really is of that size
    # back-projected points lie on the true meshes
    pts = scene.camera.depth_image_to_world(scene.depth)[scene.depth > 0]
    rc, _ = build_raycaster(lay.bodies, lay.pose_list())
    d = rc.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    assert np.median(d) < 2e-3 and np.quantile(d, 0.99) < 1e-2
    # the bottle is measured: most of its pixels have depth
    mask = exact.label == lay.index("bottle")
    assert (scene.depth[mask] > 0).mean() > 0.7


def test_clean_tracks_follow_the_scripted_trajectory(clean_case: WorldCase) -> None:
    truth = load_truth(clean_case.root)
    cam = load_scene(clean_case.source).camera
    with np.load(clean_case.source / "flow.npz") as f:
        uv, points, visible = f["uv"], f["points"], f["visible"]
        assert bool(f["metric"])
    roles = np.array(list(truth.flow["roles"]))
    obj, bg = roles == "o", roles == "b"
    assert obj.sum() > 100 and bg.sum() > 50
    Tb = truth.body_trajectory_array()
    w0 = cam.camera_to_world(points[0, obj].astype(float))
    for t in range(0, truth.n_frames, 7):
        M = Tb[t] @ np.linalg.inv(Tb[0])
        expected = w0 @ M[:3, :3].T + M[:3, 3]
        got = cam.camera_to_world(points[t, obj].astype(float))
        assert np.abs(got - expected).max() < 2e-4, t
        np.testing.assert_allclose(cam.project_camera(points[t]), uv[t], atol=1e-2)
        wb = cam.camera_to_world(points[t, bg].astype(float))
        np.testing.assert_allclose(wb, cam.camera_to_world(points[0, bg].astype(float)), atol=2e-4)
    assert visible[0, obj].all()
    # the door really swings: by the demonstrated angle about the vertical hinge
    R = Tb[-1, :3, :3] @ Tb[0, :3, :3].T
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    assert angle == pytest.approx(truth.demo_params["opening_angle_rad"], abs=1e-6)
    assert angle > np.deg2rad(60)


def test_noisy_tracks_are_near_truth_with_outliers(bottle_case: WorldCase) -> None:
    truth = load_truth(bottle_case.root)
    cam = load_scene(bottle_case.source).camera
    with np.load(bottle_case.source / "flow.npz") as f:
        uv, points, visible = f["uv"], f["points"], f["visible"]
        assert not bool(f["metric"])
    roles = np.array(list(truth.flow["roles"]))
    assert set(roles) == {"o", "s", "d", "b", "h"}
    Tb = truth.body_trajectory_array()
    obj = roles == "o"
    # frame-0 3D truth of object tracks: back-project the frame-0 uv with the exact depth
    lay = TASK_DEFS["bottle_placement"].layout(0)
    exact = render(cam, lay.bodies, lay.pose_list())
    u0 = np.clip(np.round(uv[0, obj]).astype(int), 0, [cam.width - 1, cam.height - 1])
    w0 = exact.points[u0[:, 1], u0[:, 0]]
    assert (exact.label[u0[:, 1], u0[:, 0]] == lay.index("bottle")).mean() > 0.97
    t = truth.release_frame
    M = Tb[t] @ np.linalg.inv(Tb[0])
    uv_true = cam.project_world(w0 @ M[:3, :3].T + M[:3, 3])
    seen = visible[t, obj]
    assert seen.mean() > 0.3
    assert np.median(np.linalg.norm(uv[t, obj][seen] - uv_true[seen], axis=1)) < 2.0
    # non-metric depth: off by the recorded scale and shift
    s, b = truth.flow["depth_scale"], truth.flow["depth_shift"]
    assert 0.05 <= abs(s - 1) <= 0.10
    z_true = cam.world_to_camera(w0)[:, 2]
    np.testing.assert_allclose(np.median(points[0, obj, 2] - (s * z_true + b)), 0, atol=0.01)
    # stuck tracks stop following the bottle: real outliers, far from the rigid motion
    stuck = roles == "s"
    s0 = np.clip(np.round(uv[0, stuck]).astype(int), 0, [cam.width - 1, cam.height - 1])
    ws = exact.points[s0[:, 1], s0[:, 0]]
    uv_rigid = cam.project_world(ws @ M[:3, :3].T + M[:3, 3])
    assert np.median(np.linalg.norm(uv[t, stuck] - uv_rigid, axis=1)) > 10.0


CASES = [(t, None) for t in TASK_DEFS] + [
    ("apple_placement", "lemon"),
    ("table_wiping", "second_mark"),
    ("bottle_placement", "relaxed"),
]


@pytest.mark.parametrize(("task_name", "reuse"), CASES)
def test_oracle_pixels_land_on_the_right_objects(task_name: str, reuse: str | None) -> None:
    task = TASK_DEFS[task_name]
    cam = default_camera()
    for variant, deploy in ((0, False), (3, True)):
        lay = task.layout(variant, reuse=reuse, deploy=deploy)
        frame = render(cam, lay.bodies, lay.pose_list())
        pointer = Pointer(cam, frame, np.random.default_rng(variant), 1.5)
        g = grounding(task, lay, pointer)

        def on(px: list[int], body: str, frame=frame, lay=lay) -> bool:
            return bool(frame.label[px[1], px[0]] == lay.index(body))

        m = g.manipulated
        assert on(m.point, lay.manipulated), (variant, m)
        assert m.label == lay.body(lay.manipulated).label
        vs, us = np.nonzero(frame.label == lay.index(lay.manipulated))
        u0, v0, u1, v1 = m.box
        inside = (us >= u0) & (us <= u1) & (vs >= v0) & (vs <= v1)
        assert inside.mean() > 0.98
        tc = g.target
        if task.geometry == "point":
            assert tc.point is not None and on(tc.point, lay.cues.body)
        elif task.geometry in ("point_normal", "plane"):
            assert tc.surface is not None and len(tc.surface) >= 6
            assert all(on(p, lay.cues.body) for p in tc.surface)
            pts = np.array([frame.points[p[1], p[0]] for p in tc.surface])
            centre = np.asarray(lay.target_geometry.point)
            assert np.linalg.norm(pts - centre, axis=1).max() < 0.09
            assert np.abs(pts[:, 2] - centre[2]).max() < 1e-3  # all on the flat top
        elif task.geometry == "axis":
            assert tc.axis is not None and len(tc.axis.along) >= 2
            assert all(on(p, lay.cues.body) for p in [*tc.axis.along, tc.axis.origin])
            a, b = tc.axis.along[0], tc.axis.along[-1]
            d = frame.points[b[1], b[0]] - frame.points[a[1], a[0]]
            direction = np.asarray(lay.target_geometry.direction)
            assert d @ direction / np.linalg.norm(d) > 0.95  # first -> last gives the sign
        else:  # full_6D_pose: the lower drawer's box
            vs, us = np.nonzero(frame.label == lay.index(lay.target))
            u0, v0, u1, v1 = tc.box
            assert ((us >= u0) & (us <= u1) & (vs >= v0) & (vs <= v1)).mean() > 0.98
        if deploy:
            toward = cam.T_wc[:3, 3] - lay.poses[lay.manipulated][:3, 3]
            specs = task.grasps(lay, toward / np.linalg.norm(toward))
            reply = grasp_reply(lay, specs, pointer)
            assert len(reply.proposals) == 3
            for p in reply.proposals:
                assert on(p.anchor, lay.manipulated), p
    if reuse == "lemon":
        assert lay.manipulated == "lemon" and "apple" in lay.distractors
    if reuse == "second_mark":
        marks = lay.success["marks"]
        assert len(marks) == 2 and lay.success["selected_mark"] == 1
        assert lay.target_geometry.point == marks[1]["center"]


def test_relaxed_reuse_frees_the_upright_axis(tmp_path) -> None:
    from strep.world.oracle import deploy_reply

    task = TASK_DEFS["bottle_placement"]
    cam = default_camera()
    lay = task.layout(0, reuse="relaxed", deploy=True)
    pointer = Pointer(cam, render(cam, lay.bodies, lay.pose_list()), np.random.default_rng(0), 0)
    reply = DeployReply.model_validate(deploy_reply(task, lay, pointer, "relaxed").model_dump())
    place = reply.phases[1]
    assert place.orientation is not None and place.orientation.mode.value == "free"
    assert "does not need to stay upright" in lay.instruction


@pytest.mark.parametrize("task_name", ["bottle_placement", "drawer_matching"])
def test_texture_is_dense_enough_for_sift(task_name: str) -> None:
    import cv2

    from strep.world.render import to_uint8

    task = TASK_DEFS[task_name]
    cam = default_camera()
    sift = cv2.SIFT_create()
    descriptors = []
    for lay in (task.layout(0), task.layout(2, deploy=True)):
        f = render(cam, lay.bodies, lay.pose_list())
        gray = cv2.cvtColor(to_uint8(f.rgb), cv2.COLOR_RGB2GRAY)
        mask = (f.label == lay.index(lay.manipulated)).astype(np.uint8) * 255
        _, d = sift.detectAndCompute(gray, mask)
        descriptors.append(d)
    pairs = cv2.BFMatcher().knnMatch(descriptors[0], descriptors[1], k=2)
    good = [a for a, b in pairs if a.distance < 0.8 * b.distance]
    assert len(good) >= 15
