"""Which jobs a bench run makes: per-kind VLM levels, --vlm-only, --method, --demos."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from strep.bench.runner import bench_jobs
from strep.cli import app
from strep.errors import StrepInputError


def test_vlm_only_runs_just_the_levels_with_the_chosen_methods_and_demos(tmp_path: Path) -> None:
    jobs = bench_jobs(
        tmp_path,
        protocols=("I",),
        tasks=("bar_tapping", "apple_placement"),
        vlm_levels=("severe-windows", "severe-policy"),
        vlm_only=True,
        methods=("strep", "novaflow"),
        demos=2,
    )
    assert len(jobs) == 2 * 2 * 2
    assert {j.vlm_level for j in jobs} == {"severe-windows", "severe-policy"}
    assert all(j.methods == ("strep", "novaflow") for j in jobs)
    assert {j.demo for j in jobs} == {0, 1}
    assert len({j.name for j in jobs}) == len(jobs)
    full = bench_jobs(tmp_path, protocols=("I",), tasks=("bar_tapping",), vlm_levels=("mild",))
    assert [j.vlm_level for j in full] == ["exact"] * 5 + ["mild"] * 5
    assert all(len(j.methods) == 3 for j in full)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--vlm-only"], "--vlm-only needs"),
        (["--vlm-level", "severe-colours"], "unknown VLM error level"),
        (["--method", "robot"], "unknown method"),
    ],
)
def test_bad_bench_flags_are_input_errors(tmp_path: Path, args: list[str], needle: str) -> None:
    res = CliRunner().invoke(app, ["bench", "-o", str(tmp_path / "o"), *args])
    assert isinstance(res.exception, StrepInputError), res.output  # exit 2 via strep.cli.main
    assert needle in str(res.exception)
    assert not (tmp_path / "o").exists()
