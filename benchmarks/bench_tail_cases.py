"""Per-candidate CPU time of a fixed set of bench cases, compiled in one process.

The optimizer's slow candidates in ``strep bench`` (docs/compile.md, docs/optimizer.md)
are drawer candidates (the turned-grasp search) and table-wiping / bottle candidates
(many SQP iterations, each with an iterative QP). This prepares such cases once, exactly
as the bench does (``strep.bench.methods.prepare_case`` and ``adapt_scene``, all grasp
candidates offered, protocol II style), and then compiles them in this process with the
bench's optimizer settings (tracking acceptance lifted) and ``candidate_workers: 1``, so
every candidate is timed alone:

    .venv/bin/python benchmarks/bench_tail_cases.py --work DIR [--json OUT.json]
        [--profile OUT.prof] [--case drawer_matching:1 ...] [--set qp_solver='"piqp"']

``--case`` is ``task:variant`` (protocol II style) or ``task:0:demo:I`` (protocol I: only
the shared proposal's two 180-deg twins offered, e.g. ``drawer_matching:0:1:I``).

Printed per candidate: CPU ms of the whole candidate (variant and turned-grasp search
included: ``solve_cpu_s`` of ``plan.json``), SQP iterations, feasible, selection cost;
per case the chosen candidate, its largest retain_video position error and a digest of
``trajectory.npz``'s arrays (equal digests: bit-identical plans). ``--split``: CPU
seconds and calls of the gripper-fit check, the variant and turned-grasp searches, the
IK and the optimizer (:data:`SPLIT`). ``--json`` writes all of it, for comparing two
trees (``--compare A.json B.json``). ``DIR`` keeps the prepared cases between runs
(they are reused when present).
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: task:variant of the default cases (variant 0 = the deployment reset to the source)
CASES = (
    "drawer_matching:1",
    "drawer_matching:3",
    "table_wiping:1",
    "table_wiping:3",
    "bottle_placement:1",
)


def _prepare(work: Path, spec: str) -> tuple[Path, Path]:
    """(skill, adapted scene) of ``task:variant`` (protocol II style: every candidate
    offered) or ``task:0:demo:I`` (protocol I: the shared proposal's twins only, as
    ``strep bench`` offers them)."""
    from strep.bench.methods import (
        CaseDirs,
        adapt_scene,
        keep_only_grasp,
        prepare_case,
        shared_grasp,
    )

    task, variant, *rest = spec.split(":")
    demo = int(rest[0]) if rest else 0
    shared = len(rest) > 1 and rest[1] == "I"
    root = work / (f"{task}_d{demo}_I" if shared else f"{task}_v{variant}")
    scene = root / "deploy_strep"
    if not (scene / "deployment.yaml").is_file():
        case = prepare_case(root, task, variant=int(variant), demo=demo, seed=0, reuse=None)
        grasp = shared_grasp(adapt_scene(case, "shared")) if shared else None
        scene = adapt_scene(case, "strep")
        if grasp is not None:
            keep_only_grasp(scene, grasp)
    else:
        case = CaseDirs(
            root=root, source=root / "source", deploy=root / "deploy", skill=root / "skill"
        )
    return case.skill, scene


def _digest(npz: Path) -> str:
    import numpy as np

    h = hashlib.sha256()
    with np.load(npz) as z:
        for k in sorted(z.files):
            h.update(k.encode())
            h.update(np.ascontiguousarray(z[k]).tobytes())
    return h.hexdigest()[:16]


def _compile(
    skill: Path, scene: Path, out: Path, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    from strep.bench.methods import EXECUTE_ANYWAY
    from strep.errors import PlanInfeasible, StrepError
    from strep.stages.compile import compile_skill

    opt = {**EXECUTE_ANYWAY, "candidate_workers": 1, **(extra or {})}
    settings = {"plots": False, "optimizer": opt}
    c0 = time.process_time()
    outcome = "ok"
    try:
        compile_skill(skill, scene, out, settings=settings, force=True)
    except (PlanInfeasible, StrepError) as exc:
        outcome = f"failed: {str(exc)[:100]}"
    cpu = time.process_time() - c0
    plan = json.loads((out / "plan.json").read_text())
    cands = [
        {
            "index": c["index"],
            "cpu_s": c.get("solve_cpu_s"),
            "iterations": c.get("iterations"),
            "feasible": bool(c.get("feasible")),
            "cost": c.get("selection_cost"),
            "variant": (c.get("variant") or {}).get("description"),
        }
        for c in plan.get("candidates", [])
        if c.get("optimized")
    ]
    errs = [
        p["position_error_m"]["max"]
        for p in plan.get("tracking") or []
        if p.get("motion") == "retain_video" and p["position_error_m"]["max"] is not None
    ]
    npz = out / "trajectory.npz"
    return {
        "outcome": outcome,
        "compile_cpu_s": cpu,
        "chosen": plan.get("chosen"),
        "max_pos_err_mm": 1000 * max(errs) if errs else None,
        "digest": _digest(npz) if npz.is_file() and outcome == "ok" else None,
        "candidates": cands,
    }


#: (module, function) pairs whose calls ``--split`` times (CPU s, calls); a function a
#: tree does not have is skipped, so two trees can be compared.
SPLIT = (
    ("strep.optimize.gripper_fit", "check_fit"),
    ("strep.optimize.select", "best_opening"),
    ("strep.optimize.select", "fits_any"),
    ("strep.plan.release_clearance", "check_fit"),
    ("strep.optimize.select", "search_variant"),
    ("strep.optimize.select", "turn_about_bar"),
    ("strep.optimize.scene_variants", "reach"),
    ("strep.optimize.select", "optimize_candidate"),
    ("strep.optimize.scene_variants", "optimize_candidate"),
)


def _install_split() -> dict[str, list[float]]:
    """Wrap the :data:`SPLIT` functions where they are called; returns {name: [s, n]}."""
    import importlib

    acc: dict[str, list[float]] = {}
    for mod_name, fn in SPLIT:
        mod = importlib.import_module(mod_name)
        inner = getattr(mod, fn, None)
        if inner is None:
            continue
        key = f"{mod_name.rsplit('.', 1)[-1]}.{fn}"
        acc[key] = [0.0, 0]

        def timed(*a: Any, _f: Any = inner, _k: str = key, **k: Any) -> Any:
            c0 = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                acc[_k][0] += time.process_time() - c0
                acc[_k][1] += 1

        setattr(mod, fn, timed)
    return acc


def _percentile(values: list[float], p: float) -> float:
    s = sorted(values)
    k = (len(s) - 1) * p / 100.0
    lo, hi = int(k), min(int(k) + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def report(data: dict[str, Any]) -> None:
    allc: list[float] = []
    for name, r in data["cases"].items():
        err = r["max_pos_err_mm"]
        print(
            f"{name}: {r['outcome']}, chosen {r['chosen']}, max pos. err "
            f"{'-' if err is None else f'{err:.3f}'} mm, digest {r['digest']}, "
            f"compile CPU {r['compile_cpu_s']:.2f} s"
        )
        for k, (sec, n) in (r.get("split") or {}).items():
            print(f"   {k}: {sec:.2f} s CPU in {int(n)} calls")
        for c in r["candidates"]:
            ms = 1000 * (c["cpu_s"] or 0.0)
            allc.append(ms)
            print(
                f"   cand {c['index']}: {ms:7.0f} ms CPU, {c['iterations']:>2} it., feasible "
                f"{c['feasible']}, cost {c['cost']}, {c['variant'] or ''}"
            )
    if allc:
        print(
            f"candidates {len(allc)}: p50 / p95 / max CPU ms {_percentile(allc, 50):.0f} / "
            f"{_percentile(allc, 95):.0f} / {max(allc):.0f}, sum {sum(allc) / 1000:.2f} s "
            f"(load average {os.getloadavg()[0]:.2f})"
        )


def compare(a: dict[str, Any], b: dict[str, Any]) -> None:
    for name in a["cases"]:
        ra, rb = a["cases"][name], b["cases"].get(name)
        if rb is None:
            continue
        same = ra["digest"] == rb["digest"]
        print(
            f"{name}: {ra['outcome'][:6]} / {rb['outcome'][:6]}, chosen {ra['chosen']} / "
            f"{rb['chosen']}, max pos. err mm {ra['max_pos_err_mm']} / {rb['max_pos_err_mm']}, "
            f"plan {'bit-identical' if same else 'differs'}, candidate CPU s "
            f"{sum(c['cpu_s'] or 0 for c in ra['candidates']):.2f} / "
            f"{sum(c['cpu_s'] or 0 for c in rb['candidates']):.2f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, help="prepared cases (kept, reused)")
    ap.add_argument("--case", action="append", default=None, help="task:variant")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--profile", type=Path, default=None, help="cProfile the compiles")
    ap.add_argument("--split", action="store_true", help="CPU s in the SPLIT functions")
    ap.add_argument("--compare", type=Path, nargs=2, default=None, help="two --json outputs")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="an optimizer setting for every compile, e.g. qp_solver='\"piqp\"'",
    )
    args = ap.parse_args()
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        compare(a, b)
        return
    if args.work is None:
        ap.error("--work is required")
    extra = {k: json.loads(v) for k, v in (a.split("=", 1) for a in args.set)}
    specs = args.case or list(CASES)
    args.work.mkdir(parents=True, exist_ok=True)
    prepared = {s: _prepare(args.work, s) for s in specs}
    split = _install_split() if args.split else None
    prof = cProfile.Profile() if args.profile else None
    data: dict[str, Any] = {"cases": {}, "settings": extra}
    for spec, (skill, scene) in prepared.items():
        out = args.work / f"out_{spec.replace(':', '_')}"
        if prof is not None:
            prof.enable()
        if split is not None:
            for v in split.values():
                v[:] = [0.0, 0]
        data["cases"][spec] = _compile(skill, scene, out, extra)
        if split is not None:
            data["cases"][spec]["split"] = {k: list(v) for k, v in split.items()}
        if prof is not None:
            prof.disable()
    if prof is not None:
        prof.dump_stats(str(args.profile))
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=1))
    report(data)


if __name__ == "__main__":
    main()
