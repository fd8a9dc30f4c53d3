"""The local executors: the process pool agrees bit for bit with sequential, survives crashes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from strep.batch.executors import PoolExecutor, SequentialExecutor, make_executor, run_jobs
from strep.batch.jobs import JobResult
from strep.batch.probe import ProbeJob, numpy_job


def probes(out: Path, n: int = 6, **kw: object) -> list[ProbeJob]:
    return [ProbeJob(name=f"p{i}", seed=1000 + i, out_dir=out / f"p{i}", **kw) for i in range(n)]


def assert_same_bits(a: list[JobResult], b: list[JobResult], out_a: Path, out_b: Path) -> None:
    assert [r.status for r in a] == [r.status for r in b] == ["ok"] * len(a)
    for ra, rb in zip(a, b, strict=True):
        assert ra.label == rb.label
        assert ra.value["digest"] == rb.value["digest"]
        for k in ("singular_values", "fixed_point"):
            assert ra.value[k].tobytes() == rb.value[k].tobytes()
        fa = (out_a / ra.label / "probe.npz").read_bytes()
        fb = (out_b / rb.label / "probe.npz").read_bytes()
        assert fa == fb


def test_pool_matches_sequential_bit_for_bit(tmp_path: Path) -> None:
    seq = run_jobs(probes(tmp_path / "seq"), numpy_job, executor=SequentialExecutor())
    seen: list[str] = []
    pool = run_jobs(
        probes(tmp_path / "pool"),
        numpy_job,
        executor=PoolExecutor(2),
        progress=lambda r: seen.append(r.label),
    )
    assert_same_bits(seq, pool, tmp_path / "seq", tmp_path / "pool")
    assert [r.index for r in pool] == list(range(6))
    assert sorted(seen) == sorted(r.label for r in pool)
    assert len({r.worker for r in pool}) >= 1
    assert all(r.worker != seq[0].worker for r in pool)  # really other processes


def test_a_job_killed_midway_is_retried_and_the_others_survive(tmp_path: Path) -> None:
    flag = tmp_path / "flag"
    jobs = probes(tmp_path / "out")
    jobs[2] = ProbeJob(name="p2", seed=1002, out_dir=tmp_path / "out" / "p2", crash_flag=flag)
    results = run_jobs(jobs, numpy_job, executor=PoolExecutor(2), retries=2)
    assert flag.exists()  # the first attempt ran and killed its process
    assert [r.status for r in results] == ["ok"] * 6
    assert results[2].attempts == 2
    ref = numpy_job(ProbeJob(name="p2", seed=1002))
    assert results[2].value["digest"] == ref["digest"]
    with np.load(tmp_path / "out" / "p2" / "probe.npz") as z:
        assert z["fixed_point"].tobytes() == ref["fixed_point"].tobytes()


def test_a_job_that_always_dies_is_retried_a_bounded_number_of_times(tmp_path: Path) -> None:
    jobs = probes(tmp_path / "out", n=4)
    jobs[1] = ProbeJob(name="bad", seed=1, crash_always=True)
    results = run_jobs(jobs, numpy_job, executor=PoolExecutor(2), retries=1)
    assert [r.status for r in results] == ["ok", "crashed", "ok", "ok"]
    assert results[1].label == "bad"
    assert "worker process died" in (results[1].reason or "")
    # charged deaths = retries + 1; at most one more uncharged run beside another job
    assert 2 <= results[1].attempts <= 3


def test_an_exception_is_an_error_result_not_a_retry(tmp_path: Path) -> None:
    jobs = [ProbeJob(name="ok", seed=1), ProbeJob(name="boom", seed=2, fail=True)]
    for executor in (SequentialExecutor(), PoolExecutor(2)):
        results = run_jobs(jobs, numpy_job, executor=executor, retries=3)
        assert [r.status for r in results] == ["ok", "error"]
        assert results[1].attempts == 1
        assert results[1].reason == "RuntimeError: probe job boom failed on purpose"


def test_run_jobs_edge_cases() -> None:
    assert run_jobs([], numpy_job, executor="sequential") == []
    with pytest.raises(ValueError, match="retries"):
        run_jobs([ProbeJob(name="a", seed=1)], numpy_job, retries=-1)
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("threads")
    with pytest.raises(ValueError, match="at least 1"):
        PoolExecutor(0)


def test_a_value_that_cannot_come_back_is_an_error_of_that_job_only() -> None:
    # memoryview(b"..") runs fine in the worker, but its value does not pickle
    results = run_jobs([b"abc", b"de"], memoryview, executor=PoolExecutor(2))
    assert [r.status for r in results] == ["error", "error"]
    assert "pickle" in (results[0].reason or "").lower()
