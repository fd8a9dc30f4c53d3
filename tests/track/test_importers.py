"""Importers of learned trackers' outputs, on small arrays made here in their formats.

CoTracker / CoTracker3: ``pred_tracks`` (B, T, N, 2), ``pred_visibility`` (B, T, N) (or
(B, T, N, 1)), plus a depth sequence. SpatialTrackerV2 / TAPIP3D ("tapip3d format"):
``coords`` (T, N, 3) world, ``extrinsics`` (T, 4, 4) world-to-camera, ``intrinsics``
(T, 3, 3) at the tracker's resolution, ``visibs`` (T, N[, 1]), ``video`` (T, 3, H, W).
Every malformed file is exit 2 with a message naming the array.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from strep.cli import app
from strep.errors import StrepError, StrepInputError
from strep.motion.flow import load_flow
from strep.scene import Camera
from strep.scene.io import write_scene
from strep.track.importers import available_importers, get_importer
from strep.track.io import read_depth

T, N = 6, 40
W, H = 160, 120


def _camera() -> Camera:
    return Camera.looking_at(
        (0.8, -0.3, 0.6), (0.3, 0.0, 0.05), width=W, height=H, fx=150.0, fy=151.0, cx=79.5,
        cy=59.7, depth_scale=0.001,
    )  # fmt: skip


def _world_tracks(cam: Camera, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(camera-frame points (T, N, 3), pixels (T, N, 2)): a rigid cluster moving in depth."""
    gu, gv = np.meshgrid(np.linspace(20, W - 30, 8), np.linspace(15, H - 25, 5))
    uv0 = np.c_[gu.ravel(), gv.ravel()] + rng.uniform(-1, 1, (N, 2))  # 16+ px apart
    z0 = rng.uniform(0.7, 0.9, N)
    p0 = cam.pixels_to_camera(uv0, z0)
    steps = np.linspace(0, 1, T)[:, None, None]
    pts = p0[None] + steps * np.array([0.03, -0.02, 0.05])
    return pts, cam.project_camera(pts)


@pytest.fixture()
def scene(tmp_path: Path) -> tuple[Path, Camera, np.ndarray, np.ndarray]:
    cam = _camera()
    rng = np.random.default_rng(3)
    pts, uv = _world_tracks(cam, rng)
    root = tmp_path / "scene"
    write_scene(root, np.zeros((H, W, 3), np.uint8), np.full((H, W), 0.8), cam)
    return root, cam, pts, uv


def _depth_npz(path: Path, cam: Camera, pts: np.ndarray, uv: np.ndarray) -> Path:
    """A (T, H, W) depth array with each track's depth painted around its pixel (3 x 3)."""
    n = len(pts)
    d = np.zeros((n, H, W), np.float32)
    for t in range(n):
        for (u, v), z in zip(np.rint(uv[t]).astype(int), pts[t, :, 2], strict=True):
            d[t, v - 1 : v + 2, u - 1 : u + 2] = z
    np.savez(path, depths=d)
    return path


def test_registry_lists_every_format() -> None:
    assert {"cotracker", "cotracker3", "spatracker2", "tapip3d"} <= set(available_importers())
    with pytest.raises(StrepInputError, match="unknown tracker format"):
        get_importer("raft")


@pytest.mark.parametrize("vis_shape", ["BTN", "BTN1"])
def test_cotracker_lifts_through_depth(scene, tmp_path: Path, vis_shape: str) -> None:  # type: ignore[no-untyped-def]
    _root, cam, pts, uv = scene
    vis = np.ones((1, T, N), bool)
    vis[0, 2:4, :5] = False  # occluded for two frames
    if vis_shape == "BTN1":
        vis = vis[..., None]
    f = tmp_path / "cotracker.npz"
    np.savez(f, pred_tracks=uv[None].astype(np.float32), pred_visibility=vis)
    depth = read_depth(_depth_npz(tmp_path / "d.npz", cam, pts, uv), cam)
    flow = get_importer("cotracker")(f, cam, depth, 20.0, None)
    assert flow.uv.shape == (T, N, 2) and flow.points.shape == (T, N, 3)
    assert not flow.metric  # float depth from a model is not metric unless said so
    assert not flow.visible[2:4, :5].any() and flow.visible[:, 5:].all()
    err = np.linalg.norm(flow.points - pts, axis=-1)[flow.visible]
    assert err.max() < 1e-5
    assert flow.fps == 20.0


