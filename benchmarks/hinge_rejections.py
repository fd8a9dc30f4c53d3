"""Where the SQP's rejected steps come from, over the trials ``replay_candidates.py`` keeps.

    .venv/bin/python benchmarks/hinge_rejections.py DIR [part.section.field=VALUE ...]

Replays every ``select_grasp`` input in ``DIR`` (``replay_candidates.py capture``; the
settings applied as there) with each candidate's SQP trace, and prints: SQP iterations
(per ``optimize_candidate`` call), rejected steps, those whose hinge cost (scene, table,
self-collision) rose at the trial point, split by cause — only after the second-order
correction, at a QP step over 0.5 rad, where the rising term had no active row at the
current point (rows switched on), or where it had active rows (its linearisation
mis-predicts) — and the QPs solved by the direct path and by OSQP with their mean CPU ms.
"""

from __future__ import annotations

import collections
import os
import pickle
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy loads BLAS, or it has no effect
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

HINGE = ("scene", "table", "self_collision")


def _hinge_costs(ev: Any) -> dict[str, tuple[float, int]]:
    """Per hinge term: its cost and its count of active rows (weight > 0)."""
    return {
        r.name: (r.cost(), int((r.weight[:, 0] > 0).sum()) if r.r.shape[0] else 0)
        for r in ev.residuals
        if r.name in HINGE
    }


def _cause(cur: dict, raw: dict, fin: dict, step: float) -> str | None:
    """The cause of a rejected step's hinge rise, or None when no hinge cost rose."""
    if not [n for n in cur if fin[n][0] > cur[n][0] * 1.0001 + 1e-9]:
        return None
    raw_rise = [n for n in cur if raw[n][0] > cur[n][0] * 1.0001 + 1e-9]
    if not raw_rise:
        return "only after the correction"
    if step > 0.5:
        return "at the QP step, step > 0.5 rad"
    if all(cur[n][1] == 0 for n in raw_rise):
        return "at the QP step, no active row of the rising term before"
    return "at the QP step, the rising term had active rows"


def _instrument(log: list, qp_stats: collections.Counter, qp_cpu: collections.Counter) -> None:
    """Wrap ``sqp._trial_point`` (log each trial: hinge costs at the current point, the
    QP step and the final trial point, merits, step) and ``QpSolver.solve`` (count)."""
    import strep.optimize.qp as qp
    import strep.optimize.sqp as sqp

    inner_trial, inner_solve = sqp._trial_point, qp.QpSolver.solve

    def trial(ctx: Any, terms: Any, st: Any, box: Any, dQ: np.ndarray) -> Any:
        Q_raw = np.clip(st.Q + dQ, box.lo, box.hi)
        ev_raw = sqp._evaluate(ctx, terms, Q_raw, box.v_step)
        Q_new, ev_new, ev_first = inner_trial(ctx, terms, st, box, dQ)
        log.append(
            (
                _hinge_costs(st.ev),
                _hinge_costs(ev_raw),
                _hinge_costs(ev_new),
                st.ev.merit(st.rho) < ev_new.merit(st.rho),
                float(np.abs(dQ).max()),
            )
        )
        return Q_new, ev_new, ev_first

    def solve(self: Any, problem: Any, **k: Any) -> Any:
        c0 = time.process_time()
        sol = inner_solve(self, problem, **k)
        qp_stats[sol.method] += 1
        qp_cpu[sol.method] += time.process_time() - c0
        return sol

    sqp._trial_point = trial  # type: ignore[assignment]
    qp.QpSolver.solve = solve  # type: ignore[method-assign]


def main() -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    import replay_candidates as rc

    import strep.optimize.select as select

    directory, sets = Path(sys.argv[1]), sys.argv[2:]
    log: list = []
    qp_stats: collections.Counter = collections.Counter()
    qp_cpu: collections.Counter = collections.Counter()
    _instrument(log, qp_stats, qp_cpu)
    iterations = collections.Counter()
    inner = select.optimize_candidate

    def counted(*a: Any, **k: Any) -> Any:
        res = inner(*a, **k)
        iterations["n"] += res.iterations
        return res

    select.optimize_candidate = counted  # type: ignore[assignment]
    causes: collections.Counter = collections.Counter()
    for f in sorted(directory.glob("*.pkl")):
        with open(f, "rb") as fh:
            a, k = pickle.load(fh)
        k["settings"] = rc._settings(k["settings"], sets)
        select.select_grasp(*a, **k)
    for cur, raw, fin, rejected, step in log:
        if rejected:
            causes["rejected"] += 1
            cause = _cause(cur, raw, fin, step)
            if cause is not None:
                causes["hinge cost rose"] += 1
                causes["  " + cause] += 1
    print(f"SQP iterations {iterations['n']}")
    for name, n in causes.items():
        print(f"{name}: {n}")
    for m, n in qp_stats.items():
        print(f"QPs {m}: {n}, {1000 * qp_cpu[m] / n:.2f} ms CPU each")


if __name__ == "__main__":
    main()
