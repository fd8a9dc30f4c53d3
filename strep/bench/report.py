"""Benchmark tables, bar charts and failure lists, with the paper's numbers beside ours.

The paper's figures are its real-robot results (Franka Panda, Wan 2.7 videos, GPT VLM);
ours come from the synthetic world of this project. They are printed side by side for
reference, never mixed.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from strep.bench.runner import TASKS

SHORT = {
    "apple_placement": "Apple",
    "bottle_placement": "Bottle",
    "bar_tapping": "Bar",
    "drawer_matching": "Drawer",
    "microwave_opening": "Micro",
    "table_wiping": "Table",
}
METHOD_NAMES = {
    "strep": "strep (ours)",
    "novaflow": "NovaFlow-style (re-impl.)",
    "dream2flow": "Dream2Flow-style (re-impl.)",
}
PAPER_NAMES = {"strep": "V2-STRep", "novaflow": "NovaFlow", "dream2flow": "Dream2Flow"}
#: The paper's Table I and II (real robot, 5 trials per cell).
PAPER_TABLE_I = {
    "novaflow": [3, 3, 0, 0, 5, 1],
    "dream2flow": [5, 2, 0, 1, 0, 0],
    "strep": [5, 5, 2, 4, 5, 4],
}
PAPER_TABLE_II = [5, 5, 5, 5, 5, 4]


def _cells(trials: Sequence[dict[str, Any]], method: str) -> tuple[list[str], int, int]:
    cells, ok_all, n_all = [], 0, 0
    for task in TASKS:
        rows = [t for t in trials if t["task"] == task and t["method"] == method]
        ok = sum(bool(t["success"]) for t in rows)
        cells.append(f"{ok}/{len(rows)}" if rows else "–")
        ok_all += ok
        n_all += len(rows)
    return cells, ok_all, n_all


def table_markdown(
    trials: Sequence[dict[str, Any]], methods: Sequence[str], paper: dict[str, list[int]] | None
) -> str:
    head = "| method | " + " | ".join(SHORT[t] for t in TASKS) + " | overall |"
    sep = "|" + " --- |" * (len(TASKS) + 2)
    lines = [head, sep]
    for m in methods:
        cells, ok, n = _cells(trials, m)
        if n:
            lines.append(f"| {METHOD_NAMES[m]} | " + " | ".join(cells) + f" | **{ok}/{n}** |")
    if paper is not None:
        for m in methods:
            if m in paper:
                vals = paper[m]
                lines.append(
                    f"| {PAPER_NAMES[m]} (paper, real robot) | "
                    + " | ".join(f"{v}/5" for v in vals)
                    + f" | {sum(vals)}/30 |"
                )
    return "\n".join(lines)


def bar_chart(
    path: Path, trials: Sequence[dict[str, Any]], methods: Sequence[str], title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(9.5, 3.2), dpi=110)
    x = np.arange(len(TASKS))
    width = 0.8 / max(len(methods), 1)
    for k, m in enumerate(methods):
        rates = []
        for task in TASKS:
            rows = [t for t in trials if t["task"] == task and t["method"] == m]
            rates.append(sum(bool(t["success"]) for t in rows) / len(rows) if rows else 0.0)
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, rates, width, label=METHOD_NAMES[m])
    ax.set_xticks(x, [SHORT[t] for t in TASKS])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


FAILURE_KINDS = ("task", "collision", "robot", "retreat", "approach", "planning", "error")


def breakdown_markdown(trials: Sequence[dict[str, Any]], methods: Sequence[str]) -> str:
    """Per method: successes and the failures by kind (a retreat failure is not a task
    failure), the scene-collision count and the 180-deg twin each method used."""
    head = "| method | success | " + " | ".join(FAILURE_KINDS) + " | twin plain / flipped |"
    lines = [head, "|" + " --- |" * (len(FAILURE_KINDS) + 3)]
    for m in methods:
        rows = [t for t in trials if t["method"] == m]
        if not rows:
            continue
        ok = sum(bool(t["success"]) for t in rows)
        kinds = [
            sum(1 for t in rows if not t["success"] and t.get("failure") == k)
            for k in FAILURE_KINDS
        ]
        twins = [
            sum(1 for t in rows if (t.get("info") or {}).get("twin") == w)
            for w in ("plain", "flipped")
        ]
        lines.append(
            f"| {METHOD_NAMES[m]} | {ok}/{len(rows)} | "
            + " | ".join(str(k) for k in kinds)
            + f" | {twins[0]} / {twins[1]} |"
        )
    return "\n".join(lines)


def collisions_markdown(trials: Sequence[dict[str, Any]], methods: Sequence[str]) -> str:
    """Per method: executed plans with a link or the held object in a static body."""
    lines = [
        "| method | executed plans | link in a static body | held object in a static body "
        "| deepest (mm) |",
        "|" + " --- |" * 5,
    ]
    for m in methods:
        rows = [t for t in trials if t["method"] == m and "scene_robot_samples" in t["metrics"]]
        if not rows:
            continue
        robot = sum(1 for t in rows if t["metrics"]["scene_robot_samples"] > 0)
        obj = sum(1 for t in rows if t["metrics"]["scene_object_samples"] > 0)
        deep = max(t["metrics"]["scene_max_penetration_m"] for t in rows) * 1000
        lines.append(f"| {METHOD_NAMES[m]} | {len(rows)} | {robot} | {obj} | {deep:.0f} |")
    return "\n".join(lines)


def ablations_markdown(trials: Sequence[dict[str, Any]], methods: Sequence[str]) -> str:
    """Protocol I per ablation (None = the protocol's own run), one row per method."""
    names = sorted({t.get("ablation") or "" for t in trials if t["protocol"] == "I"})
    head = "| run | method | " + " | ".join(SHORT[t] for t in TASKS) + " | overall |"
    lines = [head, "|" + " --- |" * (len(TASKS) + 3)]
    for name in names:
        rows = [t for t in trials if t["protocol"] == "I" and (t.get("ablation") or "") == name]
        for m in methods:
            cells, ok, n = _cells(rows, m)
            if n:
                label = name or "Protocol I"
                lines.append(
                    f"| {label} | {METHOD_NAMES[m]} | " + " | ".join(cells) + f" | {ok}/{n} |"
                )
    return "\n".join(lines)


def failures_markdown(trials: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| protocol | task | demo | variant | reuse | method | kind | reasons |",
        "|" + " --- |" * 8,
    ]
    for t in trials:
        if not t["success"]:
            reasons = "; ".join(t["reasons"]).replace("|", "/")[:400]
            proto = t["protocol"] + (f" ({t['ablation']})" if t.get("ablation") else "")
            lines.append(
                f"| {proto} | {t['task']} | {t['demo']} | {t['variant']} | "
                f"{t['reuse'] or ''} | {t['method']} | {t.get('failure') or ''} | {reasons} |"
            )
    return "\n".join(lines)


def write_report(out_dir: Path, trials: Sequence[dict[str, Any]], *, command: str) -> Path:
    """Write ``results.json``, ``report.md`` and the bar charts; returns the report path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(list(trials), indent=1) + "\n")
    parts = [
        "# strep bench",
        "",
        f"Command: `{command}`",
        "",
        "Synthetic-world results of this project. The rows marked *paper, real robot* are "
        "the V2-STRep paper's published real-robot results, shown for reference only.",
    ]
    exact = [t for t in trials if t.get("vlm_level", "exact") == "exact"]
    t1 = [t for t in exact if t["protocol"] == "I" and not t.get("ablation")]
    if t1:
        methods = ["novaflow", "dream2flow", "strep"]
        bar_chart(out_dir / "table1.png", t1, methods, "Protocol I: baseline comparison")
        parts += [
            "",
            "## Table I — baseline comparison (same demos, same grasp, reset scene)",
            "",
            table_markdown(t1, methods, PAPER_TABLE_I),
            "",
            "![Table I](table1.png)",
            "",
            "Failures by kind (a *retreat* failure: the task motion was found, no retreat "
            "clears it) and the 180-deg twin each method chose:",
            "",
            breakdown_markdown(t1, methods),
            "",
            "Scene collisions of the executed plans:",
            "",
            collisions_markdown(t1, methods),
        ]
    if any(t.get("ablation") for t in exact):
        parts += [
            "",
            "## Ablations (protocol I with one thing changed)",
            "",
            ablations_markdown(exact, ["novaflow", "dream2flow", "strep"]),
        ]
    t2 = [t for t in exact if t["protocol"] == "II"]
    if t2:
        bar_chart(out_dir / "table2.png", t2, ["strep"], "Protocol II: cross-scene transfer")
        parts += [
            "",
            "## Table II — cross-scene transfer (one demo, five deployment configurations)",
            "",
            table_markdown(t2, ["strep"], {"strep": PAPER_TABLE_II}),
            "",
            "![Table II](table2.png)",
            "",
            breakdown_markdown(t2, ["strep"]),
            "",
            collisions_markdown(t2, ["strep"]),
        ]
    levels = sorted({t.get("vlm_level", "exact") for t in trials} - {"exact"})
    for level in levels:
        at = [t for t in trials if t.get("vlm_level") == level]
        parts += ["", f"## Imperfect VLM: level `{level}`", ""]
        for proto, methods_ in (("I", ["novaflow", "dream2flow", "strep"]), ("II", ["strep"])):
            rows = [t for t in at if t["protocol"] == proto]
            if rows:
                parts += [f"Protocol {proto}:", "", table_markdown(rows, methods_, None), ""]
                parts += [breakdown_markdown(rows, methods_), ""]
    t3 = [t for t in exact if t["protocol"] == "III"]
    if t3:
        parts += ["", "## Instruction-conditioned reuse", "", "| case | result | notes |"]
        parts.append("| --- | --- | --- |")
        for t in t3:
            pic = f"reuse/{t['task']}_{t['reuse']}/"
            result = "pass" if t["success"] else "fail"
            notes = "; ".join(t["reasons"]).replace("|", "/")[:300]
            parts.append(f"| {t['task']} / {t['reuse']} ([plots]({pic})) | {result} | {notes} |")
    parts += ["", "## Failures", "", failures_markdown(trials), ""]
    report = out_dir / "report.md"
    report.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return report
