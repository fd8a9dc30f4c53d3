"""Which robot elements and held points the scene-collision term holds off the scene, on
one compile.

Compiles SKILL into SCENE (in one process, ``candidate_workers: 1``, no plots) with the
term's inputs recorded, then evaluates the chosen candidate's term on the published plan's
task samples (knot exemptions mapped to the samples by time fraction) and prints, at a few
times, the active elements, their mean position, the occupancy's gradient there and the
object's height error against its reference; and the occupancy's own points near the
worst active element. With ``--truth truth.json`` (a bench case's) it also prints, for
the elements active under either distance, what each distance reads against the true
clearance: the exact distance from the point to the scene's static bodies (the bench's
exact primitives, :func:`strep.bench.scene_collisions.static_parts`, Coal). ``--voxel``
compiles with ``scene_exact_near: false`` (the voxel field alone, as before the exact
near-surface distance).

    python benchmarks/scene_term_active.py SKILL SCENE --out DIR [--at 4.0 --at 5.1] \
        [--truth CASE/truth.json] [--voxel]

Frames: world = robot base, metres, seconds of plan time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from collections import Counter
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("skill", type=Path)
    ap.add_argument("scene", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--at", type=float, action="append", default=[])
    ap.add_argument("--truth", type=Path, default=None)
    ap.add_argument("--voxel", action="store_true", help="scene_exact_near: false")
    a = ap.parse_args()

    import strep.optimize.scene_collision as sc
    import strep.optimize.scene_term as st
    import strep.optimize.scene_variants as sv
    from strep.optimize.kinematics import compute_kinematics
    from strep.optimize.robot import load_panda
    from strep.stages.compile import compile_skill

    recorded: list = []
    original = sc.scene_clearance

    def recording(occ, *args, **kw):  # type: ignore[no-untyped-def]
        c = original(occ, *args, **kw)
        recorded.append((occ, c))
        return c

    st.scene_clearance = sv.scene_clearance = sc.scene_clearance = recording  # type: ignore[assignment]
    shutil.rmtree(a.out, ignore_errors=True)
    compile_skill(
        a.skill,
        a.scene,
        a.out,
        settings={
            "plots": False,
            "optimizer": {"candidate_workers": 1, "scene_exact_near": not a.voxel},
        },
    )
    plan = json.loads((a.out / "plan.json").read_text())
    npz = np.load(a.out / "trajectory.npz")
    task = npz["phase"] >= 0
    q, t = npz["q"][task], npz["t"][task]
    kin = compute_kinematics(load_panda(), q)
    T_tcp_obj = np.array(plan["candidates"][plan["chosen"]]["T_tcp_obj"])
    dz = npz["object_achieved"][task][:, 2, 3] - npz["object_reference"][task][:, 2, 3]
    w = int(np.argmax(np.abs(dz)))
    print(
        f"chosen candidate {plan['chosen']}; largest object height error "
        f"{dz[w] * 1e3:+.1f} mm at t = {t[w]:.2f} s"
    )
    for occ, c in recorded:
        if not np.allclose(c.T_tcp_obj, T_tcp_obj, atol=1e-6):
            continue
        n = q.shape[0]
        at = np.minimum((np.arange(n) * c.exempt.shape[0]) // n, c.exempt.shape[0] - 1)
        c = dataclasses.replace(c, exempt=c.exempt[at], point_bound=c.point_bound[at])
        ge, gp, grad, _, pos, _ = c.gaps(kin, gradient=True, cull=False)
        active = np.isfinite(ge) & (ge > 0)
        print(
            "active elements (samples):",
            Counter(c.link[e] for _, e in zip(*np.nonzero(active), strict=True)).most_common(6),
        )
        print("active held points:", int(np.count_nonzero(gp.max(axis=0) > 0)) if gp.size else 0)
        for tq in a.at or [float(t[w])]:
            i = int(np.argmin(np.abs(t - tq)))
            e = np.nonzero(active[i])[0]
            if e.size == 0:
                print(f"t {t[i]:.2f}: none active")
                continue
            field = occ.distance(pos[i, e], gradient=False)[0].min()
            print(
                f"t {t[i]:.2f}: dz {dz[i] * 1e3:+.1f} mm, {e.size} active, "
                f"at {pos[i, e].mean(0).round(3)}, grad {grad[i, e].mean(0).round(2)}, "
                f"field {field * 1e3:.1f} mm"
            )
        worst = np.unravel_index(np.argmax(np.where(active, ge, -np.inf)), ge.shape)
        p = pos[worst]
        near = occ.points[np.linalg.norm(occ.points - p, axis=1) < 0.04]
        top = near[:, 2].max() if near.size else float("nan")
        print(
            f"worst active point {p.round(3)}: {near.shape[0]} occupancy points "
            f"within 4 cm, z up to {top:.3f}"
        )
        if a.truth is not None:
            _against_truth(a.truth, occ, c, kin, t, a.at or [float(t[w])])
        break


def _true_clearance(truth_path: Path, p: np.ndarray) -> np.ndarray:
    """Distance (N,) from world points ``p`` (N, 3) to the nearest static scene part of the
    case (the bench's exact primitives; negative inside), m."""
    import coal

    from strep.bench.scene_collisions import _signed_distance, _tf, static_parts
    from strep.world.truth import load_truth

    parts = static_parts(load_truth(truth_path.parent))
    dot = coal.Sphere(1e-9)
    out = np.full(p.shape[0], np.inf)
    for i, x in enumerate(p):
        T = np.eye(4)
        T[:3, 3] = x
        for _, shape, T_part in parts:
            out[i] = min(out[i], _signed_distance(dot, _tf(T), shape, _tf(T_part)))
    return out


def _against_truth(truth_path: Path, occ, c, kin, t: np.ndarray, at: list[float]) -> None:  # type: ignore[no-untyped-def]
    """What the voxel field and the exact near-surface distance read at the robot surface
    points active under either (within their bound), against the true clearance."""
    from strep.optimize.scene_distance import near_surface_field

    exact = c.field if c.field is not None else near_surface_field(occ, margin_m=0.003)
    voxel = dataclasses.replace(c, field=None)
    ge_v, _, _, _, pos, _ = voxel.gaps(kin, gradient=False, cull=False)
    ge_e, _, _, _, _, _ = dataclasses.replace(c, field=exact).gaps(kin, gradient=False, cull=False)
    S = c.sphere_idx.size
    act = np.isfinite(ge_v) & ((ge_v > 0) | (ge_e > 0))
    act[:, :S] = False  # the surface points only (rho = 0: phi is their clearance)
    ti, ei = np.nonzero(act)
    if ti.size == 0:
        print("against the truth: no surface point within its bound under either distance")
        return
    p = pos[ti, ei]
    v = occ.distance(p, gradient=False)[0]
    e = exact.distance(p, gradient=False)[0]
    cloud = exact.tree.query(p)[0]
    true = _true_clearance(truth_path, p)
    print(
        f"against the truth ({ti.size} (sample, point) pairs within the 5 mm bound under "
        "either distance): voxel field | exact near-surface | nearest cloud point | true, mm"
    )
    for name, x in (("voxel", v), ("exact", e), ("cloud", cloud), ("true", true)):
        q = np.percentile(x * 1e3, [0, 50, 100])
        print(f"  {name:>6}: min {q[0]:.1f}  median {q[1]:.1f}  max {q[2]:.1f}")
    print(
        f"  voxel - true: median {np.median(v - true) * 1e3:+.1f} mm, "
        f"exact - true: median {np.median(e - true) * 1e3:+.1f} mm, "
        f"largest exact - true {np.max(e - true) * 1e3:+.1f} mm"
    )
    for tq in at:
        i = int(np.argmin(np.abs(t - tq)))
        m = ti == i
        if not m.any():
            print(f"  t {t[i]:.2f}: none within the bound")
            continue
        print(
            f"  t {t[i]:.2f}: {int(m.sum())} points, voxel {v[m].min() * 1e3:.1f}, exact "
            f"{e[m].min() * 1e3:.1f}, true {true[m].min() * 1e3:.1f} mm (smallest)"
        )


if __name__ == "__main__":
    main()
