"""End to end with the real compiler: a synthetic-world skill in two scenes and a broken one.

One generated case (``strep.world``), one acquired skill, then ``strep batch`` on the
process pool and on a local Ray cluster against the sequential reference, byte for byte
(timings off), with a job whose scene is broken (bad input) beside them.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from strep.batch.compile_job import run_compile_job
from strep.batch.executors import PoolExecutor, SequentialExecutor, run_jobs
from strep.batch.outputs import MARKER
from strep.batch.runner import plan_batch, run_batch

pytest.importorskip("strep.stages.compile")
pytest.importorskip("strep.stages.acquire")
world = pytest.importorskip("strep.world")


def without_stamps(out: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """plan.json and deployment.yaml of an output, minus the binding's creation time."""
    from ruamel.yaml import YAML

    plan = json.loads((out / "plan.json").read_text(encoding="utf-8"))
    binding = YAML(typ="safe").load((out / "deployment.yaml").read_text(encoding="utf-8"))
    assert isinstance(plan["scene"].pop("deployment_sha256"), str)
    assert isinstance(binding["provenance"].pop("created"), str)
    return plan, binding


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from strep.stages.acquire import acquire

    root = tmp_path_factory.mktemp("batch_e2e")
    case = root / "case"
    world.generate_case("bottle_placement", case, variant=0, demo=0, seed=0)
    acquire(case / "source", root / "skills" / "bottle_placement")
    for name in ("plate_a", "plate_b", "broken"):
        shutil.copytree(case / "deploy", root / "scenes" / name)
    (root / "scenes" / "broken" / "camera.yaml").write_text("width: [oops\n", encoding="utf-8")
    (root / "batch.yaml").write_text(
        "skills: [skills/*]\nscenes: [scenes/*]\nsettings: {plots: false, record_timings: false}\n",
        encoding="utf-8",
    )
    return root


def test_pool_compiles_match_sequential_and_a_bad_scene_loses_nothing(inputs: Path) -> None:
    manifest = inputs / "batch.yaml"
    (ref_job,) = [j for j in plan_batch(manifest, inputs / "seq") if j.scene_name == "plate_a"]
    (ref,) = run_jobs([ref_job], run_compile_job, executor=SequentialExecutor())
    assert ref.status == "ok", ref.reason

    out = inputs / "pool"
    report = run_batch(manifest, out, executor=PoolExecutor(2))
    assert [(r.label, r.status) for r in report.results] == [
        ("bottle_placement__broken", "invalid"),
        ("bottle_placement__plate_a", "ok"),
        ("bottle_placement__plate_b", "ok"),
    ]
    assert report.exit_code == 2
    assert "camera" in (report.results[0].reason or "")
    assert not (out / "bottle_placement__broken").exists()

    got = out / "bottle_placement__plate_a"
    assert sorted(p.name for p in got.iterdir()) == sorted(
        [
            MARKER,
            "deployment.yaml",
            "joint_trajectory.json",
            "plan.json",
            "trajectory.csv",
            "trajectory.npz",
        ]
    )
    for name in ("trajectory.npz", "trajectory.csv", "joint_trajectory.json"):
        assert (got / name).read_bytes() == (ref_job.out_dir / name).read_bytes(), name
    # plan.json and the binding agree except for adapt's wall-clock stamp (provenance.created)
    # and the binding's hash, which covers that stamp
    assert without_stamps(got) == without_stamps(ref_job.out_dir)
    assert report.results[1].value == ref.value
    v = report.results[1].value
    assert v["feasible"] is True and isinstance(v["grasp"], int) and v["cost"] > 0
    assert 0 <= v["position_error"] < 0.05

    # the user's scenes are untouched: adapt ran on private copies
    for name in ("plate_a", "plate_b"):
        assert not (inputs / "scenes" / name / "deployment.yaml").exists()

    # a rerun compiles nothing (only the bad-input job, which never counts as done, reruns)
    again = run_batch(manifest, out, executor=PoolExecutor(2))
    assert [r.cached for r in again.results] == [False, True, True]
    summary = (out / "summary.csv").read_text().splitlines()
    assert len(summary) == 4
    assert summary[1].startswith("bottle_placement__broken,bottle_placement,broken,invalid,,")
    assert summary[2].startswith("bottle_placement__plate_a,bottle_placement,plate_a,ok,True,")


def test_ray_compiles_match_sequential_and_a_rerun_does_no_work(
    inputs: Path, ray_cluster: None
) -> None:
    from strep.batch.executors import RayExecutor

    manifest = inputs / "ray.yaml"
    manifest.write_text(
        "skills: [skills/*]\nscenes: [scenes/plate_a]\n"
        "settings: {plots: false, record_timings: false}\n",
        encoding="utf-8",
    )
    (ref_job,) = plan_batch(manifest, inputs / "seq_ray")
    (ref,) = run_jobs([ref_job], run_compile_job, executor=SequentialExecutor())
    report = run_batch(manifest, inputs / "ray", executor=RayExecutor())
    assert [r.status for r in report.results] == ["ok"] == [ref.status]
    got = report.jobs[0].out_dir
    assert got.name == "bottle_placement__plate_a"
    for name in ("trajectory.npz", "trajectory.csv", "joint_trajectory.json"):
        assert (got / name).read_bytes() == (ref_job.out_dir / name).read_bytes(), name
    assert without_stamps(got) == without_stamps(ref_job.out_dir)
    assert run_batch(manifest, inputs / "ray", executor=RayExecutor()).ran == 0
