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
    assert "| twin-plain | strep, only the plain twin of the shared grasp (*variant*) |" in text
    assert "## Imperfect VLM: level `severe`" in text


def test_job_names_are_unique_per_ablation_and_level() -> None:
    job = CaseJob("I", "bar_tapping", 1, 0, None, ("strep",), True, "w")
    names = {
        job.name,
        CaseJob(**{**job.__dict__, "ablation": "twin-plain"}).name,
        CaseJob(**{**job.__dict__, "vlm_level": "mild"}).name,
    }
    assert len(names) == 3


def test_ties_are_stated_and_ablation_rows_are_labelled_variants(tmp_path: Path) -> None:
    rows = [
        _trial("strep", True),
        _trial("novaflow", True),
        _trial("dream2flow", False, "task"),
        _trial("strep", True, task="bar_tapping"),
        _trial("novaflow", False, "task", task="bar_tapping"),
        _trial("dream2flow", False, "task", task="bar_tapping"),
        _trial("dream2flow", True, ablation="d2f-per-particle"),
        _trial(
            "strep",
            True,
            ablation="phases-merged",
            info={"twin": "plain", "skill_changes": []},
        ),
    ]
    from strep.bench.report import ablations_markdown, table_markdown

    t1 = table_markdown(
        [r for r in rows if not r["ablation"]], ["novaflow", "dream2flow", "strep"], None
    )
    vs_nova = next(line for line in t1.splitlines() if "strep vs NovaFlow-style" in line)
    cells = [c.strip() for c in vs_nova.strip("|").split("|")]
    assert cells[1] == "tie" and cells[3] == "+1" and cells[-1] == "*+1*"  # apple, bar, overall
    vs_d2f = next(line for line in t1.splitlines() if "strep vs Dream2Flow-style" in line)
    assert "*+2*" in vs_d2f
    abl = ablations_markdown(rows, ["novaflow", "dream2flow", "strep"])
    d2f = next(line for line in abl.splitlines() if line.startswith("| d2f-per-particle"))
    assert "Dream2Flow-style, per-particle residuals" in d2f and "(*variant*)" in d2f
    assert d2f.rstrip().endswith("| +1 |")  # 1 success against the baseline's 0 on apple
    merged = next(line for line in abl.splitlines() if line.startswith("| phases-merged"))
    assert "1/1 =" in merged and merged.rstrip().endswith("| ±0 |")
    text = write_report(tmp_path, rows, command="strep bench").read_text()
    assert "## Ablations, protocol I" in text


def test_vlm_tables_count_injected_rejected_and_planned(tmp_path: Path) -> None:
    from strep.bench.report import degradation_markdown, vlm_markdown

    vlm_ok = {
        "level": "severe",
        "injected": ["grasp proposal 0: pointing down -> inward"],
        "checks": ["phase boundary 'a' -> 'b' at frame 20: ...; moved to frame 14, where ..."],
    }
    vlm_rej = {
        "level": "severe",
        "injected": ["DeployReply: 1 cue pixel(s) missed", "phase windows [[0, 5]] -> [[0, 10]]"],
        "rejected": {"kind": "rejected", "error": "ReplyInvalid: point outside box"},
    }
    rows = [
        _trial("strep", True),
        _trial("strep", True, vlm_level="severe", vlm=vlm_ok),
        _trial("strep", False, "rejected", vlm_level="severe", demo=1, vlm=vlm_rej),
        _trial("novaflow", False, "rejected", vlm_level="severe", demo=1, vlm=vlm_rej),
    ]
    md = vlm_markdown(rows)
    line = next(x for x in md.splitlines() if x.startswith("| severe | I |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    # cases, phase windows, cue missed, policy swapped, pointing swapped, rejected, refused,
    # planned, boundary moved (by acquire's check against the motion)
    assert cells[2:11] == ["2", "1", "1", "0", "1", "1", "0", "1", "1"]
    deg = degradation_markdown(rows, ["novaflow", "strep"], "I")
    assert "| exact | strep (ours) |" in deg and "| severe | strep (ours) |" in deg
    assert deg.index("| exact |") < deg.index("| severe |")
    text = write_report(tmp_path, rows, command="strep bench").read_text()
    assert "the degradation curve" in text


def test_bench_report_from_earlier_results_merges_them(tmp_path: Path) -> None:
    """`strep bench --from-results` re-renders the report from a finished run's
    results.json and a stopped run's trials.partial.jsonl; a bad file exits 2."""
    import json

    from typer.testing import CliRunner

    from strep.cli import app

    a = tmp_path / "a.json"
    a.write_text(json.dumps([_trial("strep", True), _trial("novaflow", False, "task")]))
    b = tmp_path / "b.jsonl"
    b.write_text(
        json.dumps(_trial("novaflow", True))
        + "\n"  # the same trial again: the later wins
        + json.dumps(_trial("strep", True, ablation="phases-merged"))
        + "\n"
    )
    out = tmp_path / "out"
    args = ["bench", "-o", str(out), "--from-results", str(a), "--from-results", str(b)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    saved = json.loads((out / "results.json").read_text())
    assert len(saved) == 3
    text = (out / "report.md").read_text()
    assert "| *strep vs NovaFlow-style* | tie |" in text
    bad = tmp_path / "bad.json"
    bad.write_text('{"not": "a list"}')
    import subprocess
    import sys

    before = (out / "report.md").read_text()
    argv = [sys.executable, "-c", "from strep.cli import main; main()", "bench"]
    run = subprocess.run(
        [*argv, "-o", str(out), "--from-results", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2 and "bad.json" in run.stderr and "Traceback" not in run.stderr
    assert (out / "report.md").read_text() == before  # the good report is kept
