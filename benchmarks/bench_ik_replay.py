"""Record every ``solve_ik`` call of a run, then replay them: CPU and a digest of the results.

    python benchmarks/bench_ik_replay.py record OUT.pkl -- SCRIPT.py [ARGS...]
    python benchmarks/bench_ik_replay.py replay [--repeat R] CALLS.pkl [CALLS.pkl ...]
    python benchmarks/bench_ik_replay.py compile [--repeat R] SKILL SCENE

``record`` runs ``SCRIPT.py`` (e.g. ``benchmarks/bench_tail_cases.py --work DIR --case
drawer_matching:3``) in this process with ``solve_ik`` wrapped where the optimizer and the
plan call it (``strep.optimize.ik``, ``sqp``, ``variants``, ``strep.plan.assemble``) and
stores each call's robot name, (4, 4) world-from-TCP target, (nj,) seed [rad] and keyword
arguments. ``replay`` solves them again with the tree on ``PYTHONPATH`` (one Pinocchio data
per robot, as the callers pass one), ``R`` times, and prints per file the calls, the
Gauss-Newton iterations, the smallest CPU over the repeats and a digest of every result
(``q`` bytes, success, errors, iterations): equal digests on two trees, the same solves bit
for bit.
"""

from __future__ import annotations

import argparse
import atexit
import hashlib
import pickle
import runpy
import sys
import time
from typing import Any

import numpy as np


def record(out: str, argv: list[str]) -> None:
    import strep.optimize.ik as ik
    import strep.optimize.sqp as sqp
    import strep.optimize.variants as variants
    import strep.plan.assemble as assemble

    calls: list[tuple[str, np.ndarray, np.ndarray, dict[str, Any]]] = []
    inner = ik.solve_ik

    def recorded(panda: Any, T: np.ndarray, q_init: np.ndarray, **kw: Any) -> Any:
        kept = {k: v for k, v in kw.items() if k != "data"}
        calls.append((panda.name, np.array(T, float), np.array(q_init, float), kept))
        return inner(panda, T, q_init, **kw)

    for mod in (ik, sqp, variants, assemble):
        setattr(mod, "solve_ik", recorded)  # noqa: B010 (the modules' own name for it)

    def dump() -> None:
        with open(out, "wb") as f:
            pickle.dump(calls, f)
        print(f"recorded {len(calls)} solve_ik calls in {out}", file=sys.stderr)

    atexit.register(dump)
    sys.argv = argv
    runpy.run_path(argv[0], run_name="__main__")


def replay(files: list[str], repeat: int) -> None:
    from strep.optimize.ik import solve_ik
    from strep.optimize.robot import load_robot

    robots: dict[str, Any] = {}
    datas: dict[str, Any] = {}
    for path in files:
        with open(path, "rb") as f:
            calls = pickle.load(f)
        for name in {c[0] for c in calls} - robots.keys():  # loaded before the clock
            robots[name] = load_robot(name)
            datas[name] = robots[name].new_data()
        best, iters, digest = float("inf"), 0, ""
        for _ in range(repeat):
            h = hashlib.sha256()
            iters = 0
            c0 = time.process_time()
            for name, T, q0, kw in calls:
                res = solve_ik(robots[name], T, q0, data=datas[name], **kw)
                iters += res.iterations
                h.update(res.q.tobytes())
                h.update(
                    np.array(
                        [res.success, res.position_error_m, res.rotation_error_rad, res.iterations],
                        float,
                    ).tobytes()
                )
            best = min(best, time.process_time() - c0)
            digest = h.hexdigest()[:16]
        print(
            f"{path.rsplit('/', 1)[-1]:34s} calls {len(calls):5d} iterations {iters:6d} "
            f"CPU {best * 1000:8.1f} ms ({best / max(iters, 1) * 1e6:5.1f} us per iteration) "
            f"digest {digest}"
        )


def compile_cpu(skill: str, scene: str, repeat: int) -> None:
    import statistics
    import tempfile

    import strep.optimize.sqp as sqp
    from strep.stages.compile import compile_skill

    spent = [0.0]
    inner = sqp.initial_guess

    def timed(*a: Any, **k: Any) -> Any:
        c0 = time.process_time()
        try:
            return inner(*a, **k)
        finally:
            spent[0] += time.process_time() - c0

    setattr(sqp, "initial_guess", timed)  # noqa: B010 (called by the module's own name)
    settings = {"optimizer": {"candidate_workers": 1}, "plots": False}
    out = tempfile.mkdtemp(prefix="bench_ik_")
    compile_skill(skill, scene, out, settings=settings, force=True)
    guess, optimize, total = [], [], []
    for _ in range(repeat):
        spent[0] = 0.0
        c0 = time.process_time()
        report = compile_skill(skill, scene, out, settings=settings, force=True)
        total.append(time.process_time() - c0)
        guess.append(spent[0])
        optimize.append(report.cpu_timings.get("optimize", float("nan")))
    med = statistics.median
    print(
        f"initial_guess {med(guess) * 1000:.1f} ms, optimize {med(optimize):.3f} s, "
        f"compile {med(total):.3f} s CPU (medians of {repeat})"
    )


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "record":
        if "--" not in sys.argv:
            sys.exit("usage: bench_ik_replay.py record OUT.pkl -- SCRIPT.py [ARGS...]")
        cut = sys.argv.index("--")
        record(sys.argv[2], sys.argv[cut + 1 :])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=["replay", "compile"])
    ap.add_argument("files", nargs="+", help="CALLS.pkl... (replay) or SKILL SCENE (compile)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    if args.mode == "compile":
        if len(args.files) != 2:
            ap.error("compile takes SKILL SCENE")
        compile_cpu(args.files[0], args.files[1], args.repeat)
    else:
        replay(args.files, args.repeat)


if __name__ == "__main__":
    main()
