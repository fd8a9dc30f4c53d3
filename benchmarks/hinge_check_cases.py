"""The deployment hinge check with the two registrations it can carry the source axis by.

    python benchmarks/hinge_check_cases.py bench WORK TASK     # the bench's I and II cases
    python benchmarks/hinge_check_cases.py kept CASE_DIR...    # kept cases (skill/, deploy/)

``bench`` prepares each case of protocols I (demos 0-4) and II (variants 1-5) of TASK at
the ``exact`` and ``moderate`` VLM levels as ``strep bench`` does (world case + acquire,
under WORK); ``kept`` takes case directories that hold ``skill/``, ``deploy/`` and
``truth.json`` (e.g. ``generalization_trials.py``'s ``OUT/work/G*``). For each: the
deployment replies as adapt gets them, the grounded axis, then
:func:`strep.motion.hinge_check.check_deployment_axis` with the source axis carried by
the registration of the hinged body (the target boxes: the check before issue 18) and by
the manipulated part's (the object frame's: the check now). One JSON line per case:
whether each corrects, the cue's angle to each carried direction, each one's and the
cue's angle to the world's true deployment hinge, and the angle between the two [deg].
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np


def _angle(a: Any, b: Any) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = abs(float(a @ b)) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return round(float(np.degrees(np.arccos(min(1.0, c)))), 2)


def check_case(root: Path, skill_dir: Path, deploy: Path) -> dict[str, Any]:
    """Both checks on one case (see the module docstring)."""
    from strep.geometry.target import Target
    from strep.grounding import deployment_object_frame, ground_deployment_target
    from strep.motion.diagnosis import phase_tolerances
    from strep.motion.hinge_check import check_deployment_axis
    from strep.optimize.settings import OptimizerSettings
    from strep.skill import load_skill
    from strep.stages import adapt as A
    from strep.vlm.session import VLMOptions, load_scene_input, resolve_instruction
    from strep.world import load_truth

    skill = load_skill(skill_dir, strict=True).skill
    src_reply = A.source_reply_of(skill_dir)
    src = load_scene_input(skill_dir / "source", role="skill source")
    dep = load_scene_input(deploy, role="deployment")
    opts = VLMOptions()
    text = resolve_instruction(None, dep, fallback=skill.instruction)
    reply = A._ask_replies(opts.client(deploy), opts, skill, text, dep, deploy).deploy.model
    s_cue, d_cue = src_reply.grounding, reply.grounding
    target = ground_deployment_target(src, s_cue.target, dep, d_cue.target, skill.geometry)
    part = deployment_object_frame(src, s_cue.manipulated, dep, d_cue.manipulated).registration
    assert part is not None
    body = A._hinged_body_registration(src, src_reply, dep, reply)
    with np.load(skill_dir / "trajectory.npz") as z:
        poses, points_obj = z["poses"], z["points_obj"]
    points = points_obj @ poses[0, :3, :3].T + poses[0, :3, 3]
    source = Target.from_model(skill.geometry, skill.source.target)
    tol = phase_tolerances(skill.phases, OptimizerSettings())[0]
    truth = load_truth(root)
    true_dep = truth.deploy.target_geometry.model_dump(exclude_none=True)["direction"]
    true_src = truth.source.target_geometry.model_dump(exclude_none=True)["direction"]
    out: dict[str, Any] = {
        "case": root.name,
        "cue_to_true": _angle(target.direction, true_dep),
        "source_axis_to_true": _angle(source.direction, true_src),
    }
    carried = {}
    for name, reg in (("body", body), ("part", part)):
        carried[name] = reg.T_dep_src[:3, :3] @ source.direction
        got = check_deployment_axis(target.direction, carried[name], poses, points, tol_pos_m=tol)
        out[name] = {
            "corrected": got.corrected,
            "cue_off": _angle(carried[name], target.direction),
            "to_true": _angle(carried[name], true_dep),
        }
    out["body_vs_part"] = _angle(carried["body"], carried["part"])
    return out


def _report(root: Path, skill_dir: Path, deploy: Path) -> None:
    try:
        row = check_case(root, skill_dir, deploy)
    except Exception as exc:  # a rejected reply or a failed registration: say which
        row = {"case": root.name, "error": f"{type(exc).__name__}: {str(exc)[:160]}"}
    print(json.dumps(row), flush=True)


def main() -> None:
    if len(sys.argv) < 3 or sys.argv[1] not in ("bench", "kept"):
        raise SystemExit(__doc__)
    if sys.argv[1] == "kept":
        for d in map(Path, sys.argv[2:]):
            _report(d, d / "skill", d / "deploy")
        return
    from strep.bench.methods import prepare_case
    from strep.bench.runner import protocol_jobs

    work, task = Path(sys.argv[2]), sys.argv[3]
    for level in ("exact", "moderate"):
        for job in protocol_jobs(("I", "II"), work, demos=5, variants=5, tasks=(task,)):
            root = work / f"{job.protocol}_d{job.demo}_v{job.variant}_{level}"
            try:
                case = prepare_case(
                    root,
                    task,
                    variant=job.variant,
                    demo=job.demo,
                    seed=job.seed,
                    reuse=None,
                    vlm_level=level,
                )
            except Exception as exc:
                print(
                    json.dumps({"case": root.name, "error": f"{type(exc).__name__}: {exc}"[:200]})
                )
                continue
            _report(root, case.skill, case.deploy)


if __name__ == "__main__":
    main()
