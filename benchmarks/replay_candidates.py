"""Replay the optimize stage of bench compiles alone: every candidate timed, per setting.

    .venv/bin/python benchmarks/replay_candidates.py capture DIR [--protocol I ...]
    .venv/bin/python benchmarks/replay_candidates.py replay DIR OUT.json [--set sqp.soc_passes=1]

``capture`` runs ``strep bench --quick`` (strep only, in this process, one trial after
another; ``--protocol`` limits it) and pickles the inputs of every ``select_grasp`` call
into ``DIR`` (one file per trial; they do not depend on the optimizer, so a capture made
by one tree replays in another). ``replay`` runs ``select_grasp`` on each file with
candidates in sequence and the settings the bench gave (this tree's defaults for the
rest), ``--set part.field=JSON`` applied, and prints per candidate its SQP iterations, CPU ms
(``solve_cpu_s``: variant and gripper-fit searches included), selection cost and
feasibility, the chosen candidate per trial, and p50 / p95 / max over all candidates;
OUT.json keeps it all (with the chosen knots and their tracking) for comparing two runs;
the summary line also counts the SQP's term evaluations (``sqp._evaluate`` calls; by the
context's ``problem.max_knots`` when a coarse-to-fine solve adds coarse ones) and, with
``problem.coarse_knots`` set, the coarse stage's SQP iterations and CPU (from its note). Run
with ``OMP_NUM_THREADS=1`` for CPU times comparable to a bench worker's.

    .venv/bin/python benchmarks/replay_candidates.py compare BEFORE.json AFTER.json

prints per trial the chosen candidate, its selection cost and the SQP iterations of every
candidate before -> after, and the largest change of the chosen candidate's tracking at
the knots (position mm, orientation deg, per phase).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import re
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def capture(directory: Path, protocols: tuple[str, ...]) -> None:
    import strep.bench.methods as methods
    import strep.optimize.select as select
    from strep.bench.runner import run_bench

    directory.mkdir(parents=True, exist_ok=True)
    inner, inner_compile = select.select_grasp, methods._compile
    name = {"trial": "trial"}

    def captured(*a: Any, **k: Any) -> Any:
        keep = {kk: v for kk, v in k.items() if kk not in ("progress", "on_iteration", "robot")}
        with open(directory / f"{name['trial']}.pkl", "wb") as f:
            pickle.dump((a, keep), f)
        return inner(*a, **k)

    def compiled(skill: Any, scene: Any, out: Any, *a: Any, **k: Any) -> Any:
        p = Path(out)
        name["trial"] = f"{p.parent.parent.name}_{p.parent.name}"
        return inner_compile(skill, scene, out, *a, **k)

    select.select_grasp = captured  # type: ignore[assignment]
    methods._compile = compiled  # type: ignore[assignment]
    out = directory / "bench"
    res = run_bench(out, quick=True, protocols=protocols, executor="sequential", methods=("strep",))
    print(f"{len(res)} trials captured in {directory}")


def _settings(captured: Any, sets: list[str]) -> Any:
    """The settings the bench set explicitly, on this tree's defaults, ``sets`` applied."""
    from strep.optimize.settings import OptimizerSettings

    data = captured.model_dump(exclude_unset=True)
    data.setdefault("problem", {})["candidate_workers"] = 1
    for s in sets:
        key, value = s.split("=", 1)
        *parts, field = key.split(".")  # part.field or part.section.field
        node = data
        for part in parts:
            node = node.setdefault(part, {})
        node[field] = json.loads(value)
    return OptimizerSettings.model_validate(data)


def _percentile(values: list[float], p: float) -> float:
    s = sorted(values)
    k = (len(s) - 1) * p / 100.0
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def _count_evaluations() -> dict[str, int]:
    """Count the SQP's term evaluations (``sqp._evaluate`` calls) from here on: ``n`` all,
    ``max_knots=K`` those of contexts with that ``problem.max_knots``."""
    import strep.optimize.sqp as sqp

    count = {"n": 0}
    inner = sqp._evaluate

    def counted(*a: Any, **k: Any) -> Any:
        count["n"] += 1
        key = f"max_knots={a[0].settings.problem.max_knots}"
        count[key] = count.get(key, 0) + 1
        return inner(*a, **k)

    sqp._evaluate = counted  # type: ignore[assignment]
    return count


def _tracking(res: Any) -> dict[str, list[float | None]]:
    """The chosen candidate's tracking at the knots per phase: [position max mm,
    orientation max deg (None for a free phase)]."""
    return {
        p.name: [1000.0 * p.position_max_m, p.orientation_max_deg]
        for p in res.phase_tracking.values()
    }


def _coarse_stage(notes: list[str]) -> tuple[int | None, float | None]:
    """(SQP iterations, CPU ms) of a coarse-to-fine solve's coarse stage, from its note
    (strep.optimize.coarse); (None, None) without one."""
    m = next(
        (
            re.search(r"(\d+) SQP iterations \(\w+, (\d+) ms CPU", n)
            for n in notes
            if n.startswith("coarse-to-fine")
        ),
        None,
    )
    return (None, None) if m is None else (int(m.group(1)), float(m.group(2)))


def _ik_missed(notes: list[str]) -> int:
    """Knots where the initial guess's IK missed its target (from the SQP's note)."""
    m = next((re.search(r"IK missed the tracking target at (\d+) of", n) for n in notes), None)
    return 0 if m is None else int(m.group(1))


