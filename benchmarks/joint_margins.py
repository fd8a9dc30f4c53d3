"""Joint margins of the demo's plan (the bundled bottle example) under optimizer settings.

    python benchmarks/joint_margins.py WORK_DIR [LABEL=JSON ...]

Acquires examples/bottle_placement once into WORK_DIR (as ``strep demo``), then compiles
it once per LABEL with the given optimizer overrides (``base`` = the defaults) and prints
per phase the smallest margin of panda_joint7 to its limits (rad), the smallest margin of
any joint, the phase's position/orientation tracking error, the joint jerk of the task
phases at the control rate (third differences of trajectory.npz), feasibility, the chosen
grasp, the selection cost and the compile's CPU seconds (``time.process_time``, this
process; the candidates run in worker processes are not counted, so use -w 1 settings:
``"problem": {"candidate_workers": 1}`` is added to every run).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np


def _prepare(work: Path) -> tuple[Path, Path]:
    from strep.stages.acquire import acquire

    example = Path(__file__).resolve().parents[1] / "examples" / "bottle_placement"
    skill = work / "skill"
    if not (skill / "skill.yaml").is_file():
        acquire(example / "source", skill, name="bottle_placement")
    return skill, example / "deploy"


def _compile(skill: Path, deploy: Path, out: Path, optimizer: dict) -> tuple[dict, float]:
    from strep.errors import PlanInfeasible
    from strep.stages.compile import compile_skill

    scene = out.parent / f"{out.name}_scene"
    if scene.exists():
        shutil.rmtree(scene)
    shutil.copytree(deploy, scene)
    (scene / "deployment.yaml").unlink(missing_ok=True)
    settings = {"plots": False, "record_timings": False, "optimizer": optimizer}
    c0 = time.process_time()
    with contextlib.suppress(PlanInfeasible):
        compile_skill(skill, scene, out, settings=settings, force=True)
    return json.loads((out / "plan.json").read_text()), time.process_time() - c0


def _report(label: str, plan: dict, out: Path, cpu: float) -> None:
    from strep.optimize.robot import load_panda

    panda = load_panda()
    line = f"{label}: feasible {plan['feasible']}, cpu {cpu:.1f} s"
    if not (out / "trajectory.npz").is_file():
        print(line)
        return
    z = np.load(out / "trajectory.npz")
    q, phase = z["q"], z["phase"]
    margin = np.minimum(q - panda.q_lower, panda.q_upper - q)  # (N, 7) rad
    chosen = plan["candidates"][plan["chosen"]]
    line += f", grasp {plan['chosen']}, selection cost {chosen['selection_cost']:.5f}"
    print(line)
    for k, spec in enumerate(plan["reference"]["phases"]):
        sel = phase == k
        pt = chosen["phase_tracking"][spec["name"]]
        ori = pt["orientation_max_deg"]
        print(
            f"  {spec['name']:>10}: joint7 margin min {margin[sel, 6].min():.3f} rad, any "
            f"joint {margin[sel].min():.3f} rad (joint {int(np.argmin(margin[sel].min(0))) + 1}); "
            f"tracking max {pt['position_max_m'] * 1000:.2f} mm"
            + (f", {ori:.2f} deg" if ori is not None else "")
        )
    dt = float(np.median(np.diff(z["t"])))
    jerk = np.abs(np.diff(q, 3, axis=0)) / dt**3  # (N-3, 7) rad/s^3 at the control rate
    task = (phase[3:] >= 0) & (phase[:-3] >= 0)
    print(
        f"  whole plan: joint7 margin min {margin[:, 6].min():.3f} rad; task-phase jerk "
        f"max {jerk[task].max():.1f}, rms {np.sqrt(np.mean(jerk[task] ** 2)):.2f} rad/s^3"
    )


def main(argv: list[str]) -> None:
    work = Path(argv[0])
    work.mkdir(parents=True, exist_ok=True)
    runs = [a.split("=", 1) for a in argv[1:]] or [["base", "{}"]]
    skill, deploy = _prepare(work)
    for label, text in runs:
        optimizer = {"problem": {"candidate_workers": 1}, **json.loads(text)}
        out = work / label
        plan, cpu = _compile(skill, deploy, out, optimizer)
        _report(label, plan, out, cpu)


if __name__ == "__main__":
    main(sys.argv[1:])
