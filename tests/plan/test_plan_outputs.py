"""Output files: formats, determinism, and the atomic, never-destroy-good publishing."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_motion import synthetic_motion

from strep.errors import StrepInputError
from strep.optimize.robot import load_panda
from strep.plan.assemble import assemble_plan
from strep.plan.outputs import (
    check_out_dir,
    joint_trajectory_message,
    plan_section,
    publish_dir,
    read_plan_status,
    write_json,
    write_trajectory_files,
)
from strep.plan.plots import plot_joints, plot_object_path, plot_tracking
from strep.plan.tracking import phase_tracking

PANDA = load_panda()


@pytest.fixture(scope="module")
def case():
    motion, reference, T0 = synthetic_motion()
    return reference, assemble_plan(PANDA, motion, reference, T0)


def test_trajectory_files_have_the_spec_contents_and_are_reproducible(case, tmp_path) -> None:
    _, plan = case
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    ha = write_trajectory_files(a, plan, PANDA.joint_names)
    hb = write_trajectory_files(b, plan, PANDA.joint_names)
    assert ha == hb  # byte for byte
    z = np.load(a / "trajectory.npz")
    M = plan.t.shape[0]
    shapes = {k: z[k].shape for k in z.files}
    assert shapes["t"] == (M,) and shapes["q"] == (M, 7) and shapes["gripper"] == (M,)
    for k in ("tcp", "object_reference", "object_achieved"):
        assert shapes[k] == (M, 4, 4)
    assert shapes["phase"] == (M,) and z["phase"].dtype.kind == "i"
    assert shapes["grasp"] == (4, 4)
    assert shapes["grasp_index"] == () and int(z["grasp_index"]) == plan.grasp_index
    assert int(z["release_index"]) == plan.release_index
    lines = (a / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t,q1,q2,q3,q4,q5,q6,q7,gripper"
    table = np.loadtxt(a / "trajectory.csv", delimiter=",", skiprows=1)
    assert table.shape == (M, 9) and np.allclose(table[:, 1:8], plan.q, atol=1e-8)
    msg = json.loads((a / "joint_trajectory.json").read_text())
    assert msg["joint_names"] == [f"panda_joint{i}" for i in range(1, 8)]
    last = msg["points"][-1]
    assert last["time_from_start"]["sec"] + last["time_from_start"]["nanosec"] * 1e-9 == (
        pytest.approx(plan.duration, abs=1e-9)
    )
    assert len(last["velocities"]) == 7 and len(last["accelerations"]) == 7


def test_joint_trajectory_times_are_exact_nanoseconds(case) -> None:
    _, plan = case
    msg = joint_trajectory_message(plan, PANDA.joint_names)
    ns = [
        p["time_from_start"]["sec"] * 10**9 + p["time_from_start"]["nanosec"] for p in msg["points"]
    ]
    assert np.all(np.diff(ns) == 10**7)  # 100 Hz


def test_plan_section_and_tracking_are_json(case, tmp_path) -> None:
    reference, plan = case
    rec = {
        "status": "ok",
        "plan": plan_section(plan),
        "tracking": phase_tracking(
            plan.object_achieved, plan.object_reference, plan.phase, reference.phases
        ),
        "nan": float("nan"),
    }
    write_json(tmp_path / "plan.json", rec)
    back = json.loads((tmp_path / "plan.json").read_text())
    assert back["nan"] is None
    assert back["plan"]["limits"]["within_limits"] is True
    assert back["plan"]["events"][0]["name"] == "start"
    assert back["tracking"][1]["position_error_m"]["max"] < 1e-3


def test_plots_are_written(case, tmp_path) -> None:
    reference, plan = case
    for name, fn in (
        ("o.png", lambda p: plot_object_path(p, plan, None, "t")),
        ("j.png", lambda p: plot_joints(p, plan, PANDA)),
        ("t.png", lambda p: plot_tracking(p, plan, reference.phases)),
    ):
        fn(tmp_path / name)
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _fill(status: str, marker: str):
    def fill(tmp: Path) -> None:
        (tmp / "plan.json").write_text(json.dumps({"status": status, "marker": marker}))

    return fill


def test_publish_replaces_good_with_good_and_keeps_good_when_infeasible(tmp_path) -> None:
    out = tmp_path / "out"
    assert publish_dir(out, _fill("ok", "1"), good=True) == out.absolute()
    assert publish_dir(out, _fill("ok", "2"), good=True) == out.absolute()
    assert json.loads((out / "plan.json").read_text())["marker"] == "2"
    where = publish_dir(out, _fill("infeasible", "3"), good=False)
    assert where.name == "out.infeasible"
    assert json.loads((out / "plan.json").read_text())["marker"] == "2"
    assert read_plan_status(where) == "infeasible"
    publish_dir(out, _fill("ok", "2b"), good=True)  # a later good plan clears the note
    assert not where.exists()
    publish_dir(out, _fill("infeasible", "3b"), good=False)
    # an infeasible result may replace an infeasible one, and --force replaces a good one
    empty = tmp_path / "fresh"
    assert publish_dir(empty, _fill("infeasible", "4"), good=False) == empty.absolute()
    assert publish_dir(out, _fill("infeasible", "5"), good=False, force=True) == out.absolute()
    assert read_plan_status(out) == "infeasible"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no leftovers


def test_a_failing_writer_leaves_the_old_output_and_no_temporary(tmp_path) -> None:
    out = tmp_path / "out"
    publish_dir(out, _fill("ok", "1"), good=True)

    def broken(tmp: Path) -> None:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        publish_dir(out, broken, good=True)
    assert json.loads((out / "plan.json").read_text())["marker"] == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_out_dir_that_is_not_a_plan_is_protected(tmp_path) -> None:
    other = tmp_path / "thesis"
    other.mkdir()
    (other / "chapter1.tex").write_text("precious")
    with pytest.raises(StrepInputError, match="--force"):
        check_out_dir(other, force=False)
    check_out_dir(other, force=True)
    check_out_dir(tmp_path / "new", force=False)


def _generic_joint_text(plan) -> str:
    from strep.plan.outputs import dumps_indented, to_jsonable

    return dumps_indented(to_jsonable(joint_trajectory_message(plan, PANDA.joint_names)))


def test_joint_trajectory_text_is_the_messages_json(case) -> None:
    from strep.plan.outputs import joint_trajectory_text

    _, plan = case
    assert joint_trajectory_text(plan, PANDA.joint_names) == _generic_joint_text(plan)


@pytest.mark.parametrize("seed", range(4))
def test_joint_trajectory_text_matches_on_odd_values(seed: int) -> None:
    """Negative zeros, tiny and huge magnitudes, odd times; a non-finite value (null)."""
    from types import SimpleNamespace

    from strep.plan.outputs import joint_trajectory_text

    rng = np.random.default_rng(seed)
    odd = SimpleNamespace()  # the fields the message reads
    n = 5 + seed
    odd.t = np.cumsum(rng.uniform(0.0, 3.7, n))
    scale = 10.0 ** rng.integers(-300, 300, (n, 7))
    odd.q = rng.normal(0.0, 1.0, (n, 7)) * scale
    odd.q[0, :3] = [-0.0, 0.0, 5e-324]
    odd.qd = rng.normal(0.0, 1.0, (n, 7))
    odd.qdd = rng.normal(0.0, 1e5, (n, 7))
    assert joint_trajectory_text(odd, PANDA.joint_names) == _generic_joint_text(odd)
    odd.qd[1, 2] = np.nan if seed % 2 else np.inf
    assert joint_trajectory_text(odd, PANDA.joint_names) == _generic_joint_text(odd)
    assert "null" in joint_trajectory_text(odd, PANDA.joint_names)
