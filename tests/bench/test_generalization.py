"""The generalization protocol's sampling and report (the trials themselves are the
pipeline, tested end to end elsewhere; the measured run is in docs/benchmark.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from strep.bench.generalization import (
    N_TRIALS,
    axis_tables,
    generalization_jobs,
    write_generalization,
)
from strep.world import ALL_TASKS, NEW_TASKS


def test_jobs_are_fixed_by_the_seed_and_cover_every_task(tmp_path: Path) -> None:
    a = generalization_jobs(tmp_path, seed=5)
    b = generalization_jobs(tmp_path, seed=5)
    c = generalization_jobs(tmp_path, seed=6)
    assert a == b and a != c
    assert len(a) == N_TRIALS >= 40
    assert {j.task for j in a} == set(ALL_TASKS) and set(NEW_TASKS) <= {j.task for j in a}
    assert len({j.seed for j in a}) == len(a)  # every trial its own world seed
    assert all(j.camera == "random" and j.poses == "random" for j in a)
    assert all(1 <= j.variant <= 5 and 0 <= j.demo <= 4 for j in a)


def _trial(i: int, task: str, ok: bool, az: float) -> dict:
    return {
        "index": i,
        "task": task,
        "geometry": "point",
        "new_task": task in NEW_TASKS,
        "seed": i,
        "demo": 0,
        "variant": 1,
        "tracker": "dense",
        "depth_model": "default",
        "camera": {"deploy_mount": {"azimuth_deg": az, "elevation_deg": 40.0, "distance_m": 1.0}},
        "success": ok,
        "reasons": [] if ok else ["not resting on the stand"],
    }


def test_report_has_a_table_per_axis_and_every_failure(tmp_path: Path) -> None:
    trials = [
        _trial(0, "block_on_stand", True, -100.0),
        _trial(1, "block_on_stand", False, 10.0),
        _trial(2, "apple_placement", True, 100.0),
    ]
    text = axis_tables(trials)
    assert "**strep: 2/3 (67 %)**" in text
    assert "| block_on_stand (new) | 1/2 (50 %) |" in text
    assert "| apple_placement | 1/1 (100 %) |" in text
    assert "| -150..-90 | 1/1 (100 %) |" in text and "| -30..30 | 0/1 (0 %) |" in text
    assert "#1 block_on_stand" in text and "not resting on the stand" in text
    path = write_generalization(tmp_path, trials, command="strep bench --generalization")
    assert path.read_text().startswith("# Generalization protocol")
    assert (tmp_path / "generalization.json").is_file()


def test_cli_rejects_an_unknown_task_with_exit_2(tmp_path: Path) -> None:
    args = ["bench", "--generalization", "-t", "juggling", "-o", str(tmp_path / "g")]
    res = subprocess.run(
        [sys.executable, "-c", "from strep.cli import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and "unknown task 'juggling'" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "g").exists()


def test_a_trial_is_selected_by_its_index_with_its_own_axes(tmp_path: Path) -> None:
    full = generalization_jobs(tmp_path, seed=5)
    some = generalization_jobs(tmp_path, seed=5, indices=[4, 37])
    assert some == [full[4], full[37]]


def test_cli_rejects_a_trial_index_outside_the_protocol_with_exit_2(tmp_path: Path) -> None:
    args = ["bench", "--generalization", "--trial-index", "44", "-o", str(tmp_path / "g")]
    res = subprocess.run(
        [sys.executable, "-c", "from strep.cli import main; main()", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and "trials 0..43" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "g").exists()
