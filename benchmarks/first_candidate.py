"""Each candidate's CPU over repeated in-process compiles: what the first one pays once.

    .venv/bin/python benchmarks/first_candidate.py SKILL SCENE [--repeat 3] [--out DIR]

Compiles SKILL into SCENE ``--repeat`` times in this one process (plots off,
``candidate_workers: 1``) and prints per compile each candidate's ``solve_cpu_s`` (ms)
and SQP iterations from ``plan.json``. A per-process cost paid inside a candidate shows
as a first compile whose candidate 0 is slower than in the later compiles. SCENE should
hold a binding (``deployment.yaml``), else the first compile adapts and writes one.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("skill")
    ap.add_argument("scene")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None, help="output directory (default: a temporary one)")
    args = ap.parse_args()
    from strep.stages.compile import compile_skill

    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="first_candidate-"))
    settings = {"plots": False, "optimizer": {"candidate_workers": 1}}
    for k in range(args.repeat):
        out = root / f"out{k}"
        compile_skill(args.skill, args.scene, out, settings=settings, force=True)
        plan = json.loads((out / "plan.json").read_text(encoding="utf-8"))
        row = [
            f"{c['index']}: {1000 * (c.get('solve_cpu_s') or 0):.0f} ms / {c.get('iterations')} it"
            for c in plan["candidates"]
            if c.get("optimized", True) and c.get("solve_cpu_s")
        ]
        print(f"compile {k}: " + ", ".join(row))


if __name__ == "__main__":
    main()
