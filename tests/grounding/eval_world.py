"""Grounding accuracy on synthetic-world cases (``strep.world.generate_case``) vs truth.json.

Run as a script to print the table of docs/grounding.md::

    .venv/bin/python tests/grounding/eval_world.py --cases /tmp/gw [--generate]

Per case (source + deployment scene, recorded VLM replies of the oracle): the source
object frame and the deployment object frame against ``truth.{source,deploy}.object_frame``;
the target geometry of both scenes against ``target_geometry``; the grasp anchors and
TCP positions of every feasible candidate against ``truth.grasps``. Also imported by
``test_grounding_world.py``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from strep.geometry.target import Target, pose_to_matrix
from strep.grounding import (
    deployment_object_frame,
    grasp_candidates,
    ground_target_pair,
    object_frame,
)
from strep.scene import load_scene
from strep.skill.models import DeployReply, GraspReply, SourceReply
from strep.world import TASKS


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def rot_err_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude()))


def target_errors(t: Target, truth: dict) -> dict[str, float]:
    """Position [m] and direction [deg] errors of one scene's target geometry."""
    out: dict[str, float] = {}
    if t.kind == "point":
        out["pos_m"] = float(np.linalg.norm(t.point - np.asarray(truth["point"])))
    elif t.kind in ("point_normal", "plane"):
        n_true = np.asarray(truth["normal"], float)
        out["dir_deg"] = angle_deg(t.normal, n_true)
        # distance from the true plane (the VLM's surface pixels define the in-plane point)
        out["pos_m"] = abs(float((t.point - np.asarray(truth["point"])) @ n_true))
        if t.kind == "point_normal":
            out["pos_m"] = float(np.linalg.norm(t.point - np.asarray(truth["point"])))
    elif t.kind == "axis":
        d = np.asarray(truth["direction"], float)
        d /= np.linalg.norm(d)
        out["dir_deg"] = angle_deg(t.direction, d)  # signed: sign errors show as ~180
        rel = t.point - np.asarray(truth["origin"])
        out["pos_m"] = float(np.linalg.norm(rel - (rel @ d) * d))  # origin off the true line
    return out


