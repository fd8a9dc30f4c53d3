"""How close to straight down can the SO-101 point its approach, by TCP position?

For TCP positions on a grid of horizontal distances from the base (in the arm's x-z
plane) and heights above the table, the smallest angle between the TCP's z axis and world
-z over the arm's five joints with the TCP exactly there (SLSQP with the position as an
equality constraint, ``--starts`` random starts within the joint limits). A bottle
grasped top-down on its cap has its axis along the approach, so this is the smallest axis
error the bottle's place phase can reach there; a retreat straight up from a top-down
release needs the vertical approach at every height it passes. Then the ablation: the
same with the wrist_flex range widened to +-2.5 rad (the URDF's is +-1.658 rad), at
0.24 m out.

Run:  python benchmarks/so101_vertical_reach.py [--starts 20]
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from scipy.optimize import minimize

from strep.optimize.robot import load_robot, tcp_pose

RADII_M = (0.16, 0.20, 0.24, 0.26, 0.28)
HEIGHTS_M = (0.03, 0.076, 0.10, 0.13, 0.176)
#: the ablation's wrist_flex range, rad
WIDE_WRIST_RAD = 2.5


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


class _Limits:
    """The robot with one joint's range replaced (the ablation)."""

    def __init__(self, robot: Any, joint: int, half_range: float) -> None:
        self._robot = robot
        self.q_lower, self.q_upper = robot.q_lower.copy(), robot.q_upper.copy()
        self.q_lower[joint], self.q_upper[joint] = -half_range, half_range

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=20)
    args = ap.parse_args()
    robot = load_robot("so101")
    print("| TCP out \\ height | " + " | ".join(f"{z:.3f} m" for z in HEIGHTS_M) + " |")
    print("| --- |" + " --- |" * len(HEIGHTS_M))
    for r in RADII_M:
        row = [min_tilt_deg(robot, np.array([r, 0.0, z]), args.starts) for z in HEIGHTS_M]
        print(f"| {r:.2f} m | " + " | ".join(f"{t:.1f}" for t in row) + " |", flush=True)
    wrist = robot.joint_names.index("wrist_flex")
    for name, rr in (
        ("URDF limits", robot),
        (f"wrist_flex +-{WIDE_WRIST_RAD} rad", _Limits(robot, wrist, WIDE_WRIST_RAD)),
    ):
        row = [min_tilt_deg(rr, np.array([0.24, 0.0, z]), args.starts) for z in HEIGHTS_M[2:]]
        print(
            f"0.24 m out, {name}: "
            + ", ".join(f"{z:.3f} m: {t:.1f} deg" for z, t in zip(HEIGHTS_M[2:], row, strict=True))
        )


if __name__ == "__main__":
    main()
