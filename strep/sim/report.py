"""``physics.md``: the bench's tables under physics beside the kinematic ones, and every
trial where the two disagree with the physical reason (``strep bench --physics``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from strep.bench.report import METHOD_NAMES, SHORT
from strep.bench.runner import TASKS


def _physical(t: dict[str, Any]) -> bool:
    return bool(t.get("physics") and t["physics"].get("success"))


def _row(trials: Sequence[dict[str, Any]], method: str, tasks: Sequence[str]) -> str:
    cells, kin_all, phys_all, n_all = [], 0, 0, 0
    for task in tasks:
        sel = [t for t in trials if t["method"] == method and t["task"] == task]
        kin = sum(bool(t["success"]) for t in sel)
        phys = sum(_physical(t) for t in sel)
        cells.append(f"{phys}/{len(sel)} ({kin})" if sel else "-")
        kin_all, phys_all, n_all = kin_all + kin, phys_all + phys, n_all + len(sel)
    return (
        f"| {METHOD_NAMES.get(method, method)} | "
        + " | ".join(cells)
        + f" | **{phys_all}/{n_all}** ({kin_all}) |"
    )


def physics_tables(trials: Sequence[dict[str, Any]]) -> str:
    """Markdown: Table I / II / III under physics, the kinematic count in brackets."""
    tasks = [t for t in TASKS if any(tr["task"] == t for tr in trials)]
    head = "| method | " + " | ".join(SHORT[t] for t in tasks) + " | overall |\n"
    head += "| --- " * (len(tasks) + 2) + "|\n"
    out = []
    for proto, title in (
        ("I", "Table I under physics: baseline comparison"),
        ("II", "Table II under physics: cross-scene transfer"),
        ("III", "Protocol III under physics: instruction reuse"),
    ):
        sel = [t for t in trials if t["protocol"] == proto and not t.get("ablation")]
        if not sel:
            continue
        methods = [m for m in METHOD_NAMES if any(t["method"] == m for t in sel)]
        rows = "\n".join(_row(sel, m, tasks) for m in methods)
        out.append(
            f"### {title}\n\nphysical successes / trials (kinematic successes)\n\n{head}{rows}\n"
        )
    return "\n".join(out)


def disagreements(trials: Sequence[dict[str, Any]]) -> str:
    """Markdown list of every trial whose physical outcome differs from the kinematic one."""
    lines = []
    for t in trials:
        phys = _physical(t)
        if phys == bool(t["success"]):
            continue
        name = (
            f"{t['protocol']} {t['task']} d{t['demo']} v{t['variant']}"
            + (f" {t['reuse']}" if t.get("reuse") else "")
            + f" {t['method']}"
        )
        verdict = "kinematic ok, physical FAIL" if t["success"] else "kinematic FAIL, physical ok"
        why = (t.get("physics") or {}).get("disagreement") or (
            (t.get("physics") or {}).get("reasons") or ["no simulated execution"]
        )
        lines.append(f"- **{name}**: {verdict}: " + "; ".join(why))
    return "\n".join(lines) if lines else "(none)"


def write_physics_report(out_dir: Path, trials: Sequence[dict[str, Any]], command: str) -> Path:
    """Write ``out_dir/physics.md`` and return its path."""
    cpu = [float((t.get("physics") or {}).get("cpu_s", 0.0)) for t in trials]
    text = (
        "# Benchmark under physics\n\n"
        f"Made by `{command}`. Every executed plan of every method streamed to the simulated "
        "Panda (strep.sim, docs/sim.md); cells are physical successes / trials with the "
        "kinematic successes in brackets. Simulation CPU time: "
        f"{sum(cpu):.0f} s over {len(trials)} trials.\n\n"
        + physics_tables(trials)
        + "\n## Disagreements\n\n"
        + disagreements(trials)
        + "\n"
    )
    path = Path(out_dir) / "physics.md"
    path.write_text(text, encoding="utf-8")
    return path
