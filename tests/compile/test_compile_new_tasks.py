"""The world's new tasks end to end: generate, ``strep acquire``, ``strep compile`` (which
adapts the fresh deployment scene), then execute the plan against the task's check.

Real subprocesses, two at a time, on a moved deployment configuration (variant 1);
world cases are cached like the six tasks' (``compile_support.world_case``). Marked
``slow`` (about a minute of CPU): deselect with ``-m "not slow"``.
"""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from compile_support import run_strep, world_case

from strep.world import NEW_TASKS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def new_plans(world_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    root = tmp_path_factory.mktemp("new_tasks")

    def one(task: str) -> dict:
        case = world_case(world_dir, task, 1)
        skill, out = root / f"{task}_skill", root / f"{task}_out"
        acq = run_strep("acquire", str(case / "source"), "-o", str(skill))
        scene = root / f"{task}_deploy"
        import shutil

        shutil.copytree(case / "deploy", scene)
        comp = run_strep("compile", str(skill), str(scene), "-o", str(out), "--json", "--no-plots")
        return {"case": case, "acquire": acq, "compile": comp, "out": out, "scene": scene}

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(NEW_TASKS, pool.map(one, NEW_TASKS), strict=True))


@pytest.mark.parametrize("task", NEW_TASKS)
def test_new_task_acquires_adapts_compiles_and_succeeds(new_plans: dict, task: str) -> None:
    from strep.bench.checks import check_task, execution_from_npz
    from strep.bench.robot_checks import check_robot
    from strep.world import load_truth

    r = new_plans[task]
    assert r["acquire"].returncode == 0, r["acquire"].stderr[-2000:]
    assert r["compile"].returncode == 0, r["compile"].stderr[-2000:]
    summary = json.loads(r["compile"].stdout)
    assert summary["status"] == "ok"
    plan = json.loads((r["out"] / "plan.json").read_text())
    assert plan["scene"]["adapted"] is True and (r["out"] / "deployment.yaml").is_file()
    assert not (r["scene"] / "deployment.yaml").exists()  # compile never writes the scene
    assert plan["plan"]["limits"]["within_limits"] is True
    ex = execution_from_npz(np.load(r["out"] / "trajectory.npz"))
    outcome = check_task(load_truth(r["case"]), ex)
    assert outcome.success, (outcome.reasons, outcome.metrics)
    assert check_robot(ex.t, ex.q).ok
