"""Why a 5-joint arm's retreat fails: the release knot, straight lines, the joint-space grid.

For one case (a skill and its deployment scene, compiled for ``--robot``), compile's
stages up to the optimizer run as ``strep compile`` runs them; then, for the release knot
(the last knot) of each optimized candidate:

1. the joints at a bound there;
2. IK along TCP -z and world +z in 5 mm steps (seeded by the previous step, as the plan's
   retreat line): position and rotation error per step until IK fails;
3. the plan's joint-space fallback targets (``strep.plan.assemble.RETREAT_YAWS`` x
   ``RETREAT_TILTS``, the release pose raised ``--rise`` m): the IK rotation error of each;
4. a 5-joint target: the TCP ``rise`` m straight up with the approach tilted as little as
   possible, roll free (:func:`strep.robots.explain.axis_limit`), and whether the
   joint-space minimum-jerk path to it passes :func:`strep.plan.assemble.retreat_clears`.
   The plan's joint-space retreat now uses this target on an arm with fewer than six
   joints (the ``--ablate-out`` mode that measured it before is at cc6a29d).

Run:  python benchmarks/so101_retreat_diag.py CASE_DIR [--robot so101] [--rise 0.10]
      (CASE_DIR holds skill/ and deploy/, e.g. benchmarks/robots_matrix.py's
      OUT/bar_tapping_so101)
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


def optimized_candidates(case: Path, robot: str) -> list[Any]:
    """The optimizer's candidates for the case, as compile makes them."""
    from strep.stages import compile as C

    s = C._settings({"robot": robot, "plots": False})
    inputs = C.load_inputs(case / "skill", case / "deploy", s)
    out = Path(tempfile.mkdtemp(prefix="retreat-diag-"))
    bound = C._fit_jaws(C.resolve_binding(inputs, out, None), inputs.panda)
    grounded = C.ground(inputs.scene_dir, bound, out)
    press = C.physics_needs.press_depth(
        bound.binding.grounding.manipulated.label, inputs.skill.geometry, s.press_depth_m
    )
    s_ref = s.model_copy(update={"press_depth_m": press.values["depth_m"]})
    reference = C.make_reference(inputs, bound.binding, grounded, s_ref)
    selection = C.optimize(reference, bound.binding, grounded, inputs, None)
    return list(selection.candidates) if selection is not None else []


def line_steps(r: Any, q0: np.ndarray, direction: np.ndarray, label: str) -> None:
    """IK along a straight line from the release in 5 mm steps until it fails."""
    from strep.optimize.ik import solve_ik
    from strep.optimize.robot import tcp_pose

    d = r.new_data()
    T0, q = tcp_pose(r, q0, d), q0.copy()
    for k in range(1, 21):
        T = T0.copy()
        T[:3, 3] += 0.005 * k * direction
        res = solve_ik(r, T, q, data=d)
        print(
            f"  {label} {0.005 * k:.3f} m: IK {'ok' if res.success else 'fails'}, position "
            f"{res.position_error_m * 1000:.2f} mm, rotation "
            f"{np.degrees(res.rotation_error_rad):.2f} deg"
        )
        if not res.success:
            return
        q = res.q


def joint_space_grid(r: Any, q0: np.ndarray, rise: float) -> None:
    """The rotation error of the plan's joint-space retreat targets."""
    from scipy.spatial.transform import Rotation

    from strep.optimize.ik import solve_ik
    from strep.optimize.robot import tcp_pose
    from strep.plan.assemble import RETREAT_TILTS, RETREAT_YAWS

    d = r.new_data()
    T0 = tcp_pose(r, q0, d)
    errs = []
    for tilt in RETREAT_TILTS:
        for yaw in RETREAT_YAWS:
            T = T0.copy()
            T[:3, :3] = (
                T0[:3, :3]
                @ Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix()
                @ Rotation.from_rotvec([tilt, 0.0, 0.0]).as_matrix()
            )
            T[2, 3] += rise
            res = solve_ik(r, T, q0, data=d)
            errs.append((np.degrees(res.rotation_error_rad), res.success))
    e = np.array([x for x, _ in errs])
    print(
        f"  joint-space targets ({len(errs)}): IK succeeds for {sum(ok for _, ok in errs)}; "
        f"rotation error {e.min():.1f}-{e.max():.1f} deg"
    )


def five_joint_target(r: Any, q0: np.ndarray, rise: float) -> None:
    """The least-tilted approach with the TCP ``rise`` straight up, and whether its joint
    path clears (what the plan's 5-joint retreat, ``_least_tilted_retreat``, asks for)."""
    from strep.optimize.robot import tcp_pose
    from strep.plan.assemble import retreat_clears
    from strep.robots.explain import least_tilted_rise

    d = r.new_data()
    for h in (0.02, 0.05, rise):
        tilt, q1 = least_tilted_rise(r, q0, h)
        s = np.linspace(0.0, 1.0, 21)
        path = q0 + (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * (q1 - q0)
        clears = retreat_clears(np.stack([tcp_pose(r, q, d) for q in path]))
        print(f"  5-joint target {h:.2f} m up: approach tilt {tilt:.1f} deg, path clears {clears}")


def main() -> None:
    from strep.optimize.robot import load_robot, tcp_pose
    from strep.robots.explain import joints_at_limits

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", type=Path)
    ap.add_argument("--robot", default="so101")
    ap.add_argument("--rise", type=float, default=0.10)
    args = ap.parse_args()
    r = load_robot(args.robot)
    for c in optimized_candidates(args.case, args.robot):
        if c.status == "grasp_unreachable" or c.q.shape[0] == 0:
            continue  # no task motion: nothing to retreat from
        q0 = c.q[-1]
        T0 = tcp_pose(r, q0)
        tilt = np.degrees(np.arccos(np.clip(-T0[2, 2], -1.0, 1.0)))
        print(
            f"candidate {c.grasp_index} (feasible {c.feasible}): release TCP "
            f"{np.hypot(*T0[:2, 3]):.3f} m out, {T0[2, 3]:.3f} m high, approach {tilt:.1f} deg "
            f"from vertical; {', '.join(joints_at_limits(r, q0)) or 'no joint at a bound'}"
        )
        line_steps(r, q0, -T0[:3, 2], "tcp_-z")
        line_steps(r, q0, np.array([0.0, 0.0, 1.0]), "world_+z")
        joint_space_grid(r, q0, args.rise)
        five_joint_target(r, q0, args.rise)


if __name__ == "__main__":
    main()
