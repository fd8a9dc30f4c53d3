"""``run_batch`` and ``strep batch``: atomic outputs, reruns that do no work, summary, exits."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from strep.batch.executors import PoolExecutor, SequentialExecutor
from strep.batch.outputs import MARKER
from strep.batch.probe import probe_pair_job
from strep.batch.runner import run_batch
from strep.cli import app


def snapshot(out: Path) -> dict[str, tuple[int, int]]:
    """(inode, mtime_ns) of every job directory and file: any rewrite changes it."""
    snap = {}
    for p in sorted(out.rglob("*")):
        if "summary" not in p.name and p.name != ".strep-batch.lock":
            st = p.stat()
            snap[str(p.relative_to(out))] = (st.st_ino, st.st_mtime_ns)
    return snap


def test_pool_batch_matches_sequential_and_a_rerun_does_no_work(workspace: Path) -> None:
    m = workspace / "batch.yaml"
    seq = run_batch(m, workspace / "seq", executor=SequentialExecutor(), job_fn=probe_pair_job)
    calls: list[str] = []
    pool = run_batch(
        m,
        workspace / "pool",
        executor=PoolExecutor(2),
        job_fn=probe_pair_job,
        progress=lambda r: calls.append(r.label),
    )
    assert seq.exit_code == pool.exit_code == 0
    assert pool.ran == 6 and len(calls) == 6
    for job in pool.jobs:
        a = (workspace / "seq" / job.name / "probe.npz").read_bytes()
        b = (workspace / "pool" / job.name / "probe.npz").read_bytes()
        assert a == b
        marker = json.loads((job.out_dir / MARKER).read_text())
        assert marker["key"] == job.key and marker["status"] == "ok"
    assert [r.value["digest"] for r in seq.results] == [r.value["digest"] for r in pool.results]

    before = snapshot(workspace / "pool")
    calls.clear()
    again = run_batch(
        m,
        workspace / "pool",
        executor=PoolExecutor(2),
        job_fn=probe_pair_job,
        progress=lambda r: calls.append(r.label),
    )
    assert again.ran == 0 and calls == []
    assert all(r.cached and r.attempts == 0 for r in again.results)
    assert snapshot(workspace / "pool") == before
    assert [r.value for r in again.results] == [r.value for r in pool.results]

    # one edited scene file: exactly the jobs of that scene run again
    (workspace / "scenes" / "desk" / "rgb.png").write_bytes(b"new pixels")
    third = run_batch(m, workspace / "pool", executor=PoolExecutor(2), job_fn=probe_pair_job)
    assert sorted(r.label for r in third.results if not r.cached) == [
        "insert__desk",
        "place__desk",
        "pour__desk",
    ]


def test_a_batch_job_killed_midway_is_retried_and_leaves_no_debris(workspace: Path) -> None:
    flag = workspace / "crash.flag"
    m = workspace / "crash.yaml"
    m.write_text(
        f"skills: [skills/*]\nscenes: [scenes/*]\nsettings: {{probe_crash_flag: '{flag}'}}\n",
        encoding="utf-8",
    )
    out = workspace / "out"
    report = run_batch(m, out, executor=PoolExecutor(2), job_fn=probe_pair_job, retries=2)
    assert flag.exists()
    assert [r.status for r in report.results] == ["ok"] * 6
    assert sorted(r.attempts for r in report.results)[-1] == 2
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".") is False) == sorted(
        [j.name for j in report.jobs] + ["summary.csv", "summary.md"]
    )
    assert not any(".tmp-" in p.name for p in out.iterdir())  # the half output is gone
    for job in report.jobs:
        assert sorted(p.name for p in job.out_dir.iterdir()) == [MARKER, "probe.json", "probe.npz"]


def test_a_stale_temporary_dir_and_an_old_output_are_replaced(workspace: Path) -> None:
    out = workspace / "out"
    stale = out / ".pour__desk.tmp-999-deadbeef"
    stale.mkdir(parents=True)
    (stale / "partial.bin").write_bytes(b"x")
    old = out / "pour__desk"
    old.mkdir()
    (old / MARKER).write_text(json.dumps({"key": "other", "status": "ok"}))
    (old / "leftover.txt").write_text("old")
    report = run_batch(
        workspace / "batch.yaml", out, executor=SequentialExecutor(), job_fn=probe_pair_job
    )
    assert report.ran == 6
    assert not stale.exists()
    assert not (old / "leftover.txt").exists()
    assert json.loads((old / MARKER).read_text())["key"] != "other"


def test_summary_and_infeasible_exit_code(workspace: Path) -> None:
    m = workspace / "m.yaml"
    m.write_text(
        "skills: [skills/pour, skills/place]\nscenes: [scenes/*]\n"
        "settings: {probe_infeasible_scenes: [desk]}\n",
        encoding="utf-8",
    )
    report = run_batch(m, workspace / "out", executor=SequentialExecutor(), job_fn=probe_pair_job)
    assert report.exit_code == 1
    assert [r.status for r in report.results] == ["infeasible", "ok", "infeasible", "ok"]
    csv = report.summary_csv.read_text().splitlines()
    assert csv[0] == (
        "job,skill,scene,status,feasible,grasp,cost,position_error,orientation_error,"
        "seconds,attempts,cached,reason"
    )
    assert csv[1].startswith("pour__desk,pour,desk,infeasible,False,")
    assert csv[1].endswith(",1,False,probe: scene marked infeasible")
    md = report.summary_md.read_text().splitlines()
    assert md[0].startswith("| job | skill | scene | status | feasible |")
    assert md[2].startswith("| pour__desk | pour | desk | infeasible | no |")
    assert len(md) == 2 + 4
    # an infeasible plan is done: a rerun serves it from its marker
    assert (
        run_batch(m, workspace / "out", executor=SequentialExecutor(), job_fn=probe_pair_job).ran
        == 0
    )


def test_cli_runs_the_probe_and_maps_exit_codes(workspace: Path) -> None:
    runner = CliRunner()
    out = workspace / "out"
    args = ["batch", str(workspace / "batch.yaml"), "-o", str(out), "--probe"]
    first = runner.invoke(app, [*args, "--sequential"])
    assert first.exit_code == 0, first.output
    assert "6 jobs (6 ok); ran 6" in first.stdout
    second = runner.invoke(app, [*args, "--workers", "2"])
    assert second.exit_code == 0
    assert "ran 0" in second.stdout
    bad = runner.invoke(app, [*args, "--sequential", "--workers", "2"])
    assert bad.exit_code != 0


@pytest.mark.parametrize(
    ("manifest", "code", "message"),
    [
        (
            "skills: [skills/*]\nscenes: [scenes/*]\nsettings: {probe_infeasible_scenes: [desk]}\n",
            1,
            "job(s) not ok",
        ),
        ("skills: [skills/*]\nscene: [scenes/*]\n", 2, "scene: Extra inputs are not permitted"),
        ("skills: [skills/missing]\nscenes: [scenes/*]\n", 2, "no such skill directory"),
    ],
)
def test_cli_subprocess_exit_codes(workspace: Path, manifest: str, code: int, message: str) -> None:
    m = workspace / "m.yaml"
    m.write_text(manifest, encoding="utf-8")
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "from strep.cli import main; main()",
            "batch",
            str(m),
            "-o",
            str(workspace / "out"),
            "--probe",
            "-j",
            "2",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == code, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
