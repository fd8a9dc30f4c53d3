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


def _successes(trials: Sequence[dict[str, Any]], method: str) -> tuple[list[int], list[int]]:
    ok, n = [], []
    for task in TASKS:
        rows = [t for t in trials if t["task"] == task and t["method"] == method]
        ok.append(sum(bool(t["success"]) for t in rows))
        n.append(len(rows))
    return ok, n


def versus_row(trials: Sequence[dict[str, Any]], method: str, ref: str = "strep") -> str | None:
    """``| strep vs X | tie | +2 | ... |``: strep's successes minus ``method``'s per task
    and overall; equal counts say *tie*, so a tie is never read as a win."""
    a_ok, a_n = _successes(trials, ref)
    b_ok, b_n = _successes(trials, method)
    if not sum(a_n) or not sum(b_n):
        return None

    def cell(a: int, b: int, na: int, nb: int) -> str:
        if not na or not nb:
            return "–"
        d = a - b
        return "tie" if d == 0 else f"{d:+d}"

    cells = [cell(*x) for x in zip(a_ok, b_ok, a_n, b_n, strict=True)]
    total = cell(sum(a_ok), sum(b_ok), sum(a_n), sum(b_n))
    label = f"{METHOD_NAMES[ref].split(' (')[0]} vs {METHOD_NAMES[method].split(' (')[0]}"
    return f"| *{label}* | " + " | ".join(cells) + f" | *{total}* |"


def table_markdown(
    trials: Sequence[dict[str, Any]],
    methods: Sequence[str],
    paper: dict[str, list[int]] | None,
    *,
    versus: bool = True,
) -> str:
    head = "| method | " + " | ".join(SHORT[t] for t in TASKS) + " | overall |"
    sep = "|" + " --- |" * (len(TASKS) + 2)
    lines = [head, sep]
    for m in methods:
        cells, ok, n = _cells(trials, m)
        if n:
            lines.append(f"| {METHOD_NAMES[m]} | " + " | ".join(cells) + f" | **{ok}/{n}** |")
    if versus and "strep" in methods:
        for m in methods:
            if m != "strep" and (row := versus_row(trials, m)) is not None:
                lines.append(row)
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


FAILURE_KINDS = (
    "task",
    "collision",
    "robot",
    "retreat",
    "approach",
    "planning",
    "rejected",
    "refused",
    "error",
)


def _ablation_order(trials: Sequence[dict[str, Any]]) -> list[str]:
    """The ablations present, in the order of :data:`strep.bench.runner.ABLATIONS`."""
    from strep.bench.runner import ABLATIONS

    present = {t.get("ablation") for t in trials} - {None, ""}
    return [n for n in ABLATIONS if n in present] + sorted(str(n) for n in present - set(ABLATIONS))


def _groups(
    trials: Sequence[dict[str, Any]], methods: Sequence[str], arms: bool
) -> list[tuple[str, list[dict[str, Any]]]]:
    """(row label, trials) per method, or per (ablation, method) arm with ``arms``."""
    names = ["", *_ablation_order(trials)] if arms else [None]
    out = []
    for name in names:
        for m in methods:
            rows = [
                t
                for t in trials
                if t["method"] == m and (name is None or (t.get("ablation") or "") == name)
            ]
            if rows:
                out.append((arm_label(m, name or None), rows))
    return out


def breakdown_markdown(
    trials: Sequence[dict[str, Any]], methods: Sequence[str], *, arms: bool = False
) -> str:
    """Per method (per ablation arm with ``arms``): successes and the failures by kind (a
    retreat failure is not a task failure) and the 180-deg twin each method used."""
    head = "| method | success | " + " | ".join(FAILURE_KINDS) + " | twin plain / flipped |"
    lines = [head, "|" + " --- |" * (len(FAILURE_KINDS) + 3)]
    for label, rows in _groups(trials, methods, arms):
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
            f"| {label} | {ok}/{len(rows)} | "
            + " | ".join(str(k) for k in kinds)
            + f" | {twins[0]} / {twins[1]} |"
        )
    return "\n".join(lines)


def collisions_markdown(
    trials: Sequence[dict[str, Any]], methods: Sequence[str], *, arms: bool = False
) -> str:
    """Per method (per arm with ``arms``): executed plans with a link or the held object
    deeper than the tolerance in a static body, those whose only failure that was (the
    task check passed: failure kind ``collision``), and the deepest penetration."""
    lines = [
        "| method | executed plans | link in a static body | held object in a static body "
        "| task passed, failed on collision | deepest (mm) |",
        "|" + " --- |" * 6,
    ]
    for label, group in _groups(trials, methods, arms):
        rows = [t for t in group if "scene_robot_samples" in t["metrics"]]
        if not rows:
            continue
        failed = sum(1 for t in rows if t.get("failure") == "collision")
        robot = sum(1 for t in rows if t["metrics"]["scene_robot_samples"] > 0)
        obj = sum(1 for t in rows if t["metrics"]["scene_object_samples"] > 0)
        deep = max(t["metrics"]["scene_max_penetration_m"] for t in rows) * 1000
        lines.append(f"| {label} | {len(rows)} | {robot} | {obj} | {failed} | {deep:.0f} |")
    return "\n".join(lines)


