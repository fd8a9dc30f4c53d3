"""Is the world's drawer / microwave layout graspable by a Panda at all? (world truth)

For the task's "good" grasp (the handle's middle, as the world's oracle proposes it)
turned about the handle by each tilt, and the Panda's jaws open to each width, the exact
collision geometry of the hand (its mesh) and the fingers (their boxes, moved along the
jaw axis to the opening) against the world's exact primitives: the grasped body's own
parts other than the handle, and every other body of the scene except the table top.
Coal (hpp-fcl) signed distance, exact mesh depth where the hull penetrates, the same as
the bench's scene-collision check (``strep.bench.scene_collisions``). A pose "fits" when
both penetrations are under 2 mm (the bench tolerates 5).

This reads the world's truth: it asks whether the world is physically plausible, not
what strep can see (``strep.optimize.gripper_fit`` decides from depth only).

    python tests/world/eval_layout_clearance.py [--task drawer_matching] [--variant 0]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial.transform import Rotation

WIDTHS = (0.08, 0.06, 0.05, 0.04, 0.035)
TILTS = tuple(range(-40, 45, 5))
FIT_M = 0.002


def _gripper() -> list[tuple[str, object, object, np.ndarray, int]]:
    """(name, hull, exact mesh or None, T_tcp_geom, side) of the hand and finger geometry."""
    import pinocchio as pin

    from strep.bench.robot_checks import _collision_setup
    from strep.optimize.robot import Q_READY

    model, geom, _ = _collision_setup()
    data, gd = model.createData(), pin.GeometryData(geom)
    pin.framesForwardKinematics(model, data, Q_READY)
    pin.updateGeometryPlacements(model, data, geom, gd, Q_READY)
    T_tcp = data.oMf[model.getFrameId("panda_hand_tcp")].homogeneous
    out = []
    for g, obj in enumerate(geom.geometryObjects):
        if "hand" not in obj.name and "finger" not in obj.name:
            continue
        shape, mesh = obj.geometry, None
        if hasattr(shape, "buildConvexRepresentation"):
            mesh = shape
            shape.buildConvexRepresentation(False)
            shape = shape.convex
        side = 1 if "left" in obj.name else (-1 if "right" in obj.name else 0)
        out.append((obj.name, shape, mesh, np.linalg.inv(T_tcp) @ gd.oMg[g].homogeneous, side))
    return out


def _penetration(gripper, T_world_tcp: np.ndarray, width: float, parts) -> tuple[float, str]:
    from strep.bench.scene_collisions import _mesh_depth, _signed_distance, _tf

    worst, who = 0.0, ""
    for _name, shape, mesh, T_g, side in gripper:
        T = T_g.copy()
        T[1, 3] += side * (width / 2 - 0.04)  # the fingers are locked at 0.04 m each
        Tw = _tf(T_world_tcp @ T)
        for pname, pshape, Tp in parts:
            d = _signed_distance(shape, Tw, pshape, Tp)
            if d < 0 and mesh is not None:
                d = -_mesh_depth(mesh, Tw, pshape, Tp)
            if -d > worst:
                worst, who = -d, pname
    return worst, who


def main(argv: list[str] | None = None) -> None:
    from strep.bench.scene_collisions import _tf, primitive_shape
    from strep.world.tasks import ALL_TASK_DEFS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="drawer_matching")
    ap.add_argument("--variant", type=int, default=0)
    args = ap.parse_args(argv)
    task = ALL_TASK_DEFS[args.task]
    lay = task.layout(args.variant)
    own, scene = [], []
    for body in lay.bodies:
        T_body = lay.poses[body.name]
        for part in body.parts:
            if body.name == "table" and part.name in ("top", "robot_base"):
                continue
            entry = (
                f"{body.name}/{part.name}",
                primitive_shape(part),
                _tf(T_body @ part.T_body_part),
            )
            if body.name == lay.manipulated:
                if part.name != "handle":
                    own.append(entry)
            else:
                scene.append(entry)
    good = task.grasps(lay, np.array([0.0, 0.0, 1.0]))[0]
    T0 = lay.poses[lay.manipulated] @ good.T_body_tcp
    gripper = _gripper()
    print(f"{args.task} variant {args.variant}: own parts / scene penetration, mm")
    print("tilt  " + "  ".join(f"{w * 1000:>11.0f}mm" for w in WIDTHS))
    fits: dict[float, list[int]] = {w: [] for w in WIDTHS}
    for tilt in TILTS:
        T = T0.copy()
        T[:3, :3] = T0[:3, :3] @ Rotation.from_euler("x", tilt, degrees=True).as_matrix()
        cells = []
        for w in WIDTHS:
            po, _ = _penetration(gripper, T, w, own)
            ps, _ = _penetration(gripper, T, w, scene)
            ok = po < FIT_M and ps < FIT_M
            if ok:
                fits[w].append(tilt)
            cells.append(f"{po * 1000:5.1f}/{ps * 1000:5.1f}{'*' if ok else ' '}")
        print(f"{tilt:+4d}  " + "  ".join(cells))
    for w, tilts in fits.items():
        print(f"open {w * 1000:.0f} mm: fits at tilts {tilts or 'none'}")


if __name__ == "__main__":
    main()
