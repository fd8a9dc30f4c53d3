"""Per-trial comparison of two ``strep bench`` outputs: successes and the metrics that moved.

    .venv/bin/python benchmarks/compare_bench_runs.py BEFORE_OUT AFTER_OUT

Matches the trials of the two ``results.json`` by (protocol, task, demo, variant, reuse,
method) and prints one line per trial whose numeric metrics differ (before, after,
rounded), then the success counts, the trials whose success flipped and how many trials
have every metric the same.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any


def _key(trial: dict[str, Any]) -> tuple[Any, ...]:
    return tuple(
        str(trial.get(k)) for k in ("protocol", "task", "demo", "variant", "reuse", "method")
    )


def _load(out: str) -> list[dict[str, Any]]:
    trials: list[dict[str, Any]] = json.loads((Path(out) / "results.json").read_text())
    return trials


def main() -> None:
    before, after = _load(sys.argv[1]), {_key(t): t for t in _load(sys.argv[2])}
    same, flips = 0, []
    for t in before:
        u = after.get(_key(t))
        if u is None:
            print("missing after:", " ".join(_key(t)))
            continue
        if t["success"] != u["success"]:
            flips.append((" ".join(_key(t)[:4]), t["success"], u["success"]))
        moved = {
            k: (round(v, 5), None if u["metrics"].get(k) is None else round(u["metrics"][k], 5))
            for k, v in t["metrics"].items()
            if isinstance(v, float) and u["metrics"].get(k) != v
        }
        if moved:
            print(" ".join(_key(t)[:4]), "success" if t["success"] else "fail", moved)
        else:
            same += 1
    n_after = sum(bool(t["success"]) for t in after.values())
    print(f"success {sum(bool(t['success']) for t in before)} -> {n_after}; flipped: {flips}")
    print(f"trials with every metric the same: {same} of {len(before)}")


if __name__ == "__main__":
    main()
