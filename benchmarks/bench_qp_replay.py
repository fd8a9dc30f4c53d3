"""CPU per QP of the SQP loop, on the QPs of real candidates, replayed through a tree.

    .venv/bin/python benchmarks/bench_qp_replay.py capture CAPTURE_DIR QP_DIR
    .venv/bin/python benchmarks/bench_qp_replay.py replay QP_DIR [--repeat 2] [--set field=N]

``capture`` runs ``select_grasp`` on every ``*.pkl`` of CAPTURE_DIR (the inputs that
``benchmarks/replay_candidates.py capture`` keeps: candidates in sequence, one BLAS
thread) and pickles every ``QpSolver.solve`` call into QP_DIR, one file per trial: the
problem and warm start as they were at the call (copied: OSQP keeps pointers into the
arrays of the problem it was set up with and writes later problems' values into them),
the solver's warm active set, settings and pattern, the solution and its method
(``replay`` copies them again per call, for the same reason).

``replay`` feeds those QPs, in their order and with the same resets, to this tree's
:class:`~strep.optimize.qp.QpSolver` (the settings of the capture, ``--set`` applied to
the solver's constructor, e.g. ``--set dual_iterations=0``) and prints per trial and
method the QPs and CPU ms (``time.process_time`` around ``QpSolver.solve``), and how many
solutions differ bit for bit from the captured ones. Run the trees interleaved
(``PYTHONPATH=TREE``) for a before/after on the same QPs. The replayed problems share
the pattern's index arrays, as ``build_qp``'s do in the SQP (a copy would make the
solver compare them element by element). ``--save OUT.npz`` keeps the first pass's
solutions, and

    .venv/bin/python benchmarks/bench_qp_replay.py same A.npz B.npz

counts those of two replays that differ bit for bit (e.g. two trees with ``--set
dual_iterations=400``, whose solutions the capture does not hold).

    .venv/bin/python benchmarks/bench_qp_replay.py ab QP_DIR --base TREE [--repeat 2]

runs this tree's QpSolver and TREE's (its ``qp.py`` loaded as a module of its own) side
by side in one process, alternating QP by QP (the order swapped every other QP), so a
shared machine's load falls on both alike: CPU ms per QP by method for each, and the
solutions that differ between the two, bit for bit.
"""

from __future__ import annotations

import argparse
import collections
import copy
import os
import pickle
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np


def capture(src: Path, dst: Path) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    import replay_candidates as rc

    import strep.optimize.qp as qp
    from strep.optimize.select import select_grasp

    dst.mkdir(parents=True, exist_ok=True)
    log: list[dict[str, Any]] = []
    solve, reset = qp.QpSolver.solve, qp.QpSolver.reset

    def logged_solve(self: Any, problem: Any, *, warm_start: Any) -> Any:
        entry = dict(
            problem=pickle.loads(pickle.dumps(problem)),
            warm=pickle.loads(pickle.dumps(warm_start)),
            y_active=None if self._y_active is None else self._y_active.copy(),
            solver=id(self),
            pattern=(
                self.pattern.n_knots,
                self.pattern.constraint_blocks,
                self.pattern.n_joints,
                self.pattern.band,
            ),
            kwargs=dict(
                eps_abs=self.settings["eps_abs"],
                eps_rel=self.settings["eps_rel"],
                max_iter=self.settings["max_iter"],
                direct_first=self.direct_first,
                active_set_rounds=self.active_set_rounds,
                active_set_max_rows=self.active_set_max_rows,
                backend=self.backend,
            ),
        )
        sol = solve(self, problem, warm_start=warm_start)
        entry.update(x=sol.x.copy(), y=sol.y.copy(), method=sol.method)
        log.append(entry)
        return sol

    def logged_reset(self: Any) -> None:
        log.append(dict(reset=True, solver=id(self)))
        reset(self)

    qp.QpSolver.solve = logged_solve  # type: ignore[method-assign]
    qp.QpSolver.reset = logged_reset  # type: ignore[method-assign]
    for f in sorted(src.glob("*.pkl")):
        log.clear()
        with open(f, "rb") as fh:
            a, k = pickle.load(fh)
        k["settings"] = rc._settings(k["settings"], [])
        select_grasp(*a, **k)
        methods = collections.Counter(e["method"] for e in log if "method" in e)
        print(f"{f.stem}: {sum(methods.values())} QPs {dict(methods)}", flush=True)
        with open(dst / f.name, "wb") as out:
            pickle.dump(list(log), out)


