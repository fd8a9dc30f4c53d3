"""How far the source reply's phase boundary is from the true one before and after the
check against the recovered motion (strep.vlm.consistency), at each VLM error level.

For every two-phase task and demonstration: the world case, its acquired skill (exact
oracle, so tau^s is the pipeline's own recovery from the synthetic flow), then DRAWS
boundary shifts of the level (strep.world.vlm_errors.shift_boundaries, seeded) and the
check on each. Prints per task and level: mean |error| in frames, the share within 2
frames of the truth, and the share the check made worse by more than one frame.

    python benchmarks/vlm_window_check.py --out /tmp/vlm-window-check --draws 200
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

TASKS = ("apple_placement", "bottle_placement", "bar_tapping", "table_wiping")


def main() -> None:
    from strep.skill.models import Phase
    from strep.stages.acquire import DEFAULT_KEYFRAMES, acquire
    from strep.vlm.consistency import check_phase_windows, keyframe_interval
    from strep.world import generate_case, load_truth
    from strep.world.vlm_errors import VLM_LEVELS, shift_boundaries

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("/tmp/vlm-window-check"))
    ap.add_argument("--draws", type=int, default=200)
    ap.add_argument("--demos", type=int, default=5)
    args = ap.parse_args()
    rows = []
    for task in TASKS:
        for demo in range(args.demos):
            root = args.out / f"{task}_d{demo}"
            if not (root / "skill" / "skill.yaml").is_file():
                generate_case(task, root / "case", demo=demo)
                acquire(root / "case" / "source", root / "skill", force=True)
            truth = load_truth(root / "case")
            with np.load(root / "skill" / "trajectory.npz") as z:
                T, fps = z["poses"], float(z["fps"])
            true_b = truth.phases[1].frames[0]
            n = len(T)
            from strep.skill import load_skill

            skill = load_skill(root / "skill").skill
            search = keyframe_interval(n, DEFAULT_KEYFRAMES)
            for level in ("mild", "moderate", "severe"):
                rng = np.random.default_rng(1000 * demo + len(level))
                for _ in range(args.draws):
                    w = shift_boundaries(
                        [list(p.frames) for p in skill.phases], VLM_LEVELS[level], rng, n
                    )
                    phases = [
                        Phase.model_validate({**p.model_dump(), "frames": f})
                        for p, f in zip(skill.phases, w, strict=True)
                    ]
                    after = check_phase_windows(phases, T, fps, search_frames=search)
                    e0 = abs(w[1][0] - true_b)
                    e1 = abs(after.phases[1].frames[0] - true_b)
                    rows.append((task, level, e0, e1))
    print(
        "| task | level | mean abs error before / after (frames) "
        "| within 2 frames before / after | made worse (> 1 frame) |"
    )
    print("| --- | --- | --- | --- | --- |")
    for task in (*TASKS, "all"):
        for level in ("mild", "moderate", "severe"):
            r = np.array([(a, b) for t, lv, a, b in rows if lv == level and task in (t, "all")])
            print(
                f"| {task} | {level} | {r[:, 0].mean():.1f} / {r[:, 1].mean():.1f} | "
                f"{(r[:, 0] <= 2).mean():.0%} / {(r[:, 1] <= 2).mean():.0%} | "
                f"{(r[:, 1] > r[:, 0] + 1).mean():.0%} |"
            )


if __name__ == "__main__":
    main()
