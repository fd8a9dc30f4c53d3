"""The report's tables from trial records: failure kinds, twins, ablations, VLM levels."""

from __future__ import annotations

from pathlib import Path

from strep.bench.report import breakdown_markdown, collisions_markdown, write_report
from strep.bench.runner import CaseJob


def _trial(method: str, ok: bool, failure: str | None = None, **kw: object) -> dict:
    base = {
        "protocol": "I",
        "task": "apple_placement",
        "demo": 0,
        "variant": 0,
        "reuse": None,
        "method": method,
        "success": ok,
        "reasons": [] if ok else [f"{failure}: why"],
        "metrics": {
            "scene_robot_samples": 0.0,
            "scene_object_samples": 0.0,
            "scene_max_penetration_m": 0.0,
        },
        "failure": failure,
        "info": {"twin": "plain"},
        "ablation": None,
        "vlm_level": "exact",
    }
    base.update(kw)
    return base


def test_breakdown_separates_retreat_from_task_failures() -> None:
    rows = [
        _trial("strep", True),
        _trial("novaflow", False, "retreat"),
        _trial("novaflow", False, "task", info={"twin": "flipped"}),
    ]
    md = breakdown_markdown(rows, ["novaflow", "strep"])
    nova = next(line for line in md.splitlines() if line.startswith("| NovaFlow"))
    cells = [c.strip() for c in nova.strip("|").split("|")]
    assert cells[1] == "0/2" and cells[2] == "1" and cells[5] == "1"  # task, retreat
    assert cells[-1] == "1 / 1"
    assert "| strep (ours) | 1/1 |" in md
    assert "| 0 | 0 | 0 |" in collisions_markdown(rows, ["strep"])


def test_report_prints_ablations_and_vlm_levels_apart(tmp_path: Path) -> None:
    rows = [
        _trial("strep", True),
        _trial("strep", False, "planning", ablation="twin-plain"),
        _trial("strep", False, "task", vlm_level="severe"),
    ]
    text = write_report(tmp_path, rows, command="strep bench").read_text()
    table1 = text.split("## Table I")[1].split("##")[0]
    assert "**1/1**" in table1  # neither the ablation nor the VLM level is in Table I
    assert "| twin-plain | strep (ours) |" in text
    assert "## Imperfect VLM: level `severe`" in text


def test_job_names_are_unique_per_ablation_and_level() -> None:
    job = CaseJob("I", "bar_tapping", 1, 0, None, ("strep",), True, "w")
    names = {
        job.name,
        CaseJob(**{**job.__dict__, "ablation": "twin-plain"}).name,
        CaseJob(**{**job.__dict__, "vlm_level": "mild"}).name,
    }
    assert len(names) == 3
