"""Ill-posed opening cues injected into the world's protocol-II cases: which grasp is
chosen?

For every task and deployment variant (demo 0, seed 0), and for every proposal k with a
pixel opening cue, the cue of proposal k is replaced by two pixels 4 px apart around the
anchor, in the original cue's image direction (the issue's case: right or wrong only by
luck under 2 px pointing noise), or with ``--turned`` that direction turned by 90 deg (a
VLM pointing along the part instead of across it). The deployment is compiled once; the
old rule (lowest selection cost among the feasible candidates) is read from the same
``plan.json`` (the optimization of each candidate is the same under both rules), the new
one is the plan's ``chosen``. Reported per task: scenarios, how often each rule chose an
ill-posed candidate, and the chosen candidate's opening direction against the world's
truth for its proposal (folded to [0, 90] deg).

    python tests/optimize/eval_grasp_posedness.py --out DIR [--turned] [--tasks ...]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
from pathlib import Path

import numpy as np


def _opening_error_deg(pose: dict, truth_pose: dict) -> float:
    from strep.geometry.target import pose_to_matrix
    from strep.skill.models import Pose

    y = pose_to_matrix(Pose.model_validate(pose))[:3, 1]
    y_true = pose_to_matrix(Pose.model_validate(truth_pose))[:3, 1]
    return float(np.degrees(np.arccos(min(1.0, abs(float(y @ y_true))))))


def run(
    out: Path, tasks: list[str], variants: list[int], *, turned: bool
) -> dict[str, dict[str, float]]:
    from strep.errors import PlanInfeasible
    from strep.stages.acquire import acquire
    from strep.stages.compile import compile_skill
    from strep.world import generate_case

    rows: dict[str, list[dict]] = {}
    for task in tasks:
        for v in variants:
            case = out / f"{task}_v{v}"
            generate_case(task, case, variant=v, demo=0, seed=0)
            acquire(case / "source", case / "skill")
            truth = json.loads((case / "truth.json").read_text())
            reply = json.loads((case / "deploy" / "vlm" / "grasps.json").read_text())
            for k, prop in enumerate(reply["proposals"]):
                if prop["opening"]["cue"] != "pixels":
                    continue
                scene = case / f"deploy_ill{k}"
                shutil.copytree(
                    case / "deploy", scene, ignore=shutil.ignore_patterns("deployment.yaml")
                )
                (px0, py0), (px1, py1) = prop["opening"]["pixels"]
                d = np.array([px1 - px0, py1 - py0], float)
                d = d / max(np.linalg.norm(d), 1e-9)
                if turned:
                    d = np.array([-d[1], d[0]])  # turned 90 deg in the image
                a = np.array(prop["anchor"], float)
                ill = json.loads(json.dumps(reply))
                ill["proposals"][k]["opening"]["pixels"] = [
                    np.rint(a - 2 * d).astype(int).tolist(),
                    np.rint(a + 2 * d).astype(int).tolist(),
                ]
                (scene / "vlm" / "grasps.json").write_text(json.dumps(ill))
                with contextlib.suppress(PlanInfeasible):
                    compile_skill(
                        case / "skill",
                        scene,
                        case / f"plan_ill{k}",
                        force=True,
                        settings={"plots": False},
                    )
                plan = json.loads((case / f"plan_ill{k}" / "plan.json").read_text())
                cands = plan["candidates"]
                feas = [c for c in cands if c["feasible"]]
                old = min(feas, key=lambda c: c["selection_cost"]) if feas else None
                new = cands[plan["chosen"]] if plan["chosen"] is not None else None
                row = {"case": case.name, "ill_proposal": k}
                for name, c in (("old", old), ("new", new)):
                    if c is None:
                        row[name] = None
                        continue
                    t = truth["grasps"][c["proposal"]]["tcp"]
                    pose = c.get("T_world_tcp_grasp")
                    if pose is not None:
                        from strep.geometry.target import matrix_to_pose

                        pose = matrix_to_pose(np.array(pose)).model_dump()
                    else:
                        pose = c["pose"]
                    unc = c.get("uncertainty") or {}
                    row[name] = {
                        "index": c["index"],
                        "ill_posed": bool(unc.get("ill_posed")),
                        "opening_error_deg": _opening_error_deg(pose, t),
                    }
                rows.setdefault(task, []).append(row)
                print(json.dumps(row))
    summary: dict[str, dict[str, float]] = {}
    for task, rs in rows.items():
        s: dict[str, float] = {"scenarios": len(rs)}
        for name in ("old", "new"):
            got = [r[name] for r in rs if r[name] is not None]
            s[f"{name}_ill_posed"] = sum(g["ill_posed"] for g in got)
            s[f"{name}_opening_err_max_deg"] = max((g["opening_error_deg"] for g in got), default=0)
            s[f"{name}_across_15deg"] = sum(g["opening_error_deg"] > 15 for g in got)
        summary[task] = s
    (out / "summary.json").write_text(json.dumps({"rows": rows, "summary": summary}, indent=1))
    return summary


def main() -> None:
    from strep.world import TASKS

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--tasks", nargs="*", default=list(TASKS))
    ap.add_argument("--variants", nargs="*", type=int, default=[1, 2, 3, 4, 5])
    ap.add_argument(
        "--turned", action="store_true", help="the short cue turned 90 deg (else: shortened)"
    )
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    summary = run(args.out, args.tasks, args.variants, turned=args.turned)
    print(
        "| task | scenarios | old: ill-posed chosen | new: ill-posed chosen "
        "| old: jaws > 15 deg off | new: jaws > 15 deg off |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for task, s in summary.items():
        print(
            f"| {task} | {s['scenarios']} | {s['old_ill_posed']} | {s['new_ill_posed']} | "
            f"{s['old_across_15deg']} | {s['new_across_15deg']} |"
        )


if __name__ == "__main__":
    main()
