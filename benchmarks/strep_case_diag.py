"""Where one strep failure of the bench comes from: grounding, reference or the optimizer.

One bench case (``-p II -t drawer_matching --variant 2``, or protocol I with ``--demo``),
the pipeline as the bench runs it (acquire, adapt with our grasp grounding, compile with
the tracking acceptance lifted), and the same compile offering one grasp candidate at a
time (``--each-candidate``). For every compile it prints the task check twice:

- on the **reference** (``trajectory.npz`` ``object_reference``: what the transfer asked
  the robot to do; a failure here is the grounding's or the transfer's),
- on the **achieved** object motion (``object_achieved``: what the optimizer made of it; a
  failure only here is the optimizer's),

with the chosen candidate, its selection cost, the smallest joint margin over the held
motion and its joint. First, the grounded target axis (Gamma_g, ``axis`` geometry) of the
source (``skill.yaml``) and the deployment (``deployment.yaml``) against the truth:
direction error (deg) and the origin's distance from the true axis line (mm).

    .venv/bin/python benchmarks/strep_case_diag.py -p II -t microwave_opening --variant 2 \
        --each-candidate [--skill-ablation orientation-free]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def _axis_error(est: dict, true: dict) -> str:
    if not est.get("direction") or not true.get("direction"):
        return "no axis"
    a, b = np.asarray(est["direction"], float), np.asarray(true["direction"], float)
    ang = np.degrees(np.arccos(np.clip(abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    d = np.asarray(est["origin"], float) - np.asarray(true["origin"], float)
    b = b / np.linalg.norm(b)
    off = np.linalg.norm(d - (d @ b) * b)
    return f"direction {ang:.2f} deg off, origin {off * 1000:.1f} mm from the true axis"


def reach_chain(out: Path, n_random: int = 40) -> str:
    """How far the reference's TCP path is continuously reachable from each IK branch of
    the plan's grasp pose: damped-least-squares IK sample to sample (every 2nd sample of
    the held motion, a step over 0.3 rad counts as a break), from every distinct solution
    of the grasp pose over the default seeds and ``n_random`` random ones."""
    from strep.optimize.ik import default_seeds, solve_ik
    from strep.optimize.robot import load_panda, tcp_pose

    panda = load_panda()
    z = np.load(out / "trajectory.npz")
    q, ref, ach = z["q"], z["object_reference"], z["object_achieved"]
    g, r = int(z["grasp_index"]), int(z["release_index"])
    T_obj_tcp = np.linalg.inv(np.linalg.inv(tcp_pose(panda, q[g])) @ ach[g])
    lo, hi = panda.q_lower, panda.q_upper
    rng = np.random.default_rng(0)
    seeds = list(default_seeds(panda)) + [lo + (hi - lo) * rng.random(7) for _ in range(n_random)]
    branches: list[np.ndarray] = []
    best = (g, 0, 0.0)
    for seed in seeds:
        res = solve_ik(panda, ref[g] @ T_obj_tcp, seed, max_iters=300)
        if not res.success or any(np.abs(res.q - b).max() < 0.05 for b in branches):
            continue
        branches.append(res.q)
        prev, last = res.q, g
        for i in range(g, r + 1, 2):
            step = solve_ik(panda, ref[i] @ T_obj_tcp, prev, max_iters=300)
            if not step.success or np.abs(step.q - prev).max() > 0.3:
                break
            prev, last = step.q, i
        margin = np.minimum(prev - lo, hi - prev)
        if last > best[0]:
            best = (last, int(margin.argmin()) + 1, float(margin.min()))
    frac = (best[0] - g) / max(r - g, 1)
    end = (
        "the whole held motion"
        if best[0] >= r - 1
        else (
            f"{frac:.0%} of the held motion (t = {z['t'][best[0]]:.2f} s of "
            f"{z['t'][g]:.2f}-{z['t'][r]:.2f} s), joint {best[1]} nearest its limit "
            f"there ({best[2]:.3f} rad)"
        )
    )
    return f"reference reachable continuously from the best of {len(branches)} IK branches: {end}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-p", "--protocol", default="II", choices=("I", "II"))
    ap.add_argument("-t", "--task", required=True)
    ap.add_argument("--demo", type=int, default=0)
    ap.add_argument("--variant", type=int, default=None)
    ap.add_argument("--tracker", default="dense")
    ap.add_argument(
        "--flow",
        default="synthetic",
        choices=("synthetic", "tracked"),
        help="the source flow: the world's tracker model or the classical tracker (docs/track.md)",
    )
    ap.add_argument("--skill-ablation", default=None)
    ap.add_argument("--each-candidate", action="store_true")
    ap.add_argument("--reach", action="store_true", help="also the reference's IK reach")
    ap.add_argument(
        "--opt",
        action="append",
        default=[],
        help="an optimizer setting KEY=VALUE on top of the bench's (e.g. scene_collision=false)",
    )
    ap.add_argument("--work", type=Path, default=Path("/tmp/strep_case_diag"))
    args = ap.parse_args()

    from strep.bench import methods as M
    from strep.bench.checks import Execution, check_task, execution_from_npz
    from strep.bench.robot_checks import joint_margin_metrics
    from strep.skill import load_binding, load_skill
    from strep.world import load_truth

    for item in args.opt:
        key, _, value = item.partition("=")
        M.EXECUTE_ANYWAY[key] = json.loads(value)
    variant = args.variant if args.variant is not None else (0 if args.protocol == "I" else 1)
    root = args.work / f"{args.protocol}_{args.task}_d{args.demo}_v{variant}"
    case = M.prepare_case(
        root,
        args.task,
        variant=variant,
        demo=args.demo,
        seed=0,
        reuse=None,
        tracker=args.tracker,
        flow=args.flow,
    )
    truth = load_truth(root)
    skill = load_skill(case.skill / "skill.yaml").skill
    scene = M.adapt_scene(case, "diag")
    binding = load_binding(scene)
    src_true = truth.source.target_geometry.model_dump(exclude_none=True)
    dep_true = truth.deploy.target_geometry.model_dump(exclude_none=True)
    print(
        f"{root.name} (optimizer {M.EXECUTE_ANYWAY}): phases "
        + ", ".join(f"{p.name} {p.frames}" for p in skill.phases)
    )
    print(" source axis:", _axis_error(skill.source.target.model_dump(exclude_none=True), src_true))
    print(" deploy axis:", _axis_error(binding.target.model_dump(exclude_none=True), dep_true))
    usable = [i for i, c in enumerate(binding.grasp_candidates) if c.feasible and c.pose]
    offers: list[tuple[str, tuple[int, ...] | None]] = [("own selection", None)]
    if args.each_candidate:
        offers += [(f"only candidate {i}", (i,)) for i in usable]
    print("| offered | chosen | selection cost | reference | achieved | held joint margin |")
    print("| --- | --- | --- | --- | --- | --- |")
    for label, grasp in offers:
        out = root / f"out_{'own' if grasp is None else grasp[0]}"
        start = time.process_time()
        try:
            if args.skill_ablation:
                ex = M.run_skill_variant(case, out, args.skill_ablation, grasp=grasp)
            else:
                ex = M.run_strep(case, out, grasp=grasp)
        except M.MethodFailed as exc:
            print(f"| {label} | no plan | | {str(exc)[:160]} | | |")
            continue
        cpu = time.process_time() - start
        data = np.load(out / "trajectory.npz")
        ref = execution_from_npz(data)
        ref = Execution(
            ref.t,
            ref.q,
            np.asarray(data["object_reference"], float),
            ref.grasp_index,
            ref.release_index,
            ref.phase,
        )
        on_ref, on_ach = check_task(truth, ref), check_task(truth, ex)
        margins = joint_margin_metrics(ex.q, ex.grasp_index, ex.release_index)
        plan = json.loads((out / "plan.json").read_text(encoding="utf-8"))
        chosen = plan.get("chosen")
        cost = next(
            (c.get("selection_cost") for c in plan["candidates"] if c["index"] == chosen), None
        )

        def verdict(o):  # type: ignore[no-untyped-def]
            keys = [k for k in o.metrics if k.endswith(("_m", "_deg")) and "required" not in k]
            vals = ", ".join(
                f"{k} {o.metrics[k] * 1000:.1f}" if k.endswith("_m") else f"{k} {o.metrics[k]:.1f}"
                for k in keys
            )
            return ("pass" if o.success else "FAIL") + f" ({vals})"

        print(
            f"| {label} | {chosen} | {cost:.3f} | {verdict(on_ref)} | {verdict(on_ach)} | "
            f"{margins['min_joint_margin_held_rad']:.3f} rad, joint "
            f"{margins['min_joint_margin_held_joint']:.0f} | ({cpu:.0f} CPU-s)",
            flush=True,
        )
        if args.reach:
            print(f"|   | {reach_chain(out)} |", flush=True)


if __name__ == "__main__":
    main()
