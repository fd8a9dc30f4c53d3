"""The retain_video check of ``tests/compile/test_compile_e2e.py`` on one case, without the
test's session fixture (which compiles all 18 cases first).

Acquires the skill from the case's source scene, compiles it into a fresh copy of the
deployment scene (``strep compile --json``, as the test does), and prints per retain_video
phase the largest object position error against the reference and the samples off by more
than 5 mm where the reference is reachable by IK (the test's assertion).

    python benchmarks/compile_retain_case.py WORLD_DIR OUT [--task drawer_matching --variant 0]

WORLD_DIR holds the cached ``<task>_v<variant>`` cases of ``tests/compile/compile_support.py``
(e.g. ``.pytest_cache/d/strep-world-<key>``). Frames: world = robot base, metres.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

TOL_M = 0.005


def _reachable_far(
    z: np.lib.npyio.NpzFile, idx: np.ndarray, err: np.ndarray, full: bool, T_obj_tcp: np.ndarray
) -> list[tuple[int, float]]:
    from strep.optimize.ik import solve_ik
    from strep.optimize.robot import load_panda

    panda = load_panda()
    far = []
    for j in idx[err > TOL_M][::3]:
        T = np.array(z["object_reference"][j] if full else z["object_achieved"][j])
        T[:3, 3] = z["object_reference"][j][:3, 3]
        if solve_ik(panda, T @ T_obj_tcp, z["q"][j]).success:
            d = np.linalg.norm(z["object_achieved"][j][:3, 3] - z["object_reference"][j][:3, 3])
            far.append((int(j), round(float(d) * 1000, 2)))
    return far


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("world", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--task", default="drawer_matching")
    ap.add_argument("--variant", type=int, default=0)
    a = ap.parse_args()
    from strep.stages.acquire import acquire

    src = a.world / f"{a.task}_v0" / "source"
    dep = a.world / f"{a.task}_v{a.variant}" / "deploy"
    shutil.rmtree(a.out, ignore_errors=True)
    a.out.mkdir(parents=True)
    acquire(src, a.out / "skill", name=a.task)
    shutil.copytree(dep, a.out / "deploy")
    cmd = [sys.executable, "-c", "from strep.cli import main; main()", "compile"]
    cmd += [str(a.out / "skill"), str(a.out / "deploy"), "-o", str(a.out / "plan"), "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    print("exit", proc.returncode, proc.stderr[-500:])
    if proc.returncode != 0:
        return
    plan = json.loads((a.out / "plan" / "plan.json").read_text())
    z = np.load(a.out / "plan" / "trajectory.npz")
    g = int(z["grasp_index"])
    T_obj_tcp = np.linalg.inv(np.linalg.inv(z["tcp"][g]) @ z["object_achieved"][g])
    print("chosen candidate", plan["chosen"])
    for k, spec in enumerate(plan["reference"]["phases"]):
        if spec["motion"] != "retain_video":
            continue
        idx = np.flatnonzero(z["phase"] == k)
        ach, ref = z["object_achieved"][idx, :3, 3], z["object_reference"][idx, :3, 3]
        err = np.linalg.norm(ach - ref, axis=1)
        if k == 0 and err[0] > TOL_M:  # the test's catch-up rule for an offset start
            caught = np.flatnonzero(err <= TOL_M)
            idx, err = idx[caught[0] :], err[caught[0] :]
        far = _reachable_far(z, idx, err, spec["mode"] == "full_tracking", T_obj_tcp)
        print(f"{spec['name']}: largest error {err.max() * 1000:.2f} mm")
        print(f"  off by > 5 mm where reachable (sample, mm): {far[:12]}")


if __name__ == "__main__":
    main()
