"""Where a placement's settle distance comes from: the release pose, its orientation, the settling.

    python placement_release.py make OUT PROTOCOL TASK DEMO VARIANT
        one bench case (strep only, the bench's own preparation and judging), its case
        and plan kept under OUT/<case name>/ (run it with PYTHONPATH on the tree to measure)
    python placement_release.py analyse DIR [OTHER_DIR]
        per kept case: the settled distance as run, the body at the planned release, and
        settle-only ablations: the release orientation replaced by the reference's, by
        the grasp-time one, or turned about world z to the reference's heading; the
        demonstration's own placement offset; with OTHER_DIR (the same cases from another
        tree) that tree's distance and this tree's release position with its orientation.
    python placement_release.py solves DIR...
        per directory of kept cases: successes, median settle distance (all / apples /
        bottles), and the candidates' SQP iterations and CPU ms (trial info).

Frames: world = Panda base, m; distances are xy from the plate centre, mm.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def make(out: Path, protocol: str, task: str, demo: int, variant: int) -> None:
    from strep.bench.runner import Arm, CaseJob, _prepare_job_case, _run_arm

    job = CaseJob(protocol, task, demo, variant, None, ("strep",), protocol == "I", str(out))
    root = out / job.name
    root.mkdir(parents=True, exist_ok=True)
    vlm: dict = {"level": "exact", "injected": []}
    prepared = _prepare_job_case(job, root, vlm)
    # optional optimizer settings (nested JSON) in STREP_SETTLE_OPTIMIZER, e.g. a beta_free
    opt = tuple(json.loads(os.environ.get("STREP_SETTLE_OPTIMIZER", "{}")).items())
    arm = Arm("strep", None, job.twin, True, optimizer=opt)
    trial = _run_arm(job, arm, prepared, root, {}, vlm)
    rec = {"name": job.name, "success": trial.success, "metrics": trial.metrics, "info": trial.info}
    (root / "trial.json").write_text(json.dumps(rec, indent=1, default=str))
    d = trial.metrics.get("distance_to_center_m", float("nan")) * 1e3
    print(job.name, trial.success, f"{d:.2f}", trial.info.get("twin"))


def _release(root: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(achieved, reference, grasp-time) object poses at the release sample."""
    d = np.load(root / "out_strep/trajectory.npz")
    r = int(d["release_index"])
    return (
        d["object_achieved"][r],
        d["object_reference"][r],
        d["object_achieved"][int(d["grasp_index"])],
    )


def _settled_mm(truth, T_obj: np.ndarray, R_obj: np.ndarray) -> tuple[float, float]:
    """(release, settled) distance of the body released at T_obj's position with R_obj."""
    from strep.bench.checks import _body_from_obj, _on_support
    from strep.bench.physics import settle

    T = np.eye(4)
    T[:3, :3] = R_obj[:3, :3]
    T[:3, 3] = T_obj[:3, 3]
    Tb = T @ _body_from_obj(truth)
    s = truth.deploy.success
    rest = settle(truth, truth.deploy.manipulated, Tb).T_world_body
    at = _on_support(truth, Tb, s["plate_center"], s["plate_radius"])[1]
    return at * 1e3, _on_support(truth, rest, s["plate_center"], s["plate_radius"])[1] * 1e3


def _heading_of(A: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """A's rotation turned about world z so that its x axis heads as ref's."""
    dyaw = np.arctan2(ref[1, 0], ref[0, 0]) - np.arctan2(A[1, 0], A[0, 0])
    return Rotation.from_euler("z", dyaw).as_matrix() @ A[:3, :3]


def _row(case: Path, other: Path | None) -> list[float]:
    from strep.bench.checks import _body_from_obj
    from strep.world import load_truth

    truth = load_truth(case)
    A, ref, grasp = _release(case)
    release, run = _settled_mm(truth, A, A)
    body = truth.body_trajectory_array()[truth.release_frame]
    demo = np.linalg.norm(body[:2, 3] - np.asarray(truth.source.success["plate_center"][:2]))
    row = [
        run,
        release,
        _settled_mm(truth, A, ref)[1],
        _settled_mm(truth, A, grasp)[1],
        _settled_mm(truth, A, _heading_of(A, ref))[1],
        demo * 1e3,
        float(np.degrees(Rotation.from_matrix(ref[:3, :3].T @ A[:3, :3]).magnitude())),
        float(np.linalg.norm(_body_from_obj(truth)[:3, 3]) * 1e3),
    ]
    if other is not None:
        Ao, _, _ = _release(other / case.name)
        row += [_settled_mm(truth, Ao, Ao)[1], _settled_mm(truth, A, Ao)[1]]
    return row


def analyse(root: Path, other: Path | None) -> None:
    cols = ["run", "release", "ref_rot", "grasp_rot", "ref_head", "demo", "angle", "|t_ob|"]
    if other is not None:
        cols += ["other", "rot_other"]
    print(f"{'case':28s}" + "".join(f"{c:>10s}" for c in cols))
    rows = []
    for case in sorted(p for p in root.iterdir() if (p / "out_strep/trajectory.npz").exists()):
        if other is not None and not (other / case.name / "out_strep/trajectory.npz").exists():
            continue
        rows.append(_row(case, other))
        print(f"{case.name:28s}" + "".join(f"{v:10.1f}" for v in rows[-1]))
    print(f"{'median':28s}" + "".join(f"{v:10.1f}" for v in np.median(np.array(rows), 0)))


def solves(dirs: list[Path]) -> None:
    for d in dirs:
        trials = [json.loads(f.read_text()) for f in sorted(d.glob("*/trial.json"))]
        cands = [c for t in trials for c in t["info"].get("candidate_solves", [])]
        cpu = np.array([c["cpu_s"] * 1e3 for c in cands])
        it = np.array([c["iterations"] for c in cands])
        dist = {
            k: np.median(
                [t["metrics"]["distance_to_center_m"] * 1e3 for t in trials if k in t["name"]]
            )
            for k in ("placement", "apple", "bottle")
        }
        print(
            f"{d}: {sum(t['success'] for t in trials)}/{len(trials)} succeed; median mm "
            f"all/apple/bottle {dist['placement']:.1f}/{dist['apple']:.1f}/{dist['bottle']:.1f}; "
            f"{len(cands)} candidates, SQP iterations sum {it.sum()} median {np.median(it):.1f} "
            f"max {it.max()}; CPU ms p50/p95/max {np.median(cpu):.0f}/"
            f"{np.percentile(cpu, 95):.0f}/{cpu.max():.0f}, sum {cpu.sum() / 1e3:.1f} s"
        )


if __name__ == "__main__":
    if sys.argv[1] == "solves":
        solves([Path(a) for a in sys.argv[2:]])
    elif sys.argv[1] == "make":
        make(Path(sys.argv[2]), sys.argv[3], sys.argv[4], int(sys.argv[5]), int(sys.argv[6]))
    else:
        analyse(Path(sys.argv[2]), Path(sys.argv[3]) if len(sys.argv) > 3 else None)