def arm_label(method: str, ablation: str | None) -> str:
    """A row's name: the method, or the method with one thing changed, marked as a variant
    (an ablation row is never the method itself)."""
    from strep.bench.runner import ABLATIONS

    if not ablation:
        return METHOD_NAMES[method]
    what = ABLATIONS[ablation].what if ablation in ABLATIONS else ablation
    return f"{METHOD_NAMES[method].split(' (')[0]}, {what} (*variant*)"


def _unchanged(rows: Sequence[dict[str, Any]]) -> bool:
    """Every trial of a skill ablation left the skill as it was (``skill_changes`` empty)."""
    flags = [(t.get("info") or {}).get("skill_changes") for t in rows]
    return bool(flags) and all(f is not None and not f for f in flags)


def ablations_markdown(
    trials: Sequence[dict[str, Any]], methods: Sequence[str], protocol: str = "I"
) -> str:
    """One row per (ablation, method) of ``protocol``: successes per task and overall, and
    the change against the same method's own row on the same cases (``±0``: none). A
    cell marked *=*: the ablation leaves that task's skill as it is (it still ran)."""
    rows_p = [t for t in trials if t["protocol"] == protocol]
    names = ["", *_ablation_order(rows_p)]
    head = "| ablation | row | " + " | ".join(SHORT[t] for t in TASKS) + " | overall | vs own row |"
    lines = [head, "|" + " --- |" * (len(TASKS) + 4)]
    own = [t for t in rows_p if not t.get("ablation")]

    def case_key(t: dict[str, Any]) -> tuple:
        return (t["task"], t["demo"], t["variant"], t.get("reuse"), t.get("vlm_level", "exact"))

    for name in names:
        rows = [t for t in rows_p if (t.get("ablation") or "") == name]
        for m in methods:
            mine = [t for t in rows if t["method"] == m]
            if not mine:
                continue
            cells = []
            for task in TASKS:
                cell_rows = [t for t in mine if t["task"] == task]
                ok = sum(bool(t["success"]) for t in cell_rows)
                cell = f"{ok}/{len(cell_rows)}" if cell_rows else "–"
                if name and cell_rows and _unchanged(cell_rows):
                    cell += " ="
                cells.append(cell)
            ok_all = sum(bool(t["success"]) for t in mine)
            # the method's own row on the same cases
            keys = {case_key(t) for t in mine}
            ref = [t for t in own if t["method"] == m and case_key(t) in keys]
            if not name:
                delta = ""
            elif len(ref) != len(mine):
                delta = "–"
            else:
                d = ok_all - sum(bool(t["success"]) for t in ref)
                delta = "±0" if d == 0 else f"{d:+d}"
            lines.append(
                f"| {name or '(own row)'} | {arm_label(m, name or None)} | "
                + " | ".join(cells)
                + f" | {ok_all}/{len(mine)} | {delta} |"
            )
    return "\n".join(lines)


VLM_ORDER = ("exact", "mild", "moderate", "severe")


def _levels(trials: Sequence[dict[str, Any]]) -> list[str]:
    present = {t.get("vlm_level", "exact") for t in trials}
    return [lv for lv in VLM_ORDER if lv in present] + sorted(present - set(VLM_ORDER))


def degradation_markdown(
    trials: Sequence[dict[str, Any]], methods: Sequence[str], protocol: str
) -> str:
    """Level x method: successes per task and overall for ``protocol`` (own rows only)."""
    rows_p = [t for t in trials if t["protocol"] == protocol and not t.get("ablation")]
    head = "| VLM level | method | " + " | ".join(SHORT[t] for t in TASKS) + " | overall |"
    lines = [head, "|" + " --- |" * (len(TASKS) + 3)]
    for level in _levels(rows_p):
        at = [t for t in rows_p if t.get("vlm_level", "exact") == level]
        for m in methods:
            cells, ok, n = _cells(at, m)
            if n:
                lines.append(
                    f"| {level} | {METHOD_NAMES[m]} | " + " | ".join(cells) + f" | **{ok}/{n}** |"
                )
        if "strep" in methods:
            for m in methods:
                if m != "strep" and (row := versus_row(at, m)) is not None:
                    lines.append(row.replace("| *", f"| {level} | *", 1))
    return "\n".join(lines)


