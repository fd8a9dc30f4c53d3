"""CPU per SQP evaluation, this tree against another, in one process, per term.

    .venv/bin/python benchmarks/evaluation_ab.py BASE_TREE CAPTURE.pkl [...] [--repeat 5]

Runs ``select_grasp`` on each capture of ``replay_candidates.py capture`` with this tree
and records every ``sqp._evaluate`` call (context, terms, knots). BASE_TREE's ``strep``
package is copied to a temporary directory as ``strep_base`` (its imports renamed), and
each recorded term is rebuilt as BASE_TREE's class from the same fields. Then every
evaluation is replayed with both trees' kinematics and terms, alternating which goes
first, ``--repeat`` times; per evaluation the smallest CPU time of each tree is kept
(a loaded machine slows both sides alike: the two run side by side, not minutes apart).
Prints, per term and for ``_evaluate`` as a whole, CPU ms per evaluation for both trees,
and a digest of every evaluation's residual rows, Jacobians, weights, bounds, cost and
violation for each tree (equal digests: the same evaluations, bit for bit). Run with
``OMP_NUM_THREADS=1`` (set by default here).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib
import os
import pickle
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

Call = tuple[Any, list[Any], np.ndarray, np.ndarray, bool]


def _base_package(tree: Path, into: Path) -> None:
    """Copy ``tree/strep`` to ``into/strep_base`` with its imports renamed."""
    dst = into / "strep_base"
    shutil.copytree(tree / "strep", dst, ignore=shutil.ignore_patterns("__pycache__"))
    pattern = re.compile(r"\b(from|import) strep([. ])")
    for f in dst.rglob("*.py"):
        text = pattern.sub(r"\1 strep_base\2", f.read_text())
        f.write_text(text.replace('"strep.', '"strep_base.'))
    sys.path.insert(0, str(into))


def _record(captures: list[Path]) -> list[Call]:
    """Every ``sqp._evaluate`` call of ``select_grasp`` on the captures (this tree)."""
    sys.path.insert(0, str(Path(__file__).parent))
    import replay_candidates as rc

    import strep.optimize.sqp as sqp
    from strep.optimize.select import select_grasp

    calls: list[Call] = []
    inner = sqp._evaluate

    def recording(ctx: Any, terms: Any, Q: Any, v_step: Any, *, jacobian: bool = True) -> Any:
        calls.append((ctx, list(terms), np.array(Q), np.array(v_step), jacobian))
        return inner(ctx, terms, Q, v_step, jacobian=jacobian)

    sqp._evaluate = recording  # type: ignore[assignment]
    try:
        for f in captures:
            with open(f, "rb") as fh:
                a, k = pickle.load(fh)
            k["settings"] = rc._settings(k["settings"], [])
            select_grasp(*a, **k)
    finally:
        sqp._evaluate = inner  # type: ignore[assignment]
    return calls


def _to_base(obj: Any, memo: dict[int, Any]) -> Any:
    """``obj`` rebuilt as strep_base's class when it is a dataclass of ``strep`` (its
    public init fields converted the same way, private caches left to their defaults;
    everything else shared)."""
    if id(obj) in memo:
        return memo[id(obj)]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        mod = type(obj).__module__
        if mod.startswith("strep."):
            cls = getattr(importlib.import_module("strep_base." + mod[6:]), type(obj).__name__)
            fields = [f.name for f in dataclasses.fields(obj) if f.init and f.name[0] != "_"]
            memo[id(obj)] = cls(**{k: _to_base(getattr(obj, k), memo) for k in fields})
            return memo[id(obj)]
    if type(obj) is tuple:
        return tuple(_to_base(x, memo) for x in obj)
    return obj


def _digest(evaluate: Any, calls: list[Call]) -> str:
    h = hashlib.sha256()
    for ctx, terms, Q, v_step, jac in calls:
        ev = evaluate(ctx, terms, Q, v_step, jacobian=jac)
        h.update(np.float64(ev.cost).tobytes() + np.float64(ev.violation).tobytes())
        for r in ev.residuals:
            for x in (r.knots, r.r, r.J, r.weight, r.lower, r.upper):
                if x is not None:
                    h.update(np.ascontiguousarray(x).tobytes() + str(x.shape).encode())
    return h.hexdigest()[:16]


def _time_one(side: tuple[Any, Any, list[Call]], i: int) -> dict[str, float]:
    """CPU seconds of the kinematics, each term and the whole ``_evaluate`` of call i."""
    kinematics, evaluate, calls = side
    ctx, terms, Q, v_step, jac = calls[i]
    out: dict[str, float] = {}
    c0 = time.process_time()
    kin = kinematics(ctx.panda, Q, ctx.data)
    out["kinematics"] = time.process_time() - c0
    for term in terms:
        c0 = time.process_time()
        term.evaluate(kin, jacobian=jac)
        key = type(term).__name__
        out[key] = out.get(key, 0.0) + time.process_time() - c0
    c0 = time.process_time()
    evaluate(ctx, terms, Q, v_step, jacobian=jac)
    out["_evaluate"] = time.process_time() - c0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("base", type=Path)
    ap.add_argument("captures", type=Path, nargs="+")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="evaluation_ab_"))
    try:
        _base_package(args.base.resolve(), tmp)
        import strep.optimize.kinematics as kin_new
        import strep.optimize.sqp as sqp_new

        kin_base = importlib.import_module("strep_base.optimize.kinematics")
        sqp_base = importlib.import_module("strep_base.optimize.sqp")
        calls = _record(args.captures)
        memo: dict[int, Any] = {}
        base_calls = [(c, [_to_base(t, memo) for t in ts], Q, v, j) for c, ts, Q, v, j in calls]
        sides = {
            "base": (kin_base.compute_kinematics, sqp_base._evaluate, base_calls),
            "this": (kin_new.compute_kinematics, sqp_new._evaluate, calls),
        }
        best: dict[str, dict[str, np.ndarray]] = {"base": {}, "this": {}}
        for r in range(args.repeat):
            for i in range(len(calls)):
                for name in ("base", "this") if (r + i) % 2 == 0 else ("this", "base"):
                    for key, v in _time_one(sides[name], i).items():
                        arr = best[name].setdefault(key, np.full(len(calls), np.inf))
                        arr[i] = min(arr[i], v)
        n = len(calls)
        print(
            f"{n} evaluations; digest base {_digest(sqp_base._evaluate, base_calls)}, "
            f"this {_digest(sqp_new._evaluate, calls)}"
        )
        for key in sorted(best["base"]):
            b, t = (1e3 * float(best[s][key].sum()) / n for s in ("base", "this"))
            print(f"{key:22s} base {b:.4f}  this {t:.4f} ms ({100 * (t - b) / b:+.1f} %)")
        print(f"load average {os.getloadavg()[0]:.1f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
