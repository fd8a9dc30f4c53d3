"""``strep sim PLAN CASE``: a real run writes the outcome, the record and the plots; bad
input exits 2 naming the file (real subprocess, through the console entry point)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from strep.cli import app
from strep.plan.outputs import write_npz
from strep.sim.truth_plan import truth_plan
from strep.world import load_truth


def _strep(*args: str) -> subprocess.CompletedProcess[str]:
    code = "import sys; from strep.cli import main; sys.argv = ['strep', *sys.argv[1:]]; main()"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)


def test_sim_writes_outcome_record_and_plots(
    world_case_cached: Callable[..., Path], tmp_path: Path
) -> None:
    case = world_case_cached("bottle_placement")
    plan = tmp_path / "plan"
    plan.mkdir()
    write_npz(plan / "trajectory.npz", truth_plan(load_truth(case)))
    result = CliRunner().invoke(app, ["sim", str(plan), str(case)])
    assert result.exit_code == 0, result.output
    assert "physical:  success" in result.output
    summary = json.loads((plan / "sim" / "sim.json").read_text())
    assert summary["physical"]["success"] and summary["kinematic"]["success"]
    assert summary["physical"]["metrics"]["tcp_error_max_m"] <= 0.005
    rec = np.load(plan / "sim" / "sim.npz")
    assert rec["q"].shape[1] == 7 and rec["body"].shape[1:] == (4, 4)
    for name in ("sim_tcp.png", "sim_object.png", "sim_force.png"):
        assert (plan / "sim" / "plots" / name).stat().st_size > 1000
    _viewer_shows_scene_and_simulation(plan, case / "deploy", rec)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _viewer_shows_scene_and_simulation(plan: Path, scene: Path, rec: Any) -> None:
    """``strep view --sim``: the deployment cloud, and the simulated robot and object where
    the simulation put them."""
    pytest.importorskip("viser")
    from strep.plan.viewer import build_viewer, scene_cloud

    points, colours = scene_cloud(scene)
    assert points.shape[0] > 10000 and colours.shape == points.shape
    assert np.median(points[:, 2]) > -0.05  # the table and what stands on it
    viewer = build_viewer(plan, host="127.0.0.1", port=_free_port(), scene=scene, sim=True)
    try:
        assert len(viewer._sim_handles) == len(viewer._handles) >= 9
        k = int(rec["plan_samples"]) // 2
        viewer.show(k)
        T_obj = rec["body"][k] @ viewer._sim_T_body_obj
        assert np.allclose(viewer._sim_object.position, T_obj[:3, 3])
        hand = [
            h for gid, h in viewer._sim_handles if "hand" in viewer._geoms.geometryObjects[gid].name
        ]
        assert np.linalg.norm(np.asarray(hand[0].position) - rec["tcp"][k][:3, 3]) < 0.2
    finally:
        viewer.stop()


def test_missing_plan_exits_2(world_case_cached: Callable[..., Path], tmp_path: Path) -> None:
    out = _strep("sim", str(tmp_path / "nope"), str(world_case_cached("bottle_placement")))
    assert out.returncode == 2, out.stderr
    assert "nope" in out.stderr and "Traceback" not in out.stderr


def test_broken_npz_exits_2(world_case_cached: Callable[..., Path], tmp_path: Path) -> None:
    case = str(world_case_cached("bottle_placement"))
    bad = tmp_path / "trajectory.npz"
    bad.write_text("not a zip")
    out = _strep("sim", str(bad), case)
    assert out.returncode == 2 and "trajectory.npz" in out.stderr, out.stderr
    np.savez(bad, t=np.arange(3.0), grasp_index=0, release_index=1)
    out = _strep("sim", str(bad), case)
    assert out.returncode == 2 and "'q'" in out.stderr, out.stderr


def test_case_without_truth_exits_2(tmp_path: Path) -> None:
    plan = tmp_path / "trajectory.npz"
    np.savez(plan, t=np.arange(3.0), q=np.zeros((3, 7)), grasp_index=0, release_index=1)
    out = _strep("sim", str(plan), str(tmp_path))
    assert out.returncode == 2 and "truth" in out.stderr, out.stderr
