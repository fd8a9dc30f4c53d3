"""Compare two runs of benchmarks/registry_plans.sh: per task, plan.json without
timestamps, hashes and timings, with each run's output and source-tree paths replaced,
and trajectory.npz array by array (exact).

    python benchmarks/compare_plan_json.py BEFORE_OUT AFTER_OUT [BEFORE_TREE AFTER_TREE]
"""

import json
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

VOLATILE = re.compile(r"created|sha256|timings|seconds")


def norm(x: Any, roots: tuple[str, ...]) -> Any:
    if isinstance(x, dict):
        return {k: norm(v, roots) for k, v in x.items() if not VOLATILE.search(k)}
    if isinstance(x, list):
        return [norm(v, roots) for v in x]
    if isinstance(x, str):
        for i, root in enumerate(roots):
            x = x.replace(root, f"ROOT{i}")
    return x


def diffs(a: Any, b: Any, path: str = "") -> Iterator[str]:
    if type(a) is not type(b) or (isinstance(a, list) and len(a) != len(b)):
        yield path
    elif isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                yield f"{path}.{k}"
            else:
                yield from diffs(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            yield from diffs(x, y, f"{path}[{i}]")
    elif a != b:
        yield path


def plan_dir(root: Path, task: str) -> Path:
    d = root / task / "plan"
    return d if d.is_dir() else root / task / "plan.infeasible"


def main() -> None:
    a_out, b_out = Path(sys.argv[1]), Path(sys.argv[2])
    trees = sys.argv[3:5] if len(sys.argv) >= 5 else []
    a_roots = (str(a_out), *trees[:1])
    b_roots = (str(b_out), *trees[1:2])
    for task in sorted(p.name for p in a_out.iterdir() if p.is_dir()):
        pa, pb = plan_dir(a_out, task), plan_dir(b_out, task)
        ja = norm(json.loads((pa / "plan.json").read_text()), a_roots)
        jb = norm(json.loads((pb / "plan.json").read_text()), b_roots)
        d = list(diffs(ja, jb))
        traj = "absent"
        if (pa / "trajectory.npz").exists() and (pb / "trajectory.npz").exists():
            za, zb = np.load(pa / "trajectory.npz"), np.load(pb / "trajectory.npz")
            same = set(za.files) == set(zb.files)
            same = same and all(np.array_equal(za[k], zb[k]) for k in za.files)
            traj = "identical" if same else "DIFFERS"
        what = "identical" if not d else f"DIFFERS {d[:8]}"
        print(f"{task}: {pa.name}/plan.json {what}; trajectory.npz {traj}")


if __name__ == "__main__":
    main()