#: kinds of injected VLM errors, by how ``strep.world.vlm_errors.perturb`` words them
INJECTED_KINDS = (
    ("phase windows", "phase windows"),
    ("cue pixel(s) missed", "cue missed"),
    ("orientation", "policy swapped"),
    ("pointing", "pointing swapped"),
)


def vlm_markdown(trials: Sequence[dict[str, Any]]) -> str:
    """Per level and protocol, per case (not per method): how many cases carried each kind
    of injected error, how many the pipeline rejected (reply validation) or refused
    (another input check) before planning, and how many reached the planners."""
    head = (
        "| VLM level | protocol | cases | "
        + " | ".join(label for _, label in INJECTED_KINDS)
        + " | rejected (validation) | refused (input checks) | planned | boundary moved |"
    )
    lines = [head, "|" + " --- |" * (len(INJECTED_KINDS) + 7)]
    for level in _levels(trials):
        if level == "exact":
            continue
        for proto in ("I", "II"):
            cases: dict[tuple, dict[str, Any]] = {}
            for t in trials:
                if t.get("vlm_level") == level and t["protocol"] == proto:
                    key = (t["task"], t["demo"], t["variant"])
                    cases.setdefault(key, t)
            if not cases:
                continue
            counts = []
            for needle, _label in INJECTED_KINDS:
                counts.append(
                    sum(
                        any(needle in e for e in ((t.get("vlm") or {}).get("injected") or []))
                        for t in cases.values()
                    )
                )
            rej = sum(
                ((t.get("vlm") or {}).get("rejected") or {}).get("kind") == "rejected"
                for t in cases.values()
            )
            ref = sum(
                ((t.get("vlm") or {}).get("rejected") or {}).get("kind") == "refused"
                for t in cases.values()
            )
            planned = sum(not (t.get("vlm") or {}).get("rejected") for t in cases.values())
            moved = sum(
                any("moved to frame" in w for w in ((t.get("vlm") or {}).get("checks") or []))
                for t in cases.values()
            )
            lines.append(
                f"| {level} | {proto} | {len(cases)} | "
                + " | ".join(str(c) for c in counts)
                + f" | {rej} | {ref} | {planned} | {moved} |"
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
            if t.get("vlm_level", "exact") != "exact":
                proto += f" [vlm {t['vlm_level']}]"
            lines.append(
                f"| {proto} | {t['task']} | {t['demo']} | {t['variant']} | "
                f"{t['reuse'] or ''} | {t['method']} | {t.get('failure') or ''} | {reasons} |"
            )
    return "\n".join(lines)


def trial_key(t: dict[str, Any]) -> tuple:
    """What identifies a trial: its case, method, ablation and VLM level."""
    return (
        t["protocol"],
        t["task"],
        t["demo"],
        t["variant"],
        t.get("reuse"),
        t["method"],
        t.get("ablation"),
        t.get("vlm_level", "exact"),
    )


def load_trials(paths: Sequence[Path]) -> list[dict[str, Any]]:
    """Trials of earlier runs, merged: ``results.json`` (a list) or ``*.jsonl`` (one trial
    a line, a stopped run's ``trials.partial.jsonl``); a trial seen twice keeps its last
    record. A file that is not a trial list is a :class:`~strep.errors.StrepInputError`."""
    from strep.errors import StrepInputError

    merged: dict[tuple, dict[str, Any]] = {}
    for path in paths:
        try:
            text = Path(path).read_text(encoding="utf-8")
            if str(path).endswith(".jsonl"):
                rows = [json.loads(line) for line in text.splitlines() if line.strip()]
            else:
                rows = json.loads(text)
            if not isinstance(rows, list):
                raise ValueError("not a list of trials")
            for t in rows:
                merged[trial_key(t)] = t
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise StrepInputError(f"{path}: not a bench trial list ({exc})") from None
    return list(merged.values())


def _table_i_section(out_dir: Path, exact: Sequence[dict[str, Any]], three: list[str]) -> list[str]:
    """Table I (protocol I, the methods' own rows) with its chart, breakdown and collisions."""
    t1 = [t for t in exact if t["protocol"] == "I" and not t.get("ablation")]
    if not t1:
        return []
    bar_chart(out_dir / "table1.png", t1, three, "Protocol I: baseline comparison")
    return [
        "",
        "## Table I — baseline comparison (same demos, same grasp, reset scene)",
        "",
        table_markdown(t1, three, PAPER_TABLE_I),
        "",
        "![Table I](table1.png)",
        "",
        "Failures by kind (a *retreat* failure: the task motion was found, no retreat "
        "clears it) and the 180-deg twin each method chose:",
        "",
        breakdown_markdown(t1, three),
        "",
        "Scene collisions of the executed plans:",
        "",
        collisions_markdown(t1, three),
    ]


def _ablation_sections(exact: Sequence[dict[str, Any]], three: list[str]) -> list[str]:
    """One section per protocol (I, II) that ran ablations: their rows beside the own."""
    parts: list[str] = []
    for proto, methods_ in (("I", three), ("II", ["strep"])):
        abl = [t for t in exact if t["protocol"] == proto and t.get("ablation")]
        if not abl:
            continue
        rows = [t for t in exact if t["protocol"] == proto]
        parts += [
            "",
            f"## Ablations, protocol {proto} (one thing changed; rows marked *variant* are "
            "not the method)",
            "",
            ablations_markdown(rows, methods_, proto),
            "",
            "A cell marked *=*: the ablation leaves that task's skill as it is (it ran "
            "anyway). *vs own row*: the ablation's successes minus the method's own on the "
            "same cases (±0: no change).",
            "",
            breakdown_markdown(rows, methods_, arms=True),
            "",
            collisions_markdown(rows, methods_, arms=True),
        ]
    return parts


def _table_ii_section(out_dir: Path, exact: Sequence[dict[str, Any]]) -> list[str]:
    """Table II (protocol II, strep's own rows) with its chart, breakdown and collisions."""
    t2 = [t for t in exact if t["protocol"] == "II" and not t.get("ablation")]
    if not t2:
        return []
    bar_chart(out_dir / "table2.png", t2, ["strep"], "Protocol II: cross-scene transfer")
    return [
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


def _vlm_sections(trials: Sequence[dict[str, Any]], three: list[str]) -> list[str]:
    """The imperfect-VLM degradation curve and one section per level (none if every
    trial ran with the exact VLM)."""
    levels = [lv for lv in _levels(trials) if lv != "exact"]
    parts: list[str] = []
    if levels:
        parts += [
            "",
            "## Imperfect VLM: the degradation curve",
            "",
            "Table I at each VLM error level (`exact` = the oracle):",
            "",
            degradation_markdown(trials, three, "I"),
            "",
            "Table II at each level:",
            "",
            degradation_markdown(trials, ["strep"], "II"),
            "",
            "What the error model injected (cases carrying each kind of error) and what "
            "the pipeline caught before planning: *rejected* by the reply validation, "
            "*refused* by another input check of acquire/adapt; *boundary moved*: cases "
            "whose phase boundary acquire moved to a rest of the recovered motion "
            "(strep.vlm.consistency, a warning in the skill). Recorded replies cannot be "
            "re-asked (the retry loop needs a live VLM).",
            "",
            vlm_markdown(trials),
        ]
    for level in levels:
        at = [t for t in trials if t.get("vlm_level") == level]
        parts += ["", f"## Imperfect VLM: level `{level}`", ""]
        for proto, methods_ in (("I", three), ("II", ["strep"])):
            rows = [t for t in at if t["protocol"] == proto]
            if rows:
                parts += [f"Protocol {proto}:", "", table_markdown(rows, methods_, None), ""]
                parts += [breakdown_markdown(rows, methods_), ""]
                parts += [collisions_markdown(rows, methods_), ""]
    return parts


def _reuse_section(exact: Sequence[dict[str, Any]]) -> list[str]:
    """Protocol III's instruction-conditioned reuse cases, one table row each."""
    t3 = [t for t in exact if t["protocol"] == "III"]
    if not t3:
        return []
    parts = ["", "## Instruction-conditioned reuse", "", "| case | result | notes |"]
    parts.append("| --- | --- | --- |")
    for t in t3:
        pic = f"reuse/{t['task']}_{t['reuse']}/"
        result = "pass" if t["success"] else "fail"
        notes = "; ".join(t["reasons"]).replace("|", "/")[:300]
        parts.append(f"| {t['task']} / {t['reuse']} ([plots]({pic})) | {result} | {notes} |")
    return parts


def write_report(out_dir: Path, trials: Sequence[dict[str, Any]], *, command: str) -> Path:
    """Write ``results.json``, ``report.md`` and the bar charts; returns the report path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "results.json").write_text(json.dumps(list(trials), indent=1) + "\n")
    three = ["novaflow", "dream2flow", "strep"]
    parts = [
        "# strep bench",
        "",
        f"Command: `{command}`",
        "",
        "Synthetic-world results of this project. The rows marked *paper, real robot* are "
        "the V2-STRep paper's published real-robot results, shown for reference only. Rows "
        "*strep vs X* give strep's successes minus X's: *tie* where they are equal.",
    ]
    exact = [t for t in trials if t.get("vlm_level", "exact") == "exact"]
    parts += _table_i_section(out_dir, exact, three)
    parts += _ablation_sections(exact, three)
    parts += _table_ii_section(out_dir, exact)
    parts += _vlm_sections(trials, three)
    parts += _reuse_section(exact)
    parts += ["", "## Failures", "", failures_markdown(trials), ""]
    report = out_dir / "report.md"
    report.write_text("\n".join(parts) + "\n", encoding="utf-8")
    return report
