"""The bench's physics hook: every method's plan executed identically on the simulated Panda.

:func:`physical_trial` runs one method's ``trajectory.npz`` (whatever wrote it: our
compile, the NovaFlow-style compile or the Dream2Flow-style planner) in the case's
scene and returns a JSON-safe record for the bench's trial: success (the physical task
check and criteria, and the same robot checks as the kinematic trial), reasons,
metrics, and why it disagrees with the kinematic outcome.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from strep.world.truth import WorldTruth


def physical_trial(
    truth: WorldTruth,
    plan_dir: Path,
    *,
    kinematic_success: bool,
    robot_violations: list[str],
) -> dict[str, Any]:
    """Simulate ``plan_dir/trajectory.npz`` in ``truth``'s scene (see the module docstring)."""
    from strep.sim.run import load_plan, run_sim

    start = time.process_time()
    npz = Path(plan_dir) / "trajectory.npz"
    if not npz.is_file():
        return {
            "success": False,
            "reasons": ["no plan to execute"],
            "metrics": {},
            "disagreement": [],
            "cpu_s": 0.0,
        }
    try:
        result = run_sim(load_plan(npz), truth, source=str(npz))
    except Exception as exc:  # a simulation failure must not lose the kinematic trial
        return {
            "success": False,
            "reasons": [f"simulation error: {type(exc).__name__}: {exc}"],
            "metrics": {},
            "disagreement": [],
            "cpu_s": time.process_time() - start,
        }
    success = result.physical.success and not robot_violations
    reasons = list(result.physical.reasons) + list(robot_violations)
    disagreement: list[str] = []
    if success != kinematic_success:
        disagreement = (
            [f"physics: {r}" for r in result.physical.reasons]
            if kinematic_success
            else [f"kinematics: {r}" for r in result.kinematic.reasons]
        )
    return {
        "success": success,
        "reasons": reasons,
        "metrics": dict(result.physical.metrics),
        "disagreement": disagreement,
        "cpu_s": time.process_time() - start,
    }
