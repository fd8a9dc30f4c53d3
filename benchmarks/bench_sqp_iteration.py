"""Where one SQP iteration's CPU goes, and the candidate pool's timeline, on recompiles.

    .venv/bin/python benchmarks/bench_sqp_iteration.py SKILL SCENE [--repeat 3]
    .venv/bin/python benchmarks/bench_sqp_iteration.py SKILL SCENE --pool [--repeat 3]

Compiles SKILL into SCENE once (warm), then ``--repeat`` more times in this process with
plots off. Default: ``candidate_workers: 1``; prints, per compile on average, the CPU
seconds, calls and ms per call of ``sqp._evaluate`` (kinematics and every term),
``build_qp``, ``QpSolver.solve``, ``sqp._project`` (the corrections' projection),
``initial_guess``, ``optimize_candidate`` and ``select_grasp``. ``--pool``: the default
``candidate_workers: 0`` (one forked worker per core, :mod:`strep.optimize.parallel`);
prints per compile the pool's wall seconds and each candidate's worker, start and end
(wall seconds after the pool was created), CPU and system seconds. Run it with each tree
on ``PYTHONPATH``, interleaved, for before/after comparisons.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any


def _wrap(mod: Any, name: str, acc: dict[str, float], cnt: collections.Counter[str]) -> None:
    """Replace ``mod.name`` by a wrapper summing its CPU into ``acc[name]``."""
    inner = getattr(mod, name)

    def timed(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        try:
            return inner(*a, **k)
        finally:
            acc[name] += time.process_time() - c0
            cnt[name] += 1

    setattr(mod, name, timed)


def _split(compile_once: Any, repeat: int) -> None:
    import strep.optimize.qp as qp
    import strep.optimize.sqp as sqp

    acc: dict[str, float] = collections.defaultdict(float)
    cnt: collections.Counter[str] = collections.Counter()
    for name in ("_evaluate", "build_qp", "_project", "initial_guess", "optimize_candidate"):
        _wrap(sqp, name, acc, cnt)
    _wrap(qp.QpSolver, "solve", acc, cnt)
    import strep.optimize.select as sel  # after the wrap: it imports optimize_candidate

    _wrap(sel, "select_grasp", acc, cnt)
    if sel.optimize_candidate is not sqp.optimize_candidate:  # imported before the wrap
        _wrap(sel, "optimize_candidate", acc, cnt)
    compile_once(1)
    acc.clear()
    cnt.clear()
    for _ in range(repeat):
        compile_once(1)
    for k, v in acc.items():
        print(
            f"{k:20s} {v / repeat:.3f} s  {cnt[k] // repeat} calls  "
            f"{1e3 * v / max(cnt[k], 1):.2f} ms/call"
        )


_POOL: dict[str, Any] = {}


def timed_run(i: int) -> Any:
    """``parallel._run_one`` in a forked worker, its times appended to the pool log (a
    module-level function: the pool pickles it by name)."""
    t0, c0, s0 = time.time(), time.process_time(), os.times().system
    res = _POOL["run_one"](i)
    row = dict(
        i=i,
        pid=os.getpid(),
        t0=t0,
        t1=time.time(),
        cpu=time.process_time() - c0,
        sys=os.times().system - s0,
    )
    with _POOL["log"].open("a") as f:
        f.write(json.dumps(row) + "\n")
    return res


def _pool(compile_once: Any, repeat: int) -> None:
    import strep.optimize.parallel as par
    import strep.optimize.select as sel

    log = Path(tempfile.mkdtemp(prefix="bench_sqp_iteration-")) / "pool.jsonl"
    parallel = par.optimize_parallel
    _POOL.update(run_one=par._run_one, log=log)
    span: dict[str, float] = {}

    def timed_parallel(*a: Any, **k: Any) -> Any:
        span["t0"] = time.time()
        try:
            return parallel(*a, **k)
        finally:
            span["t1"] = time.time()

    par._run_one = timed_run  # type: ignore[assignment]
    sel.optimize_parallel = timed_parallel  # type: ignore[assignment]
    compile_once(0)
    for _ in range(repeat):
        log.write_text("")
        span.clear()
        compile_once(0)
        if "t0" not in span:
            print("the candidates ran in one process (fewer than MIN_PARALLEL or one core)")
            continue
        rows = sorted((json.loads(x) for x in log.read_text().splitlines()), key=lambda r: r["t0"])
        b = span["t0"]
        print(
            f"pool {span['t1'] - b:.3f} s wall, candidates' CPU {sum(r['cpu'] for r in rows):.3f}"
            f" s, load {os.getloadavg()[0]:.1f}"
        )
        for r in rows:
            print(
                f"  candidate {r['i']} worker {r['pid']} start {r['t0'] - b:.3f} end "
                f"{r['t1'] - b:.3f} cpu {r['cpu']:.3f} sys {r['sys']:.3f}"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("skill", type=Path)
    ap.add_argument("scene", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_sqp_iteration_out"))
    ap.add_argument("--pool", action="store_true")
    args = ap.parse_args()
    from strep.stages.compile import compile_skill

    def compile_once(workers: int) -> None:
        st = {"optimizer": {"candidate_workers": workers}, "plots": False}
        compile_skill(args.skill, args.scene, args.out, settings=st, force=True)

    (_pool if args.pool else _split)(compile_once, args.repeat)


if __name__ == "__main__":
    main()
