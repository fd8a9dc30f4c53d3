"""Probe jobs: small, real job functions that exercise the executors without the compiler.

They are what ``tests/batch`` and ``strep batch --probe`` run to check an executor (a
process pool, a Ray cluster) before trusting it with hours of compiles:

- :func:`numpy_job` does a deterministic numpy computation from its seed (an SVD and a
  fixed-point iteration; float64 bits depend only on the seed) and, when the job names
  an output directory, writes it there atomically;
- with ``crash_flag`` set, its first attempt creates the flag file, writes half of its
  output and then kills its own process with ``os._exit`` (a "job killed midway"); the
  retry finds the flag and completes;
- with ``crash_always`` set, every attempt kills its process (to check bounded retries);
- with ``fail`` set, it raises (a job error, never retried).

:func:`probe_pair_job` is the same computation shaped like a compile job: it takes a
:class:`~strep.batch.plan.PairJob`, hashes its skill and scene inputs into the seed and
writes into the job's output directory through the same atomic output discipline as
the real compile job.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from strep.batch.jobs import JobResult
    from strep.batch.plan import PairJob

#: Exit status of a probe job that kills its own process.
CRASH_EXIT = 57


@dataclass(frozen=True)
class ProbeJob:
    """One probe computation. ``size``: matrix size; ``out_dir``: where to write ``probe.npz``."""

    name: str
    seed: int
    size: int = 48
    out_dir: Path | None = None
    crash_flag: Path | None = None
    crash_always: bool = False
    fail: bool = False
    sleep: float = 0.0


def compute(seed: int, size: int) -> dict[str, np.ndarray]:
    """Deterministic arrays from ``seed``: singular values and a contraction's fixed point."""
    import numpy as np

    rng = np.random.default_rng(seed)
    a = rng.standard_normal((size, size))
    sv = np.linalg.svd(a, compute_uv=False)
    m = a / (1.5 * sv[0])  # spectral norm 2/3: x <- M x + b converges
    b = rng.standard_normal(size)
    x = np.zeros(size)
    for _ in range(200):
        x = np.tanh(m @ x + b)
    return {"singular_values": sv, "fixed_point": x}


def _write_npz_atomic(path: Path, arrays: dict[str, Any]) -> None:
    import numpy as np

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    os.replace(tmp, path)


def numpy_job(job: ProbeJob) -> dict[str, Any]:
    """Run one probe; return its arrays and their digest (see the module docstring)."""
    import hashlib

    if job.fail:
        raise RuntimeError(f"probe job {job.name} failed on purpose")
    if job.sleep > 0:
        time.sleep(job.sleep)
    arrays = compute(job.seed, job.size)
    crash = job.crash_always
    if job.crash_flag is not None and not job.crash_flag.exists():
        job.crash_flag.parent.mkdir(parents=True, exist_ok=True)
        job.crash_flag.touch()
        crash = True
    if crash:
        if job.out_dir is not None:  # half an output, as a real crash would leave
            job.out_dir.mkdir(parents=True, exist_ok=True)
            (job.out_dir / "partial.bin").write_bytes(arrays["fixed_point"].tobytes()[:64])
        os._exit(CRASH_EXIT)
    if job.out_dir is not None:
        _write_npz_atomic(job.out_dir / "probe.npz", arrays)
    digest = hashlib.sha256(b"".join(a.tobytes() for a in arrays.values())).hexdigest()
    return {"digest": digest, **arrays}


def probe_pair_job(job: PairJob) -> JobResult:
    """A stand-in compile: deterministic numpy work seeded by the job key, same output rules.

    Writes ``probe.npz`` and ``plan.json``-like ``probe.json`` into the job's output
    directory. ``settings`` keys it understands: ``probe_size`` (matrix size),
    ``probe_infeasible_scenes`` (scene names reported infeasible), ``probe_crash_flag``
    (kill the first attempt, see :class:`ProbeJob`), ``probe_sleep`` (seconds).
    """
    from strep.batch.outputs import run_in_output_dir

    return run_in_output_dir(job, _probe_pair_work)


def _probe_pair_work(job: PairJob, out_dir: Path) -> JobResult:
    import json

    from strep.batch.jobs import JobResult

    settings = job.settings
    seed = int(job.key[:12], 16)
    flag = settings.get("probe_crash_flag")
    probe = ProbeJob(
        name=job.name,
        seed=seed,
        size=int(settings.get("probe_size", 48)),
        out_dir=out_dir,
        crash_flag=Path(flag) if flag is not None else None,
        sleep=float(settings.get("probe_sleep", 0.0)),
    )
    out = numpy_job(probe)
    infeasible = job.scene_name in settings.get("probe_infeasible_scenes", [])
    value = {
        "feasible": not infeasible,
        "grasp": seed % 3,
        "cost": float(out["singular_values"][0]),
        "position_error": float(abs(out["fixed_point"]).max()) * 1e-3,
        "orientation_error": float(abs(out["fixed_point"]).min()) * 1e-3,
        "digest": out["digest"],
    }
    (out_dir / "probe.json").write_text(json.dumps(value, indent=2) + "\n", encoding="utf-8")
    if infeasible:
        return JobResult(status="infeasible", value=value, reason="probe: scene marked infeasible")
    return JobResult(status="ok", value=value)
