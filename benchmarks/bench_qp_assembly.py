"""CPU per QP assembly (``build_qp``) and per ``QpProblem.objective``, replayed through two trees.

    .venv/bin/python benchmarks/bench_qp_assembly.py capture CAPTURE_DIR OUT.pkl
    .venv/bin/python benchmarks/bench_qp_assembly.py replay OUT.pkl [--base TREE] [--repeat 5]

``capture`` runs ``select_grasp`` on every ``*.pkl`` of CAPTURE_DIR (the inputs that
``benchmarks/replay_candidates.py capture`` keeps; candidates in sequence, one BLAS
thread) and pickles every ``build_qp`` call of the SQP (pattern layout, the residuals,
Q and the bounds) with the problem it returned. The linear terms' constant Jacobians are
pickled once per array, as the SQP shares them between its iterations (read-only).

``replay`` assembles every captured QP with this tree's ``strep.optimize.qp`` (fresh
residual objects per call, as each SQP iteration has) and evaluates the objective at a
random point, and counts the problems that differ bit for bit from the captured ones
(copied at the call: OSQP writes later problems' values into the arrays of the problem
it was set up with).
With ``--base TREE`` it loads TREE's ``qp.py`` and ``protocol.py`` as modules of their
own and alternates the two trees call by call (the order swapped every other call), so
a shared machine's load falls on both alike; it then also compares the two trees'
problems and objectives bit for bit. Prints CPU ms per call (``time.process_time``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import pickle
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

_FIELDS = ("name", "kind", "knots", "r", "J", "weight", "lower", "upper", "width", "hinge")


def capture(src: Path, out: Path) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    import replay_candidates as rc

    import strep.optimize.sqp as sqp
    from strep.optimize.select import select_grasp

    log: list[dict[str, Any]] = []
    inner = sqp.build_qp

    def logged(pattern: Any, residuals: Any, Q: np.ndarray, **kw: Any) -> Any:
        problem = inner(pattern, residuals, Q, **kw)
        log.append(
            dict(
                pattern=(
                    pattern.n_knots,
                    pattern.constraint_blocks,
                    pattern.n_joints,
                    pattern.band,
                ),
                residuals=[{f: getattr(r, f) for f in _FIELDS} for r in residuals],
                Q=Q.copy(),
                kw=kw,
                # a copy: OSQP writes later problems' values into the arrays it was set up with
                problem=pickle.loads(pickle.dumps(problem)),
            )
        )
        return problem

    sqp.build_qp = logged  # type: ignore[assignment]
    for f in sorted(src.glob("*.pkl")):
        with open(f, "rb") as fh:
            a, k = pickle.load(fh)
        k["settings"] = rc._settings(k["settings"], [])
        select_grasp(*a, **k)
        print(f"{f.stem}: {len(log)} QPs assembled so far", flush=True)
    with open(out, "wb") as fh:
        pickle.dump(log, fh)  # one pickle: a J shared by several calls is stored once


def _load(name: str, path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _same(a: Any, b: Any) -> bool:
    """Two QP problems equal bit for bit (values, index arrays, meta)."""
    arrays = [(a.q, b.q), (a.l, b.l), (a.u, b.u), (a.P.data, b.P.data), (a.A.data, b.A.data)]
    arrays += [(a.P.indices, b.P.indices), (a.A.indptr, b.A.indptr)]
    return all(x.tobytes() == y.tobytes() for x, y in arrays) and a.meta == b.meta


def _read_only_jacobians(log: list[dict[str, Any]]) -> None:
    """Mark the Jacobians that several calls share read-only, as the linear terms' are."""
    seen: dict[int, int] = {}
    for e in log:
        for d in e["residuals"]:
            if d["J"] is not None:
                seen[id(d["J"])] = seen.get(id(d["J"]), 0) + 1
    for e in log:
        for d in e["residuals"]:
            if d["J"] is not None and seen[id(d["J"])] > 1:
                d["J"].setflags(write=False)


def replay(path: Path, base: Path | None, repeat: int) -> None:
    import strep.optimize.protocol as protocol
    import strep.optimize.qp as qp

    with open(path, "rb") as fh:
        log = pickle.load(fh)
    _read_only_jacobians(log)
    trees: dict[str, tuple[Any, Any]] = {"this": (qp, protocol)}
    if base is not None:
        # the base's residuals are of its own protocol's class (its Residual.cost); its
        # qp.py imports this tree's protocol for types only
        prot_base = _load("base_protocol", base / "strep/optimize/protocol.py")
        trees["base"] = (_load("base_qp", base / "strep/optimize/qp.py"), prot_base)
    patterns: dict[tuple[str, Any], Any] = {}
    cpu = {t: [0.0, 0.0] for t in trees}
    differ = {"capture": 0, "trees": 0}
    rng = np.random.default_rng(0)
    for rep in range(repeat):
        for i, e in enumerate(log):
            x = rng.standard_normal(e["Q"].size)
            order = list(trees) if (i + rep) % 2 == 0 else list(reversed(trees))
            out = {t: _assemble(trees[t], e, x, patterns, t, cpu[t]) for t in order}
            if rep == 0:
                differ["capture"] += not _same(out["this"][0], e["problem"])
                if base is not None:
                    (pa, oa), (pb, ob) = out["this"], out["base"]
                    differ["trees"] += not (_same(pa, pb) and oa == ob)
    n = repeat * len(log)
    for t, (build, obj) in cpu.items():
        print(f"{t}: build_qp {1e3 * build / n:.3f} ms, objective {1e3 * obj / n:.3f} ms per call")
    print(
        f"{len(log)} QPs x {repeat}; {differ['capture']} problems differ from the capture"
        + (f", {differ['trees']} between the trees" if base is not None else "")
        + f" (bit for bit); load average {os.getloadavg()[0]:.1f}"
    )


def _assemble(
    tree: tuple[Any, Any],
    e: dict[str, Any],
    x: np.ndarray,
    patterns: dict[tuple[str, Any], Any],
    name: str,
    cpu: list[float],
) -> tuple[Any, float]:
    """One call of a tree's build_qp and objective; their CPU added to ``cpu``."""
    qp, protocol = tree
    key = (name, e["pattern"])
    if key not in patterns:
        T, blocks, nj, band = e["pattern"]
        patterns[key] = qp.QpPattern(T, blocks, n_joints=nj, band=band)
    residuals = [protocol.Residual(**d) for d in e["residuals"]]
    c0 = time.process_time()
    problem = qp.build_qp(patterns[key], residuals, e["Q"], **e["kw"])
    c1 = time.process_time()
    value = problem.objective(x)
    cpu[0] += c1 - c0
    cpu[1] += time.process_time() - c1
    return problem, value


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture")
    c.add_argument("src", type=Path)
    c.add_argument("out", type=Path)
    r = sub.add_parser("replay")
    r.add_argument("path", type=Path)
    r.add_argument("--base", type=Path, help="a tree to alternate with, call by call")
    r.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if args.cmd == "capture":
        capture(args.src, args.out)
    else:
        replay(args.path, args.base, args.repeat)


if __name__ == "__main__":
    main()
