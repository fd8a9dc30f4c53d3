"""Grounding errors on the raycast table top of ``conftest.py`` (the unit-test scenes).

    .venv/bin/python tests/grounding/eval_tabletop.py [--seeds 5] [--images docs/img]

Renders the source/deployment pair with several noise seeds and prints the median and
worst error of each quantity the unit tests bound.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
from pathlib import Path

import numpy as np

_spec = importlib.util.spec_from_file_location(
    "grounding_conftest", Path(__file__).with_name("conftest.py")
)
assert _spec is not None and _spec.loader is not None
C = importlib.util.module_from_spec(_spec)
sys.modules["grounding_conftest"] = C
_spec.loader.exec_module(C)

from strep.grounding import (  # noqa: E402
    deployment_object_frame,
    draw_overlay,
    grasp_candidates,
    ground_target,
    ground_target_pair,
    object_frame,
    segment_object,
)
from strep.skill.models import AxisCue, GraspReply, ManipulatedCue, TargetCue  # noqa: E402


def _angle(a, b) -> float:
    return float(
        np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
    )


def _rot(A, B) -> float:
    from scipy.spatial.transform import Rotation

    return float(np.degrees(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude()))


def _bp(r, name, local):
    T = r.body_by_name(name).T_world_body
    return T[:3, :3] @ np.asarray(local, float) + T[:3, 3]


def _cue(r, name):
    return ManipulatedCue(
        label=name, point=r.pixel_of(r.body_by_name(name).T_world_body[:3, 3]), box=r.box_of(name)
    )


def one(seed: int, root: Path, images: Path | None) -> dict[str, float]:
    src = C.render(
        C.tabletop_bodies(C.SRC_BOX, C.SRC_BOTTLE),
        C.look_at(C.SRC_EYE, C.LOOK),
        root / "s",
        seed=2 * seed + 1,
    )
    dep = C.render(
        C.tabletop_bodies(C.DEP_BOX, C.DEP_BOTTLE),
        C.look_at(C.DEP_EYE, C.LOOK),
        root / "d",
        seed=2 * seed + 2,
    )
    out: dict[str, float] = {}
    p = _bp(src, "wide", [0.02, -0.01, 0.025])
    t = ground_target(
        src.scene,
        "point",
        TargetCue(label="w", box=src.box_of("wide"), point=src.pixel_of(p)),
    )
    out["point [m]"] = float(np.linalg.norm(t.point - p))
    T = src.body_by_name("ramp").T_world_body
    face = [
        _bp(src, "ramp", [x, y, 0.015]) for x, y in [(-0.05, -0.04), (0.05, -0.04), (0.0, 0.05)]
    ]
    cue = TargetCue(label="ramp", box=src.box_of("ramp"), surface=[src.pixel_of(q) for q in face])
    t = ground_target(src.scene, "point_normal", cue)
    out["point_normal normal [deg]"] = _angle(t.normal, T[:3, 2])
    t = ground_target(src.scene, "plane", cue)
    out["plane normal [deg]"] = _angle(t.normal, T[:3, 2])
    out["plane point off plane [m]"] = abs(float((t.point - face[0]) @ T[:3, 2]))
    Tc = src.body_by_name("cabinet").T_world_body
    along = [
        src.pixel_of(_bp(src, "cabinet", [0.067, -0.105, z])) for z in (-0.06, -0.02, 0.02, 0.06)
    ]
    origin = src.pixel_of(_bp(src, "cabinet", [0.067, -0.105, 0.0]))
    t = ground_target(
        src.scene,
        "axis",
        TargetCue(label="d", box=src.box_of("cabinet"), axis=AxisCue(along=along, origin=origin)),
    )
    out["axis direction [deg]"] = _angle(t.direction, Tc[:3, 2])
    rel = t.point - _bp(src, "cabinet", [0.07, -0.11, 0.0])
    out["axis origin off line [m]"] = float(np.linalg.norm(rel - (rel @ Tc[:3, 2]) * Tc[:3, 2]))
    ts, td = ground_target_pair(
        src.scene,
        TargetCue(label="c", box=src.box_of("cabinet")),
        dep.scene,
        TargetCue(label="c", box=dep.box_of("cabinet")),
        "full_6D_pose",
    )
    M = dep.body_by_name("cabinet").T_world_body @ np.linalg.inv(Tc)
    out["full_6D position [m]"] = float(np.linalg.norm(td.pose[:3, 3] - (M @ ts.pose)[:3, 3]))
    out["full_6D rotation [deg]"] = _rot(td.pose, M @ ts.pose)
    for name in ("box", "wide", "bottle"):
        fs = object_frame(src.scene, _cue(src, name))
        out[f"object frame {name} (source) [m]"] = float(
            np.linalg.norm(fs.origin - src.points[src.mask(name)].mean(axis=0))
        )
        fd = deployment_object_frame(src.scene, _cue(src, name), dep.scene, _cue(dep, name))
        Mo = dep.body_by_name(name).T_world_body @ np.linalg.inv(
            src.body_by_name(name).T_world_body
        )
        out[f"object frame {name} (deploy) [m]"] = float(
            np.linalg.norm(fd.origin - (Mo @ fs.T_world_obj)[:3, 3])
        )
        out[f"object frame {name} (deploy) [deg]"] = _rot(fd.T_world_obj, Mo @ fs.T_world_obj)
    top = _bp(src, "box", [0, 0, 0.05])
    ya, yb = _bp(src, "box", [0, -0.04, 0.05]), _bp(src, "box", [0, 0.04, 0.05])
    reply = GraspReply.model_validate(
        {
            "proposals": [
                {
                    "anchor": src.pixel_of(top),
                    "pointing": "down",
                    "opening": {"cue": "pixels", "pixels": [src.pixel_of(ya), src.pixel_of(yb)]},
                }
            ]
        }
    )
    mask = segment_object(src.scene, src.box_of("box"), point=src.pixel_of(top))
    gs = grasp_candidates(src.scene, reply, mask)
    g = gs[0]
    vv, uu = np.nonzero(src.mask("box"))
    out["grasp anchor to true surface [m]"] = float(
        np.min(np.linalg.norm(src.points[vv, uu] - g.anchor_world, axis=1))
    )
    out["grasp TCP to intended centre [m]"] = float(
        np.linalg.norm(g.T_world_tcp[:3, 3] - _bp(src, "box", [0, 0, 0.03]))
    )
    out["grasp width error [m]"] = abs(g.width_m - 0.05)
    if images is not None and seed == 0:
        fs = object_frame(src.scene, _cue(src, "box"))
        draw_overlay(
            src.scene,
            target=t,
            grasps=gs,
            object_pose=fs.T_world_obj,
            mask=fs.mask,
            path=images / "grounding_tabletop.png",
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--images", type=Path, default=None)
    args = ap.parse_args()
    rows: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            for k, v in one(seed, Path(tmp) / str(seed), args.images).items():
                rows.setdefault(k, []).append(v)
    print(f"| quantity | median | worst (of {args.seeds} noise seeds) |")
    print("|---|---|---|")
    for k, v in rows.items():
        print(f"| {k} | {np.median(v):.4f} | {np.max(v):.4f} |")


if __name__ == "__main__":
    main()