def _solver(entry: dict[str, Any], sets: dict[str, int], qp: Any = None) -> Any:
    """A QpSolver of ``qp`` (a tree's module; default this tree's) as captured."""
    if qp is None:
        import strep.optimize.qp as qp

    T, blocks, nj, band = entry["pattern"]
    pattern = qp.QpPattern(T, blocks, n_joints=nj, band=band)
    solver = qp.QpSolver(pattern, **{**entry["kwargs"], **sets})
    if entry["y_active"] is not None:
        solver._y_active = entry["y_active"].copy()
    return solver


def _share_indices(problem: Any, pattern: Any) -> None:
    """Give the problem's P and A the pattern's index arrays when equal (as in the SQP)."""
    for M, tmpl in ((problem.P, pattern.P_template), (problem.A, pattern.A_template)):
        if np.array_equal(M.indptr, tmpl.indptr) and np.array_equal(M.indices, tmpl.indices):
            M.indptr, M.indices = tmpl.indptr, tmpl.indices


def _replay_trial(
    log: list[dict[str, Any]],
    sets: dict[str, int],
    rows: list[Any],
    keep: list[np.ndarray] | None = None,
) -> int:
    """One pass over a trial's QPs; appends (method, CPU s) to ``rows`` and, with
    ``keep``, each solution's x and y; returns the number of solutions that differ from
    the captured ones."""
    solvers: dict[int, Any] = {}
    differ = 0
    for e in log:
        if "reset" in e:
            if e["solver"] in solvers:
                solvers[e["solver"]].reset()
            continue
        if e["solver"] not in solvers:
            solvers[e["solver"]] = _solver(e, sets)
        # copies: OSQP writes later problems' values into the arrays it was set up with
        problem, warm = copy.deepcopy(e["problem"]), copy.deepcopy(e["warm"])
        _share_indices(problem, solvers[e["solver"]].pattern)
        c0 = time.process_time()
        sol = solvers[e["solver"]].solve(problem, warm_start=warm)
        rows.append((sol.method, time.process_time() - c0))
        if keep is not None:
            keep += [sol.x, sol.y]
        differ += not (np.array_equal(sol.x, e["x"]) and np.array_equal(sol.y, e["y"]))
    return differ


def replay(qdir: Path, repeat: int, sets: dict[str, int], save: Path | None = None) -> None:
    total, n_total, differ = 0.0, 0, 0
    keep: list[np.ndarray] = []
    by_method: dict[str, list[float]] = collections.defaultdict(list)
    for f in sorted(qdir.glob("*.pkl")):
        with open(f, "rb") as fh:
            log = pickle.load(fh)
        rows: list[tuple[str, float]] = []
        differ += _replay_trial(log, sets, rows, keep)
        differ += sum(_replay_trial(log, sets, rows) for _ in range(repeat - 1))
        per: dict[str, list[float]] = collections.defaultdict(list)
        for method, cpu in rows:
            per[method].append(cpu)
            by_method[method].append(cpu)
        parts = [
            f"{m} {len(v) // repeat} QPs {1e3 * sum(v) / repeat:.1f} ms"
            for m, v in sorted(per.items())
        ]
        total += sum(c for _, c in rows) / repeat
        n_total += len(rows) // repeat
        print(f"{f.stem}: " + ", ".join(parts), flush=True)
    print(
        "by method: "
        + ", ".join(
            f"{m} {len(v) // repeat} QPs {1e3 * sum(v) / len(v):.3f} ms per QP"
            for m, v in sorted(by_method.items())
        )
    )
    if save is not None:
        np.savez(save, *keep)
        print(f"solutions of the first pass in {save}")
    print(
        f"all: {n_total} QPs, {1e3 * total:.0f} ms CPU per pass ({1e3 * total / n_total:.2f} ms "
        f"per QP); {differ} solutions differ from the capture (all passes); load average "
        f"{os.getloadavg()[0]:.1f}"
    )


