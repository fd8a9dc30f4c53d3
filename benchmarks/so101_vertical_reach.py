"""How close to straight down can the SO-101 point its approach at a given TCP position?

For each TCP position (the bottle_placement deployment's plate, variant 1, in the
SO-101's scaled world: plate centre (0.62, 0.04) m x 0.4375; heights of the cap's TCP at
the placement and 2 and 6 cm above it, x 0.4375), the smallest angle between the TCP's
z axis and world -z over the arm's five joints with the TCP exactly there (SLSQP with
the position as an equality constraint, 40 random starts within the joint limits).
A bottle grasped top-down on its cap has its axis along the approach, so this is the
smallest axis error the place phase's axis_constrained policy can reach there.

Run:  python benchmarks/so101_vertical_reach.py
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from strep.optimize.robot import load_robot, tcp_pose

S = 0.4375  # so101 world_scale
PLATE = np.array([0.62, 0.04]) * S
CAP_TCP_Z = 0.215 + 0.014 - 0.012  # bottle height + plate top - the grasp's TCP depth


def min_tilt_deg(robot: object, p: np.ndarray, starts: int = 40, seed: int = 0) -> float:
    """Smallest tilt of the TCP approach from straight down with the TCP at ``p``, deg."""
    r: object = robot
    d = r.new_data()  # type: ignore[attr-defined]
    lo, hi = r.q_lower, r.q_upper  # type: ignore[attr-defined]
    rng = np.random.default_rng(seed)
    best = 180.0
    for _ in range(starts):
        res = minimize(
            lambda q: tcp_pose(r, q, d)[2, 2],  # type: ignore[arg-type]
            rng.uniform(lo, hi),
            bounds=list(zip(lo, hi, strict=True)),
            constraints=[{"type": "eq", "fun": lambda q: tcp_pose(r, q, d)[:3, 3] - p}],  # type: ignore[arg-type]
            method="SLSQP",
            options={"maxiter": 200},
        )
        T = tcp_pose(r, res.x, d)  # type: ignore[arg-type]
        if res.success and np.linalg.norm(T[:3, 3] - p) < 1e-4:
            best = min(best, float(np.degrees(np.arccos(np.clip(-T[2, 2], -1.0, 1.0)))))
    return best


def main() -> None:
    robot = load_robot("so101")
    for above in (0.0, 0.02, 0.06):
        p = np.array([PLATE[0], PLATE[1], (CAP_TCP_Z + above) * S])
        print(
            f"TCP at {np.round(p, 3).tolist()} m ({np.hypot(p[0], p[1]):.3f} m out): "
            f"approach at best {min_tilt_deg(robot, p):.1f} deg from vertical"
        )


if __name__ == "__main__":
    main()