def replay(directory: Path, out: Path, sets: list[str]) -> None:
    from strep.optimize.select import select_grasp

    evaluations = _count_evaluations()

    res: dict[str, Any] = {}
    for f in sorted(directory.glob("*.pkl")):
        with open(f, "rb") as fh:
            a, k = pickle.load(fh)
        k["settings"] = _settings(k["settings"], sets)
        c0 = time.process_time()
        sel = select_grasp(*a, **k)
        cands = [
            dict(
                i=c.grasp_index,
                it=c.iterations,
                cpu=c.solve_cpu_s,
                cost=c.selection_cost,
                feasible=c.feasible,
                coarse_it=_coarse_stage(c.notes)[0],
                coarse_ms=_coarse_stage(c.notes)[1],
                fallback=any(n.startswith("coarse-to-fine") and "direct" in n for n in c.notes),
                knots=c.n_knots,
                ik_missed=_ik_missed(c.notes),
            )
            for c in sel.candidates
        ]
        best = sel.best
        res[f.stem] = dict(
            cpu=time.process_time() - c0,
            chosen=None if best is None else best.grasp_index,
            q=None if best is None else best.q.tolist(),
            tracking=None if best is None else _tracking(best),
            cands=cands,
        )
        print(
            f"{f.stem}: chosen {res[f.stem]['chosen']} | "
            + " ".join(
                f"[{c['i']}: {c['it']} it{_coarse_text(c)} {1000 * (c['cpu'] or 0):.0f} ms "
                f"{c['cost']:.6g}{'' if c['feasible'] else ' infeasible'}]"
                for c in cands
            ),
            flush=True,
        )
    ms = [1000.0 * (c["cpu"] or 0.0) for r in res.values() for c in r["cands"]]
    its = [c["it"] for r in res.values() for c in r["cands"]]
    t100 = [
        1000.0 * (c["cpu"] or 0.0) for r in res.values() for c in r["cands"] if c["knots"] == 100
    ]
    coarse_its = [c["coarse_it"] for r in res.values() for c in r["cands"] if c["coarse_it"]]
    if t100:
        print(
            f"T = 100: {len(t100)} candidates, p50 / p95 / max CPU ms {_percentile(t100, 50):.0f}"
            f" / {_percentile(t100, 95):.0f} / {max(t100):.0f}, over 100 ms "
            f"{sum(v > 100 for v in t100)}; coarse stages {len(coarse_its)}, their SQP "
            f"iterations {sum(coarse_its)}, fallbacks to the direct solve "
            f"{sum(c['fallback'] for r in res.values() for c in r['cands'])}; evaluations "
            + ", ".join(f"{k} {v}" for k, v in sorted(evaluations.items()) if k != "n")
        )
    print(
        f"{len(ms)} candidates: p50 / p95 / max CPU ms {_percentile(ms, 50):.0f} / "
        f"{_percentile(ms, 95):.0f} / {max(ms):.0f}, sum {sum(ms) / 1000:.2f} s; SQP "
        f"iterations sum {sum(its)}, max {max(its)}, evaluations {evaluations['n']} "
        f"(load average {os.getloadavg()[0]:.1f})"
    )
    out.write_text(json.dumps(res))


def _coarse_text(c: dict[str, Any]) -> str:
    """`` (+N coarse)`` for a candidate solved coarse to fine ("direct" after a fallback)."""
    if c.get("coarse_it") is None:
        return ""
    return f" (+{c['coarse_it']} coarse{', direct' if c.get('fallback') else ''})"


def _tracking_change(a: dict[str, Any], b: dict[str, Any]) -> str:
    """The largest change (after - before) of the chosen candidate's per-phase tracking
    maxima: position mm, orientation deg."""
    ta, tb = a.get("tracking") or {}, b.get("tracking") or {}
    dp = [tb[k][0] - ta[k][0] for k in ta if k in tb]
    do = [tb[k][1] - ta[k][1] for k in ta if k in tb and ta[k][1] is not None]
    if not dp:
        return "tracking -"
    worst_p = max(dp, key=abs)
    worst_o = max(do, key=abs) if do else 0.0
    return f"tracking {worst_p:+.3f} mm {worst_o:+.3f} deg"


def _g(x: float | None) -> str:
    return "-" if x is None else f"{x:.6g}"


def compare(before: Path, after: Path) -> None:
    a, b = json.loads(before.read_text()), json.loads(after.read_text())
    for k in sorted(set(a) & set(b)):
        ca = {c["i"]: c for c in a[k]["cands"]}
        cb = {c["i"]: c for c in b[k]["cands"]}
        cost = [
            None if r["chosen"] is None else cands[r["chosen"]]["cost"]
            for r, cands in ((a[k], ca), (b[k], cb))
        ]
        its = " ".join(f"{ca[i]['it']}->{cb[i]['it']}" for i in ca if i in cb)
        same = "" if a[k]["chosen"] == b[k]["chosen"] else "  (another candidate)"
        print(
            f"{k}: chosen {a[k]['chosen']}->{b[k]['chosen']}{same} "
            f"cost {_g(cost[0])}->{_g(cost[1])} "
            f"| it {its} | {_tracking_change(a[k], b[k])}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("dir", type=Path)
    c.add_argument("--protocol", action="append", default=None)
    r = sub.add_parser("replay")
    r.add_argument("dir", type=Path)
    r.add_argument("out", type=Path)
    r.add_argument("--set", nargs="*", default=[])
    m = sub.add_parser("compare")
    m.add_argument("before", type=Path)
    m.add_argument("after", type=Path)
    args = ap.parse_args()
    if args.cmd == "capture":
        capture(args.dir, tuple(args.protocol or ("I", "II", "III")))
    elif args.cmd == "compare":
        compare(args.before, args.after)
    else:
        replay(args.dir, args.out, args.set)


if __name__ == "__main__":
    main()
