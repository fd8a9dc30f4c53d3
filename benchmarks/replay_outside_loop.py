"""CPU per candidate outside the SQP loop, by part, over a replay of captured compiles.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/replay_outside_loop.py DIR [OUT.json]

Runs ``select_grasp`` on each capture in ``DIR`` (``benchmarks/replay_candidates.py
capture``; candidates in sequence, the settings as its ``replay`` sets them, the scene's
near-surface field built first as ``strep.stages.compile`` does) with the candidate's
parts timed by ``time.process_time``:
the whole candidate (``select._optimize_reachable``, the span of ``solve_cpu_s``), the SQP
loop (``sqp._sqp_iteration``), and outside it the initial guess (``sqp.initial_knots``),
the terms (``sqp._candidate_terms``), ``sqp._finish``, the variant search and the gripper
fit search. Prints the mean CPU ms per candidate over all candidates and over those with
100 knots (the bench's T = 100); ``OUT.json`` keeps the per-candidate rows. "outside" is
the candidate minus its loop (the grasp IK and the first evaluation included).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pickle
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # replay_candidates

PARTS = ("outside", "guess", "terms", "finish", "variant", "fit_search", "loop", "total")


def _timed(acc: dict[str, float], key: str, f: Callable[..., Any]) -> Callable[..., Any]:
    def w(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        try:
            return f(*a, **k)
        finally:
            acc[key] += time.process_time() - c0

    return w


def _instrument(acc: dict[str, float], rows: list[dict[str, float]]) -> None:
    """Wrap the parts (module attributes, looked up at call time) and the candidate."""
    import strep.optimize.select as select
    import strep.optimize.sqp as sqp

    for mod, name, key in (
        (sqp, "_sqp_iteration", "loop"),
        (sqp, "initial_knots", "guess"),
        (sqp, "_candidate_terms", "terms"),
        (sqp, "_finish", "finish"),
        (select, "search_variant", "variant"),
    ):
        setattr(mod, name, _timed(acc, key, getattr(mod, name)))
    select.GripperFitter.search = _timed(acc, "fit_search", select.GripperFitter.search)  # type: ignore[method-assign]
    inner = select._optimize_reachable

    def candidate(*a: Any, **k: Any) -> Any:
        acc.clear()
        c0 = time.process_time()
        res = inner(*a, **k)
        row = dict(acc, total=time.process_time() - c0, knots=float(res.q.shape[0]))
        row["outside"] = row["total"] - row.get("loop", 0.0)
        rows.append(row)
        return res

    select._optimize_reachable = candidate  # type: ignore[assignment]


def run(directory: Path) -> list[dict[str, float]]:
    """The per-candidate rows (CPU seconds per part, ``knots``) of every capture."""
    from replay_candidates import _settings

    from strep.optimize.select import select_grasp
    from strep.stages.compile import _warm_scene_field

    acc: dict[str, float] = collections.defaultdict(float)
    rows: list[dict[str, float]] = []
    _instrument(acc, rows)
    for f in sorted(directory.glob("*.pkl")):
        with open(f, "rb") as fh:
            a, k = pickle.load(fh)
        k["settings"] = _settings(k["settings"], [])  # as replay_candidates.py replays them
        _warm_scene_field(k.get("occupancy"), k["settings"])
        select_grasp(*a, **k)
    return rows


def summary(rows: list[dict[str, float]]) -> str:
    out = []
    for name, sel in (("all", lambda r: True), ("T = 100", lambda r: r["knots"] == 100)):
        chosen = [r for r in rows if sel(r)]
        parts = " ".join(
            f"{p} {statistics.mean(r.get(p, 0.0) for r in chosen) * 1000:.1f}" for p in PARTS
        )
        out.append(f"{name} ({len(chosen)} candidates), mean CPU ms: {parts}")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("directory", type=Path)
    ap.add_argument("out", type=Path, nargs="?")
    args = ap.parse_args()
    rows = run(args.directory)
    print(summary(rows))
    if args.out is not None:
        args.out.write_text(json.dumps(rows))


if __name__ == "__main__":
    main()