def evaluate_case(case: Path, *, image: Path | None = None) -> dict[str, float | str]:
    """All error numbers of one case directory (and its deployment overlay at ``image``)."""
    truth = json.loads((case / "truth.json").read_text())
    src, dep = load_scene(case / "source"), load_scene(case / "deploy")
    sr = SourceReply.model_validate_json((case / "source/vlm/source.json").read_text())
    dr = DeployReply.model_validate_json((case / "deploy/vlm/deploy.json").read_text())
    gr = GraspReply.model_validate_json((case / "deploy/vlm/grasps.json").read_text())
    kind = str(truth["geometry"])
    row: dict[str, float | str] = {"task": truth["task"], "geometry": kind}
    t0 = time.perf_counter()
    fs = object_frame(src, sr.grounding.manipulated)
    T_true_s = pose_to_matrix_json(truth["source"]["object_frame"])
    row["obj_src_pos_m"] = float(np.linalg.norm(fs.origin - T_true_s[:3, 3]))
    fd = deployment_object_frame(src, sr.grounding.manipulated, dep, dr.grounding.manipulated)
    T_true_d = pose_to_matrix_json(truth["deploy"]["object_frame"])
    # the deployment frame is compared as the carried *estimated* source frame:
    # T_d = M T_s with M the true body motion, so the source centroid error is not counted twice
    M = T_true_d @ np.linalg.inv(T_true_s)
    carried = M @ fs.T_world_obj
    row["obj_dep_pos_m"] = float(np.linalg.norm(fd.origin - carried[:3, 3]))
    row["obj_dep_rot_deg"] = rot_err_deg(fd.T_world_obj, carried)
    row["obj_dep_abs_pos_m"] = float(np.linalg.norm(fd.origin - T_true_d[:3, 3]))
    row["contact_src_m"] = fs.contact_offset_m
    ts, td = ground_target_pair(src, sr.grounding.target, dep, dr.grounding.target, kind)
    if kind == "full_6D_pose":
        Ts_true = pose_to_matrix_json(truth["source"]["target_geometry"]["pose"])
        Td_true = pose_to_matrix_json(truth["deploy"]["target_geometry"]["pose"])
        rel_true = Td_true @ np.linalg.inv(Ts_true)  # T_g^d (T_g^s)^-1, what transfer uses
        rel = td.pose @ np.linalg.inv(ts.pose)
        c = ts.pose[:3, 3]
        row["tgt_dep_pos_m"] = float(
            np.linalg.norm(rel[:3, :3] @ c + rel[:3, 3] - (rel_true[:3, :3] @ c + rel_true[:3, 3]))
        )
        row["tgt_dep_dir_deg"] = rot_err_deg(rel, rel_true)
    else:
        for name, t, st in (("src", ts, "source"), ("dep", td, "deploy")):
            for k, v in target_errors(t, truth[st]["target_geometry"]).items():
                row[f"tgt_{name}_{k}"] = v
    mask = fd.mask
    gs = grasp_candidates(dep, gr, mask)
    anchors, tcps = [], []
    for g in gs:
        gt = truth["grasps"][g.proposal]
        if g.feasible and g.anchor_world is not None and not g.flipped:
            anchors.append(float(np.linalg.norm(g.anchor_world - np.asarray(gt["anchor"]))))
        if g.feasible and not g.flipped:
            tcps.append(
                float(np.linalg.norm(g.T_world_tcp[:3, 3] - np.asarray(gt["tcp"]["position"])))
            )
    # over the feasible candidates: p_i vs the oracle's surface point; TCP vs its TCP
    row["grasp_anchor_max_m"] = max(anchors) if anchors else float("nan")
    row["grasp_tcp_max_m"] = max(tcps) if tcps else float("nan")
    row["grasp_feasible"] = "".join("y" if g.feasible else "n" for g in gs if not g.flipped)
    row["grasp_truth"] = "".join(g["quality"][0] for g in truth["grasps"])
    row["seconds"] = time.perf_counter() - t0
    if image is not None:
        from strep.grounding import draw_overlay

        draw_overlay(
            dep,
            grounding=dr.grounding,
            target=td,
            grasps=gs,
            object_pose=fd.T_world_obj,
            mask=mask,
            path=image,
        )
    return row


def pose_to_matrix_json(p: dict) -> np.ndarray:
    from strep.skill.models import Pose

    return pose_to_matrix(Pose.model_validate(p))


def generate(root: Path, *, variant: int = 1, tasks=TASKS) -> None:
    from strep.world import generate_case

    for task in tasks:
        if not (root / task / "truth.json").is_file():
            generate_case(task, root / task, variant=variant)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=Path, required=True)
    ap.add_argument("--generate", action="store_true")
    ap.add_argument("--images", type=Path, default=None, help="write grounding_<task>.png here")
    args = ap.parse_args()
    if args.generate:
        generate(args.cases)
    cols = [
        ("task", "{}"),
        ("obj_src_pos_m", "{:.4f}"),
        ("obj_dep_pos_m", "{:.4f}"),
        ("obj_dep_rot_deg", "{:.2f}"),
        ("tgt_src_pos_m", "{:.4f}"),
        ("tgt_src_dir_deg", "{:.2f}"),
        ("tgt_dep_pos_m", "{:.4f}"),
        ("tgt_dep_dir_deg", "{:.2f}"),
        ("grasp_anchor_max_m", "{:.4f}"),
        ("grasp_tcp_max_m", "{:.4f}"),
        ("grasp_feasible", "{}"),
        ("grasp_truth", "{}"),
        ("seconds", "{:.2f}"),
    ]
    print("| " + " | ".join(c for c, _ in cols) + " |")
    print("|" + "---|" * len(cols))
    for task in TASKS:
        case = args.cases / task
        if not (case / "truth.json").is_file():
            continue
        image = None if args.images is None else args.images / f"grounding_{task}.png"
        row = evaluate_case(case, image=image)
        print("| " + " | ".join(f.format(row[c]) if c in row else "-" for c, f in cols) + " |")


if __name__ == "__main__":
    main()
