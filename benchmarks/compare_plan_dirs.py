"""Compare two directories of compiled plans (benchmarks/terms_plans.sh): per task, is
trajectory.npz byte-identical, the largest difference over its arrays, feasibility.

    python benchmarks/compare_plan_dirs.py BEFORE_DIR AFTER_DIR
"""

import filecmp
import json
import pathlib
import sys

import numpy as np

TASKS = (
    "apple_placement",
    "bar_tapping",
    "bottle_placement",
    "drawer_matching",
    "microwave_opening",
    "table_wiping",
)


def _max_diff(a: np.lib.npyio.NpzFile, b: np.lib.npyio.NpzFile) -> float:
    out = 0.0
    for k in a.files:
        x, y = a[k], b[k]
        if x.shape == y.shape and x.dtype.kind == "f":
            out = max(out, float(np.max(np.abs(x - y))) if x.size else 0.0)
        elif not np.array_equal(x, y):
            return float("inf")  # a different length or integer content
    return out


def main(before: pathlib.Path, after: pathlib.Path) -> None:
    for t in TASKS:
        a, b = before / t, after / t
        line = [t]
        fa, fb = a / "trajectory.npz", b / "trajectory.npz"
        if fa.exists() and fb.exists():
            same = filecmp.cmp(fa, fb, shallow=False)
            d = _max_diff(np.load(fa), np.load(fb))
            line.append(
                f"trajectory.npz {'byte-identical' if same else 'differs'}; max|diff| {d:.3g}"
            )
        else:
            line.append(f"trajectory.npz present: {fa.exists()} / {fb.exists()}")
        pa = json.loads((a / "plan.json").read_text())
        pb = json.loads((b / "plan.json").read_text())
        line.append(f"feasible {pa.get('feasible')} / {pb.get('feasible')}")
        print("; ".join(line))


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]))
