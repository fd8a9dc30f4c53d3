"""The scene-collision term's culling (``strep.optimize.scene_collision``): how much it
skips, that it changes nothing, and what it saves, on real compiles.

    .venv/bin/python benchmarks/scene_term_cull.py [--work DIR] [--tasks table_wiping ...]

Per task (the bundled bottle example, and generated ``microwave_opening`` /
``table_wiping`` at variant 2, seed 3, made in ``--work`` when missing), in one process:
a compile (adapt included, ``candidate_workers: 1``, no plots) while every call of the
term's ``evaluate`` is also evaluated exhaustively and compared bit for bit (active
residuals, gradients, positions, penetrations); then, the binding kept, the optimize
stage's CPU seconds with the culling on and off (``scene_collision.CULL``), the median
of ``--repeat`` recompiles each, and whether the two ``trajectory.npz`` are identical.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
from pathlib import Path

import numpy as np

import strep.optimize.scene_collision as sc
from strep.stages.compile import compile_skill

REPO = Path(__file__).resolve().parents[1]
SETTINGS = {"plots": False, "optimizer": {"candidate_workers": 1}}


def _case(work: Path, task: str) -> tuple[Path, Path]:
    """(skill dir, deploy scene) of a task, made once in ``work``."""
    from strep.stages.acquire import acquire
    from strep.world import generate_case

    if task == "bottle_placement":
        case = REPO / "examples" / "bottle_placement"
    else:
        case = work / f"case_{task}"
        if not (case / "truth.json").is_file():
            generate_case(task, case, variant=2, demo=0, seed=3)
    skill = work / f"skill_{task}"
    if not (skill / "skill.yaml").is_file():
        acquire(case / "source", skill, name=task, force=True)
    return skill, case / "deploy"


def _checked_compile(skill: Path, scene: Path, out: Path) -> dict[str, int]:
    """A compile with every evaluation cross-checked; counts of what was evaluated."""
    stats = {"calls": 0, "pairs": 0, "evaluated": 0, "active": 0, "mismatches": 0}
    original = sc.SceneClearance.evaluate

    def evaluate(self, kin, *, jacobian=True):  # type: ignore[no-untyped-def]
        full = self._sparse_gaps(kin, gradient=True, cull=False)
        cut = self._sparse_gaps(kin, gradient=True, cull=True)
        act, pa = full.elem > 0, full.point > 0
        same = (
            np.array_equal(act, cut.elem > 0)
            and np.array_equal(full.elem[act], cut.elem[act])
            and np.array_equal(full.elem_grad[full.slot[act]], cut.elem_grad[cut.slot[act]])
            and np.array_equal(full.elem_pos[full.slot[act]], cut.elem_pos[cut.slot[act]])
            and np.array_equal(pa, cut.point > 0)
            and np.array_equal(full.point[pa], cut.point[pa])
            and np.array_equal(full.point_grad[pa], cut.point_grad[pa])
            and all(
                np.array_equal(a, b)
                for a, b in zip(
                    self.penetrations(kin, cull=False),
                    self.penetrations(kin, cull=True),
                    strict=True,
                )
            )
        )
        stats["calls"] += 1
        stats["pairs"] += full.elem.size + full.point.size
        stats["evaluated"] += int((cut.slot >= 0).sum() + np.isfinite(cut.point).sum())
        stats["active"] += int(act.sum() + pa.sum())
        stats["mismatches"] += 0 if same else 1
        return original(self, kin, jacobian=jacobian)

    sc.SceneClearance.evaluate = evaluate  # type: ignore[method-assign]
    try:
        compile_skill(skill, scene, out, settings=SETTINGS, force=True)
    finally:
        sc.SceneClearance.evaluate = original  # type: ignore[method-assign]
    return stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--tasks", nargs="*", default=["bottle_placement", "microwave_opening", "table_wiping"]
    )
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="strep-cull-"))
    work.mkdir(parents=True, exist_ok=True)
    print(
        "| task | term calls | (knot, element) pairs evaluated | active | mismatches | "
        "optimize CPU s, cull on / off | trajectory.npz on = off |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for task in args.tasks:
        skill, deploy = _case(work, task)
        scene = work / f"scene_{task}"
        if scene.exists():
            shutil.rmtree(scene)
        shutil.copytree(deploy, scene, ignore=shutil.ignore_patterns("deployment.yaml"))
        stats = _checked_compile(skill, scene, work / f"out_{task}")
        cpu: dict[bool, list[float]] = {True: [], False: []}
        files: dict[bool, bytes] = {}
        for _ in range(args.repeat):
            for cull in (True, False):
                sc.CULL = cull
                out = work / f"out_{task}_{cull}"
                rep = compile_skill(skill, scene, out, settings=SETTINGS, force=True)
                cpu[cull].append(rep.cpu_timings["optimize"])
                files[cull] = (out / "trajectory.npz").read_bytes()
        sc.CULL = True
        share = stats["evaluated"] / max(stats["pairs"], 1)
        print(
            f"| {task} | {stats['calls']} | {stats['evaluated']} of {stats['pairs']} "
            f"({100 * share:.1f} %) | {stats['active']} | {stats['mismatches']} | "
            f"{statistics.median(cpu[True]):.2f} / {statistics.median(cpu[False]):.2f} | "
            f"{files[True] == files[False]} |"
        )


if __name__ == "__main__":
    main()
