"""``strep world --flow tracked`` -> ``strep acquire``, through real processes (opt-in, slow).

Rendering a whole video costs about 0.3 s CPU per frame, so these tests run only with
``STREP_WORLD_TESTS=1`` (like tests/grounding/test_grounding_world.py). They check that the
tracked flow of a rendered case is what ``strep track`` writes on the same files (the
world calls the same code on the same pixels), and that acquisition from it recovers the
true object trajectory within the issue's target (median 5 mm / 2 deg).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

if os.environ.get("STREP_WORLD_TESTS") != "1":
    pytest.skip("set STREP_WORLD_TESTS=1 to run the world-case tests", allow_module_level=True)

CLI = [sys.executable, "-c", "from strep.cli import main; main()"]


def _run(*args: str) -> str:
    res = subprocess.run([*CLI, *args], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    return res.stdout


def test_world_tracked_flow_acquires_the_true_motion(tmp_path: Path) -> None:
    from strep.world import load_truth

    case = tmp_path / "drawer"
    out = _run("world", "drawer_matching", "--flow", "tracked", "-o", str(case))
    assert "flow tracked" in out
    src = case / "source"
    n = len(list((src / "frames").glob("*.png")))
    assert n == len(list((src / "depth_frames").glob("*.png"))) == load_truth(case).n_frames
    assert (src / "video.mp4").stat().st_size > 10_000
    _run("track", str(src), "-o", str(tmp_path / "again.npz"))
    a, b = np.load(src / "flow.npz"), np.load(tmp_path / "again.npz")
    for k in ("uv", "points", "visible"):
        assert np.array_equal(a[k], b[k]), k
    assert bool(a["metric"])
    _run("acquire", str(src), "-o", str(tmp_path / "skill"))
    poses = np.load(tmp_path / "skill" / "trajectory.npz")["poses"]
    truth = load_truth(case).trajectory_array()
    dp = np.linalg.norm(poses[:, :3, 3] - truth[:, :3, 3], axis=1)
    c = (np.einsum("nij,nij->n", poses[:, :3, :3], truth[:, :3, :3]) - 1) / 2
    dr = np.degrees(np.arccos(np.clip(c, -1, 1)))
    assert np.median(dp) < 0.005 and np.median(dr) < 2.0


@pytest.mark.timeout(3600)  # renders 77-87 frames: minutes on a loaded machine
@pytest.mark.parametrize("demo", [0, 1])
def test_microwave_door_is_followed_past_edge_on_by_the_hand_over(
    tmp_path: Path, demo: int
) -> None:
    """The door's front face turns edge-on at ~45 deg; without the hand-over every track is
    lost by frame 40 and the recovered door stops there (71 mm / 19 deg median error).
    Demo 1's door turns 5 deg per frame: 10-19 object tracks stay visible over frames
    43-46, and with the chain's motion gated at 20 tracks the door stopped at 38 deg
    (55.6 deg max error; ``HandoverSettings.min_motion_tracks``)."""
    from strep.world import load_truth

    case = tmp_path / "microwave"
    _run("world", "microwave_opening", "--demo", str(demo), "--flow", "tracked", "-o", str(case))
    out = _run("track", str(case / "source"), "-o", str(tmp_path / "again.npz"), "--force")
    assert "handed over" in out
    _run("acquire", str(case / "source"), "-o", str(tmp_path / "skill"))
    poses = np.load(tmp_path / "skill" / "trajectory.npz")["poses"]
    truth = load_truth(case).trajectory_array()
    rel = poses @ np.linalg.inv(poses[0]) @ truth[0]  # the motion, without grounding offset
    dp = np.linalg.norm(rel[:, :3, 3] - truth[:, :3, 3], axis=1)
    c = (np.einsum("nij,nij->n", rel[:, :3, :3], truth[:, :3, :3]) - 1) / 2
    dr = np.degrees(np.arccos(np.clip(c, -1, 1)))
    assert np.median(dp) < 0.005 and np.median(dr) < 2.0
    assert np.max(dr) < 5.0  # the end of the opening is there too
