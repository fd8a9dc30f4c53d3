"""Which robot elements and held points the scene-collision term holds off the scene, on
one compile.

Compiles SKILL into SCENE (in one process, ``candidate_workers: 1``, no plots) with the
term's inputs recorded, then evaluates the chosen candidate's term on the published plan's
task samples (knot exemptions mapped to the samples by time fraction) and prints, at a few
times, the active elements, their mean position, the occupancy's gradient there and the
object's height error against its reference; and the occupancy's own points near the
worst active element.

    python benchmarks/scene_term_active.py SKILL SCENE --out DIR [--at 4.0 --at 5.1]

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
        a.skill, a.scene, a.out, settings={"plots": False, "optimizer": {"candidate_workers": 1}}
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
        break


if __name__ == "__main__":
    main()