def test_cotracker_probabilities_are_thresholded(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _root, cam, pts, uv = scene
    p = np.full((1, T, N), 0.9, np.float32)
    p[0, 1, 0] = 0.2
    f = tmp_path / "c.npz"
    np.savez(f, pred_tracks=uv[None], pred_visibility=p)
    depth = read_depth(_depth_npz(tmp_path / "d.npz", cam, pts, uv), cam)
    flow = get_importer("cotracker3")(f, cam, depth, 10.0, None)
    assert not flow.visible[1, 0] and flow.visible[0, 0]


@pytest.mark.parametrize("name", ["spatracker2", "tapip3d"])
def test_3d_tracks_to_source_camera(scene, tmp_path: Path, name: str) -> None:  # type: ignore[no-untyped-def]
    _root, cam, pts, uv = scene
    # the tracker's world: some rigid frame; a static camera; half-resolution intrinsics
    ang = 0.4
    Rw = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    T_wc = np.eye(4)
    T_wc[:3, :3], T_wc[:3, 3] = Rw, [0.1, -0.2, 0.3]
    coords = pts @ Rw.T + T_wc[:3, 3]
    E = np.repeat(np.linalg.inv(T_wc)[None], T, axis=0)
    Wt, Ht = W // 2, H // 2
    K = cam.K.copy()
    K[0] *= Wt / W
    K[1] *= Ht / H
    K[0, 2] = (cam.cx + 0.5) * Wt / W - 0.5
    K[1, 2] = (cam.cy + 0.5) * Ht / H - 0.5
    vis = np.ones((T, N, 1), np.float32)
    vis[3, 7] = 0.0
    f = tmp_path / "result.npz"
    np.savez(
        f,
        coords=coords.astype(np.float32),
        extrinsics=E.astype(np.float32),
        intrinsics=np.repeat(K[None], T, 0).astype(np.float32),
        visibs=vis,
        video=np.zeros((T, 3, Ht, Wt), np.float32),
        depths=np.ones((T, Ht, Wt), np.float32),
    )
    flow = get_importer(name)(f, cam, None, 15.0, None)
    assert not flow.metric and not flow.visible[3, 7] and flow.visible.sum() == T * N - 1
    assert np.abs(flow.uv - uv).max() < 1e-3
    assert np.abs(flow.points - pts).max() < 1e-5


def _run(args: list[str]) -> tuple[int, str]:
    """The command in-process, with ``strep.cli.main``'s mapping of project errors."""
    res = CliRunner().invoke(app, args)
    if isinstance(res.exception, StrepError):
        return res.exception.exit_code, res.output + str(res.exception)
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res.exit_code, res.output


def _cli_error(args: list[str]) -> str:
    """Run through strep.cli.main's error mapping: StrepInputError -> exit 2, message."""
    import subprocess
    import sys

    res = subprocess.run(
        [sys.executable, "-c", "from strep.cli import main; main()", *args],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    return res.stderr


def test_cli_imports_cotracker(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, cam, pts, uv = scene
    f = tmp_path / "c.npz"
    np.savez(f, pred_tracks=uv[None], pred_visibility=np.ones((1, T, N), bool))
    d = _depth_npz(tmp_path / "d.npz", cam, pts, uv)
    code, out = _run(["track", str(root), "--from", "cotracker", str(f), "--depth", str(d),
                      "--fps", "12"])  # fmt: skip
    assert code == 0, out
    flow = load_flow(root / "flow.npz")
    assert flow.n_tracks == N and flow.fps == 12.0
    # an existing flow is not replaced without --force
    code, out = _run(["track", str(root), "--from", "cotracker", str(f), "--depth", str(d),
                      "--fps", "12"])  # fmt: skip
    assert code == 2 and "already exists" in out


def _malformed_cases(uv: np.ndarray) -> list[tuple[str, dict[str, np.ndarray], str]]:
    good_t = uv[None].astype(np.float32)
    good_v = np.ones((1, T, N), bool)
    nan_t = good_t.copy()
    nan_t[0, 2, 3] = np.nan
    far = good_t + 5000
    return [
        ("missing visibility", {"pred_tracks": good_t}, "pred_visibility"),
        ("missing tracks", {"pred_visibility": good_v}, "pred_tracks"),
        ("tracks not (B,T,N,2)", {"pred_tracks": good_t[..., :1], "pred_visibility": good_v},
         "pred_tracks"),
        ("batch of two", {"pred_tracks": np.concatenate([good_t, good_t]),
                          "pred_visibility": good_v}, "pred_tracks"),
        ("visibility shape", {"pred_tracks": good_t, "pred_visibility": good_v[:, :, :3]},
         "pred_visibility"),
        ("visibility values", {"pred_tracks": good_t, "pred_visibility": good_v * 3.0},
         "pred_visibility"),
        ("NaN at a visible entry", {"pred_tracks": nan_t, "pred_visibility": good_v},
         "pred_tracks"),
        ("off the image", {"pred_tracks": far, "pred_visibility": good_v}, "pred_tracks"),
        ("strings", {"pred_tracks": np.array(["a"] * 4), "pred_visibility": good_v},
         "pred_tracks"),
    ]  # fmt: skip


def test_malformed_cotracker_files_exit_2_naming_the_array(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, cam, pts, uv = scene
    d = _depth_npz(tmp_path / "d.npz", cam, pts, uv)
    for i, (what, arrays, name) in enumerate(_malformed_cases(uv)):
        f = tmp_path / f"bad{i}.npz"
        np.savez(f, **arrays)
        code, out = _run(["track", str(root), "--from", "cotracker", str(f), "--depth", str(d),
                          "--fps", "10", "-o", str(tmp_path / f"o{i}.npz")])  # fmt: skip
        assert code == 2, (what, out)
        assert f"'{name}'" in out, (what, out)
        assert not (tmp_path / f"o{i}.npz").exists()


def test_cotracker_without_depth_or_fps(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _root, cam, pts, uv = scene
    f = tmp_path / "c.npz"
    np.savez(f, pred_tracks=uv[None], pred_visibility=np.ones((1, T, N), bool))
    with pytest.raises(StrepInputError, match="pass --depth"):
        get_importer("cotracker")(f, cam, None, 10.0, None)
    depth = read_depth(_depth_npz(tmp_path / "d.npz", cam, pts, uv), cam)
    with pytest.raises(StrepInputError, match="pass --fps"):
        get_importer("cotracker")(f, cam, depth, None, None)
    short = read_depth(_depth_npz(tmp_path / "d2.npz", cam, pts[:3], uv[:3]), cam)
    with pytest.raises(StrepInputError, match="3 depth maps for 6 frames"):
        get_importer("cotracker")(f, cam, short, 10.0, None)


def test_malformed_3d_files_exit_2_naming_the_array(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, cam, pts, _uv = scene
    K = np.repeat(cam.K[None], T, 0)
    E = np.repeat(np.eye(4)[None], T, 0)
    good = {"coords": pts, "visibs": np.ones((T, N), bool), "intrinsics": K, "extrinsics": E}
    nan = pts.copy()
    nan[1, 1] = np.nan
    cases = [
        ("no coords", {k: v for k, v in good.items() if k != "coords"}, "coords"),
        ("coords 2-D", {**good, "coords": pts[..., :2]}, "coords"),
        ("no visibs", {k: v for k, v in good.items() if k != "visibs"}, "visibs"),
        ("visibs shape", {**good, "visibs": np.ones((T, N + 1), bool)}, "visibs"),
        ("no intrinsics", {k: v for k, v in good.items() if k != "intrinsics"}, "intrinsics"),
        ("intrinsics shape", {**good, "intrinsics": K[:, :2]}, "intrinsics"),
        ("extrinsics shape", {**good, "extrinsics": E[:2]}, "extrinsics"),
        ("NaN coords", {**good, "coords": nan}, "coords"),
        ("behind the camera", {**good, "coords": -pts}, "coords"),
    ]
    for i, (what, arrays, name) in enumerate(cases):
        f = tmp_path / f"bad{i}.npz"
        np.savez(f, **arrays)
        for fmt in ("spatracker2", "tapip3d"):
            code, out = _run(["track", str(root), "--from", fmt, str(f), "--fps", "10", "-o",
                              str(tmp_path / f"o{i}.npz")])  # fmt: skip
            assert code == 2, (what, fmt, out)
            assert f"'{name}'" in out, (what, fmt, out)


def test_unreadable_files(scene, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    root, *_ = scene
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    msg = _cli_error(["track", str(root), "--from", "tapip3d", str(junk), "--fps", "5"])
    assert "junk.npz" in msg and "not a readable" in msg
    msg = _cli_error(["track", str(root), "--from", "tapip3d", str(tmp_path / "none.npz")])
    assert "not found" in msg