def _load_qp(tree: Path) -> Any:
    """TREE's ``strep/optimize/qp.py`` as a module of its own (``base_qp``)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("base_qp", tree / "strep/optimize/qp.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["base_qp"] = module
    spec.loader.exec_module(module)
    return module


def ab(qdir: Path, base: Path, repeat: int, sets: dict[str, int]) -> None:
    """This tree's QpSolver against TREE's, alternating QP by QP (the order swapped every
    other QP): CPU ms per QP by method, and the solutions that differ between them."""
    import strep.optimize.qp as qp

    mods = {"this": qp, "base": _load_qp(base)}
    cpu: dict[str, dict[str, float]] = {t: collections.defaultdict(float) for t in mods}
    count: collections.Counter[str] = collections.Counter()
    differ = 0
    for f in sorted(qdir.glob("*.pkl")):
        with open(f, "rb") as fh:
            log = pickle.load(fh)
        for rep in range(repeat):
            solvers: dict[str, dict[int, Any]] = {t: {} for t in mods}
            for i, e in enumerate(log):
                if "reset" in e:
                    for t in mods:
                        if e["solver"] in solvers[t]:
                            solvers[t][e["solver"]].reset()
                    continue
                order = list(mods) if (i + rep) % 2 == 0 else list(reversed(mods))
                sols = {}
                for t in order:
                    if e["solver"] not in solvers[t]:
                        solvers[t][e["solver"]] = _solver(e, sets, mods[t])
                    solver = solvers[t][e["solver"]]
                    problem, warm = copy.deepcopy(e["problem"]), copy.deepcopy(e["warm"])
                    _share_indices(problem, solver.pattern)
                    c0 = time.process_time()
                    sols[t] = solver.solve(problem, warm_start=warm)
                    cpu[t][sols[t].method] += time.process_time() - c0
                a, b = sols["this"], sols["base"]
                differ += not (
                    a.method == b.method
                    and a.x.tobytes() == b.x.tobytes()
                    and a.y.tobytes() == b.y.tobytes()
                )
                count[a.method] += 1
    for m in sorted(count):
        print(
            f"{m}: {count[m] // repeat} QPs, base {1e3 * cpu['base'][m] / count[m]:.3f} / this "
            f"{1e3 * cpu['this'][m] / count[m]:.3f} ms per QP"
        )
    n = sum(count.values())
    print(
        f"all: base {1e3 * sum(cpu['base'].values()) / n:.3f} / this "
        f"{1e3 * sum(cpu['this'].values()) / n:.3f} ms per QP; {differ} of {n} solutions "
        f"differ between the trees (bit for bit); load average {os.getloadavg()[0]:.1f}"
    )


def same(a: Path, b: Path) -> None:
    """Count the solution arrays of two ``replay --save`` files that differ bit for bit."""
    with np.load(a) as za, np.load(b) as zb:
        if len(za.files) != len(zb.files):
            raise SystemExit(f"{a} holds {len(za.files)} arrays, {b} {len(zb.files)}")
        differ = sum(za[k].tobytes() != zb[k].tobytes() for k in za.files)
    print(f"{len(za.files) // 2} solutions: {differ} arrays differ bit for bit")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("src", type=Path)
    c.add_argument("dst", type=Path)
    r = sub.add_parser("replay")
    r.add_argument("qdir", type=Path)
    r.add_argument("--repeat", type=int, default=2)
    r.add_argument("--set", action="append", default=[], help="QpSolver argument=INT")
    r.add_argument("--save", type=Path, help="keep the first pass's solutions (.npz)")
    b = sub.add_parser("ab", help="this tree against --base TREE, alternating QP by QP")
    b.add_argument("qdir", type=Path)
    b.add_argument("--base", type=Path, required=True)
    b.add_argument("--repeat", type=int, default=2)
    b.add_argument("--set", action="append", default=[], help="QpSolver argument=INT")
    s = sub.add_parser("same", help="do two --save files hold the same solutions, bit for bit")
    s.add_argument("a", type=Path)
    s.add_argument("b", type=Path)
    args = ap.parse_args()
    if args.cmd == "capture":
        capture(args.src, args.dst)
    elif args.cmd == "same":
        same(args.a, args.b)
    else:
        sets = {k: int(v) for k, v in (s.split("=", 1) for s in args.set)}
        if args.cmd == "ab":
            ab(args.qdir, args.base, args.repeat, sets)
        else:
            replay(args.qdir, args.repeat, sets, args.save)


if __name__ == "__main__":
    main()
