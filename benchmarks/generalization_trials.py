"""Generalization trials one at a time, kept, with partial output and a re-judging pass.

``strep bench --generalization`` writes ``generalization.json`` only when every trial has
finished and removes each trial's case. This runs the same trials
(``strep.bench.generalization.run_generalization_job``, so a record is the one the CLI
writes) one after the other in this process, appends each record to
``OUT/trials.jsonl`` as it finishes (a stopped run keeps what it did) and keeps each
trial's case and strep's output under ``OUT/work/`` (about 12 MB a trial)::

    python benchmarks/generalization_trials.py run -o OUT [--trial-index I ...]
    python benchmarks/generalization_trials.py report -o OUT      # generalization.md/.json
    python benchmarks/generalization_trials.py rejudge -o OUT     # kept trials, both ways

``rejudge`` checks every kept plan twice: as the bench does, with the plan's
``object_achieved`` taken for the *world's* object frame (``truth.object_frame``: the
centroid of the noise-free visible surface), and with the body carried rigidly by the
hand from its true rest pose, ``T'(t) = A(t) A(0)^-1 O`` (A the plan's achieved object
frame, O the world's), so that the check's ``T' O^-1 B = H(t) H_grasp^-1 B`` with H the
hand pose and B the body's rest pose: what a rigid grasp does whatever frame strep chose
on the body. The two differ by the offset between strep's object frame and the world's
(printed), which moves nothing physically. Frames: world = Panda base, metres.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402


def run(out: Path, indices: list[int] | None) -> None:
    """Run the protocol's trials (or ``indices``), appending to ``out/trials.jsonl``."""
    from strep.bench.generalization import generalization_jobs, run_generalization_job

    out.mkdir(parents=True, exist_ok=True)
    for job in generalization_jobs(out / "work", indices=indices or None):
        start = time.perf_counter()
        rec = run_generalization_job(job, keep=True)[0]
        rec["wall_s"] = time.perf_counter() - start
        with (out / "trials.jsonl").open("a", encoding="utf-8") as f:
            f.write(json.dumps(rec, default=str) + "\n")
        print(job.index, job.task, rec["success"], rec["reasons"][:2], f"{rec['wall_s']:.0f} s")


def load(out: Path) -> list[dict[str, Any]]:
    """The records of ``out/trials.jsonl`` by trial index (a re-run trial: its last)."""
    rows: dict[int, dict[str, Any]] = {}
    for line in (out / "trials.jsonl").read_text(encoding="utf-8").splitlines():
        if line.strip():
            rec = json.loads(line)
            rows[int(rec["index"])] = rec
    return [rows[i] for i in sorted(rows)]


def report(out: Path) -> None:
    """``generalization.md`` / ``.json`` (strep's own tables) of the records so far."""
    from strep.bench.generalization import write_generalization

    trials = load(out)
    path = write_generalization(
        out, trials, command=f"python benchmarks/generalization_trials.py run -o {out}"
    )
    ok = sum(bool(t["success"]) for t in trials)
    print(f"{ok}/{len(trials)} trials succeeded; report: {path}")
    for t in trials:
        if not t["success"]:
            print(f"#{t['index']} {t['task']} ({t['tracker']}, {t['depth_model']}): {t['reasons']}")


def _offset(A0: np.ndarray, O: np.ndarray) -> tuple[float, float]:
    """Distance [m] and angle [deg] between two poses."""
    D = np.linalg.inv(O) @ A0
    cos = (np.trace(D[:3, :3]) - 1.0) / 2.0
    return float(np.linalg.norm(D[:3, 3])), float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


def rejudge_trial(root: Path) -> dict[str, Any] | None:
    """One kept trial judged both ways (module docstring); None without a plan."""
    from strep.bench.checks import check_task, execution_from_npz
    from strep.world import load_truth

    npz = root / "out_strep" / "trajectory.npz"
    if not npz.is_file():
        return None
    truth = load_truth(root)
    ex = execution_from_npz(np.load(npz))
    O = truth.object_frame("deploy")
    A = ex.T_world_obj
    carried = replace(ex, T_world_obj=A @ np.linalg.inv(A[0]) @ O)
    bench, rigid = check_task(truth, ex), check_task(truth, carried)
    dist, ang = _offset(A[0], O)
    return {
        "trial": root.name,
        "frame_offset_mm": round(dist * 1e3, 1),
        "frame_offset_deg": round(ang, 2),
        "bench": bench.success,
        "bench_reasons": bench.reasons,
        "rigid_grasp": rigid.success,
        "rigid_grasp_reasons": rigid.reasons,
    }


def rejudge(out: Path) -> None:
    """Every kept trial under ``out/work`` judged both ways, one line each."""
    for root in sorted((out / "work").glob("G*")):
        row = rejudge_trial(root)
        if row is None:
            print(root.name, "no plan")
            continue
        print(json.dumps(row))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("run", "report", "rejudge"))
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--trial-index", type=int, action="append", default=None)
    args = ap.parse_args()
    if args.action == "run":
        run(args.out, args.trial_index)
    elif args.action == "report":
        report(args.out)
    else:
        rejudge(args.out)


if __name__ == "__main__":
    main()
