"""The Ray executor on a real local Ray cluster started (and stopped) by the tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from strep.batch.executors import RayExecutor, SequentialExecutor, run_jobs
from strep.batch.probe import ProbeJob, numpy_job

ray = pytest.importorskip("ray")


@pytest.fixture
def cluster(ray_cluster: None) -> None:
    """The session's local Ray cluster (``conftest.ray_cluster``)."""


def probes(out: Path, n: int = 6) -> list[ProbeJob]:
    return [ProbeJob(name=f"p{i}", seed=7 + i, out_dir=out / f"p{i}") for i in range(n)]


def test_ray_matches_sequential_bit_for_bit(cluster: None, tmp_path: Path) -> None:
    seq = run_jobs(probes(tmp_path / "seq"), numpy_job, executor=SequentialExecutor())
    got = run_jobs(probes(tmp_path / "ray"), numpy_job, executor=RayExecutor())
    assert [r.status for r in got] == ["ok"] * 6
    assert [r.index for r in got] == list(range(6))
    for a, b in zip(seq, got, strict=True):
        assert a.value["digest"] == b.value["digest"]
        assert a.value["fixed_point"].tobytes() == b.value["fixed_point"].tobytes()
        assert (tmp_path / "seq" / a.label / "probe.npz").read_bytes() == (
            tmp_path / "ray" / b.label / "probe.npz"
        ).read_bytes()
        assert a.worker != b.worker
    assert ray.is_initialized()  # the executor leaves a cluster it did not start running


def test_ray_retries_a_killed_job_and_bounds_a_dying_one(cluster: None, tmp_path: Path) -> None:
    flag = tmp_path / "flag"
    jobs = [
        *probes(tmp_path / "out", n=3),
        ProbeJob(name="killed", seed=3, crash_flag=flag),
        ProbeJob(name="dies", seed=4, crash_always=True),
        ProbeJob(name="raises", seed=5, fail=True),
    ]
    results = run_jobs(jobs, numpy_job, executor=RayExecutor(), retries=1)
    assert [r.status for r in results] == ["ok", "ok", "ok", "ok", "crashed", "error"]
    assert flag.exists()
    assert results[3].attempts == 2
    assert results[3].value["digest"] == numpy_job(ProbeJob(name="x", seed=3))["digest"]
    assert results[4].attempts == 2
    assert "WorkerCrashedError" in (results[4].reason or "")
    assert results[5].attempts == 1


def test_ray_batch_matches_sequential_and_a_rerun_does_no_work(
    cluster: None, workspace: Path
) -> None:
    from strep.batch.probe import probe_pair_job
    from strep.batch.runner import run_batch

    m = workspace / "batch.yaml"
    seq = run_batch(m, workspace / "seq", executor=SequentialExecutor(), job_fn=probe_pair_job)
    got = run_batch(m, workspace / "ray", executor=RayExecutor(), job_fn=probe_pair_job)
    assert got.ran == 6 and got.exit_code == 0
    for job in got.jobs:
        assert (workspace / "seq" / job.name / "probe.npz").read_bytes() == (
            job.out_dir / "probe.npz"
        ).read_bytes()
    calls: list[str] = []
    again = run_batch(
        m,
        workspace / "ray",
        executor=RayExecutor(),
        job_fn=probe_pair_job,
        progress=lambda r: calls.append(r.label),
    )
    assert again.ran == 0 and calls == []
    assert [r.value for r in again.results] == [r.value for r in seq.results]
