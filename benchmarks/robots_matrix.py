"""Task x robot matrix: does each of the paper's six tasks compile on each shipped arm,
does the plan pass that arm's robot checks, and does it do the task?

For every task one world case (deployment variant 1, demonstration 0, seed 0) is made and
its skill acquired; arms whose world differs (``strep world --robot``: the SO-101's scaled
world, the UR5's objects sized to its jaws, the xArm7's layouts moved into its reach) get
their own case. Each
(task, robot) is compiled with the default settings (as ``strep compile --robot R``), then
checked by :func:`strep.bench.robot_checks.check_robot` with that robot's description
(joint limits, velocity limits, exact-mesh self-collision, table) and by the bench's task
check (``strep.bench.checks``). Prints a markdown table and writes it as JSON.

Run:  .venv/bin/python benchmarks/robots_matrix.py [-o DIR] [--robots panda,ur5,...]
      [--tasks bottle_placement,...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np


def _case(root: Path, task: str, robot: str) -> tuple[Path, Path]:
    """(skill dir, deployment scene) of the task's case for ``robot``'s world."""
    from strep.stages.acquire import acquire
    from strep.world import generate_case

    case = root / f"{task}_{robot}"
    if not (case / "skill" / "skill.yaml").is_file():  # the arm's own world (strep world --robot)
        generate_case(task, case, variant=1, demo=0, seed=0, robot=robot)
        acquire(case / "source", case / "skill", force=True)
    return case / "skill", case / "deploy"


def _cpu() -> float:
    """CPU seconds of this process and its finished children (forked candidate workers)."""
    import resource

    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def run_one(root: Path, task: str, robot: str) -> dict[str, Any]:
    from strep.bench.checks import check_task, execution_from_npz
    from strep.bench.robot_checks import check_robot
    from strep.errors import PlanInfeasible, StrepError
    from strep.stages.compile import compile_skill
    from strep.world import load_truth

    skill, deploy = _case(root, task, robot)
    out = root / "out" / f"{task}_{robot}"
    row: dict[str, Any] = {"task": task, "robot": robot}
    t0 = _cpu()
    try:
        compile_skill(skill, deploy, out, settings={"robot": robot, "plots": False}, force=True)
        row["compiled"] = True
    except PlanInfeasible as exc:
        row.update(compiled=False, reason=str(exc).split(": ", 1)[-1][:300])
    except StrepError as exc:
        row.update(compiled=False, reason=f"error: {exc}"[:300])
    row["cpu_s"] = round(_cpu() - t0, 1)
    if row["compiled"]:
        ex = execution_from_npz(np.load(out / "trajectory.npz"))
        rc = check_robot(ex.t, ex.q, robot=robot)
        truth = load_truth(deploy.parent)
        # the task checks' tolerances are absolute (cm): not applied to a scaled world
        task_ok = check_task(truth, ex) if "world_scale" not in truth.axes else None
        row.update(
            robot_checks=rc.ok,
            robot_violations=rc.violations,
            min_link_height_m=round(rc.min_link_height_m, 4),
            max_velocity_ratio=round(rc.max_velocity_ratio, 3),
            task_check=task_ok.success if task_ok is not None else None,
            task_reasons=task_ok.reasons if task_ok is not None else [],
        )
    return row


def main() -> None:
    from strep.robots import shipped_robots
    from strep.world import TASKS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", type=Path, default=Path("robots_matrix_out"))
    ap.add_argument("--robots", default=",".join(["panda", "ur5", "xarm7", "so101"]))
    ap.add_argument("--tasks", default=",".join(TASKS))
    args = ap.parse_args()
    robots = [r for r in args.robots.split(",") if r]
    unknown = sorted(set(robots) - set(shipped_robots()))
    if unknown:
        raise SystemExit(f"unknown robots {unknown}")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for task in [t for t in args.tasks.split(",") if t]:
        for robot in robots:
            row = run_one(args.out, task, robot)
            rows.append(row)
            print(json.dumps(row), flush=True)
    (args.out / "matrix.json").write_text(json.dumps(rows, indent=2), encoding="utf-8")
    print("\n| task | robot | compiled | robot checks | task check | CPU s | reason |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        checks = "" if not r["compiled"] else ("pass" if r["robot_checks"] else "FAIL")
        task_ok = (
            ""
            if not r["compiled"]
            else "n/a"
            if r["task_check"] is None
            else ("pass" if r["task_check"] else "fail")
        )
        why = r.get("reason") or "; ".join(
            r.get("robot_violations", []) + r.get("task_reasons", [])
        )
        print(
            f"| {r['task']} | {r['robot']} | {'yes' if r['compiled'] else 'no'} | {checks} | "
            f"{task_ok} | {r['cpu_s']} | {why[:160]} |"
        )


if __name__ == "__main__":
    main()
