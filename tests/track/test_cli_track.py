"""``strep track`` end to end on an RGB-D recording made here (not by strep.world).

The scene: a camera looking down at a textured table (world z = 0) with a textured box
whose top face is 4 cm above it; the video is the box top moving in the image (the test
video of conftest.py) and the depth frames are the exact plane depths (table or box top),
with a hole from frame 10 on. So every lifted point's true height is known: 4 cm on the
object, 0 on the table.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from strep.cli import app
from strep.errors import StrepError
from strep.motion.flow import load_flow
from strep.scene import Camera
from strep.scene.io import write_scene

BOX_TOP = 0.04


def _plane_depth(cam: Camera, height: float) -> np.ndarray:
    v, u = np.mgrid[0 : cam.height, 0 : cam.width].astype(float)
    d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1)
    dz = d @ cam.T_wc[2, :3]
    return (height - cam.T_wc[2, 3]) / dz


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory, synth_video):  # type: ignore[no-untyped-def]
    import cv2

    sv = synth_video
    T, H, W = sv.frames.shape[:3]
    cam = Camera.looking_at(
        (0.35, -0.05, 0.75), (0.35, 0.0, 0.0), width=W, height=H, fx=300.0, fy=300.0,
        cx=159.5, cy=119.5, depth_scale=0.001,
    )  # fmt: skip
    table, top = _plane_depth(cam, 0.0), _plane_depth(cam, BOX_TOP)
    root = tmp_path_factory.mktemp("rec") / "scene"
    depths = []
    for t in range(T):
        m = cv2.warpAffine(sv.mask0.astype(np.float32), sv.A[t], (W, H)) > 0.5
        d = np.where(m, top, table)
        if t >= 10:  # from frame 10 on, a hole in the depth: no reading
            d[170:235, 10:110] = 0.0
        depths.append(d)
    write_scene(root, sv.frames[0], depths[0], cam)
    (root / "frames").mkdir()
    (root / "depth_frames").mkdir()
    for t in range(T):
        Image.fromarray(sv.frames[t]).save(root / "frames" / f"{t:06d}.png")
        units = np.round(depths[t] / cam.depth_scale).astype(np.uint16)
        Image.fromarray(units).save(root / "depth_frames" / f"{t:06d}.png")
    vv, uu = np.nonzero(sv.mask0)
    box = [int(uu.min()) - 3, int(vv.min()) - 3, int(uu.max()) + 3, int(vv.max()) + 3]
    return root, cam, box


def _run(args: list[str]) -> tuple[int, str]:
    """The command in-process, with ``strep.cli.main``'s mapping of project errors."""
    res = CliRunner().invoke(app, args)
    if isinstance(res.exception, StrepError):
        return res.exception.exit_code, res.output + str(res.exception)
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res.exit_code, res.output


def test_track_writes_a_metric_flow_on_the_right_surfaces(recording, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, cam, box = recording
    out = tmp_path / "flow.npz"
    args = ["track", str(root), "--box", *map(str, box), "--fps", "10", "-o", str(out)]
    code, text = _run(args)
    assert code == 0, text
    assert "seeded on the object" in text and "metric: true" in text
    flow = load_flow(out)
    assert flow.metric and flow.fps == 10.0 and flow.n_frames == 40
    world = cam.camera_to_world(flow.points.astype(float))
    u0, v0 = np.rint(flow.uv[0, :, 0]).astype(int), np.rint(flow.uv[0, :, 1]).astype(int)
    # object seeds sit on the box top (4 cm), the others on the table
    z0 = world[0, :, 2]
    on_obj = z0 > BOX_TOP / 2
    assert on_obj.sum() >= 50 and (~on_obj).sum() >= 20
    vis = flow.visible
    z = world[..., 2]
    assert np.median(np.abs(z[:, on_obj][vis[:, on_obj]] - BOX_TOP)) < 0.002
    assert np.median(np.abs(z[:, ~on_obj][vis[:, ~on_obj]])) < 0.002
    # tracks inside the depth hole have no 3D position: invisible there
    in_hole = (u0 > 11) & (u0 < 108) & (v0 > 171) & (v0 < 233)  # 3 x 3 window all in the hole
    assert in_hole.sum() >= 3 and vis[:10, in_hole].all() and not vis[10:, in_hole].any()
    # deterministic: the same file again
    out2 = tmp_path / "flow2.npz"
    code, text = _run([*args[:-1], str(out2)])
    assert code == 0, text
    a, b = np.load(out), np.load(out2)
    assert all(np.array_equal(a[k], b[k]) for k in a.files)


def test_bad_inputs_exit_2(recording, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, cam, box = recording
    o = str(tmp_path / "f.npz")
    code, text = _run(["track", str(root), "--fps", "10", "-o", o])
    assert code == 2 and "--box" in text  # no vlm/source.json and no --box
    keyframes = tmp_path / "keyframes"
    keyframes.mkdir()
    for t in (0, 5, 9):
        (keyframes / f"{t:06d}.png").write_bytes((root / "frames" / f"{t:06d}.png").read_bytes())
    code, text = _run(["track", str(root), "--video", str(keyframes), "--box", *map(str, box),
                       "--fps", "10", "-o", o])  # fmt: skip
    assert code == 2 and "without gaps" in text
    short = tmp_path / "short_depth.npy"
    np.save(short, np.ones((3, cam.height, cam.width), np.float32))
    code, text = _run(["track", str(root), "--depth", str(short), "--box", *map(str, box),
                       "--fps", "10", "-o", o])  # fmt: skip
    assert code == 2 and "3 depth maps for a video of 40 frames" in text
    code, text = _run(["track", str(root), "--box", "1", "2", "3", "4", "--fps", "10", "-o", o])
    assert code == 2
    assert not Path(o).exists()


def test_frame0_must_be_the_scene_image(recording, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, _cam, box = recording
    other = tmp_path / "other"
    other.mkdir()
    for t in range(40):
        img = np.asarray(Image.open(root / "frames" / f"{t:06d}.png"))
        Image.fromarray(255 - img).save(other / f"{t:06d}.png")
    res = subprocess.run(
        [sys.executable, "-c", "from strep.cli import main; main()", "track", str(root),
         "--video", str(other), "--box", *map(str, box), "--fps", "10", "-o",
         str(tmp_path / "f.npz")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert "frame 0 differs" in res.stderr and "Traceback" not in res.stderr
