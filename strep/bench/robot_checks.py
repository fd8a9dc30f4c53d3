"""Robot feasibility checks on an executed plan, the same for every method.

Joint position and velocity limits on the time-parameterised plan, self-collision on the
exact collision meshes of example-robot-data (SRDF-disabled pairs removed; too slow for
the optimizer at ~ms per configuration, fine for checking a subsampled plan), and no link
below the table plane z = 0 (world = Panda base, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from strep.optimize.robot import load_panda

#: Tolerances: limits are met within 1 % (numerical resampling), the table within 5 mm.
LIMIT_TOLERANCE = 1.01
TABLE_TOLERANCE_M = 0.005
#: Links allowed to touch the table: the base sits on it.
BASE_LINKS = ("panda_link0", "panda_link1")


@dataclass
class RobotCheck:
    """Violations found on an executed plan, each a readable sentence."""

    violations: list[str] = field(default_factory=list)
    max_velocity_ratio: float = 0.0
    min_link_height_m: float = float("inf")

    @property
    def ok(self) -> bool:
        return not self.violations


@lru_cache(maxsize=1)
def _collision_setup() -> tuple[Any, Any, list[str]]:
    import pinocchio as pin

    panda = load_panda()
    urdf = panda.urdf_path
    full = pin.buildModelFromUrdf(str(urdf))
    share = panda.package_dir.parent.parent  # package://example-robot-data/robots/...
    geom = pin.buildGeomFromUrdf(
        full, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(share)]
    )
    lock = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    q_lock = pin.neutral(full)
    for j in lock:
        q_lock[full.idx_qs[j]] = 0.04
    model, geom = pin.buildReducedModel(full, geom, lock, q_lock)
    geom.addAllCollisionPairs()
    pin.removeCollisionPairs(model, geom, str(panda.srdf_path))
    names = [g.name for g in geom.geometryObjects]
    return model, geom, names


def joint_margins(q: np.ndarray) -> np.ndarray:
    """Distance of each joint to its nearer position limit, rad: (..., 7) -> (..., 7)."""
    panda = load_panda()
    return np.minimum(q - panda.q_lower, panda.q_upper - q)


def joint_margin_metrics(q: np.ndarray, grasp_index: int, release_index: int) -> dict[str, float]:
    """Joint margins where they matter: at the grasp, at the release, and the smallest
    over the held motion; ``joint7`` separately (the wrist roll that the 180-deg twin of a
    grasp changes by pi). Radians."""
    at_grasp = joint_margins(q[grasp_index])
    at_release = joint_margins(q[release_index])
    held = joint_margins(q[grasp_index : release_index + 1]).min(axis=0)
    return {
        "joint7_margin_at_grasp_rad": float(at_grasp[6]),
        "joint7_margin_at_release_rad": float(at_release[6]),
        "min_joint_margin_at_grasp_rad": float(at_grasp.min()),
        "min_joint_margin_at_grasp_joint": float(int(at_grasp.argmin()) + 1),
        "min_joint_margin_held_rad": float(held.min()),
        "min_joint_margin_held_joint": float(int(held.argmin()) + 1),
    }


def check_robot(t: np.ndarray, q: np.ndarray, *, every: int = 5) -> RobotCheck:
    """Check limits on all samples and collisions on every ``every``-th sample."""
    import pinocchio as pin

    panda = load_panda()
    result = RobotCheck()
    lo, hi = panda.q_lower, panda.q_upper
    slack = 1e-3
    bad = np.nonzero((q < lo - slack) | (q > hi + slack))
    if bad[0].size:
        i, j = int(bad[0][0]), int(bad[1][0])
        result.violations.append(
            f"joint {j + 1} position {q[i, j]:.3f} rad outside [{lo[j]:.3f}, {hi[j]:.3f}] "
            f"at t={t[i]:.2f} s"
        )
    if len(t) > 1:
        dt = np.diff(t)
        v = np.diff(q, axis=0) / np.maximum(dt, 1e-9)[:, None]
        ratio = np.abs(v) / panda.v_max
        result.max_velocity_ratio = float(ratio.max())
        if result.max_velocity_ratio > LIMIT_TOLERANCE:
            vi, vj = (int(k) for k in np.unravel_index(int(ratio.argmax()), ratio.shape))
            result.violations.append(
                f"joint {vj + 1} velocity {v[vi, vj]:.2f} rad/s beyond {panda.v_max[vj]:.2f} "
                f"at t={t[vi]:.2f} s"
            )
    model, geom, names = _collision_setup()
    data = model.createData()
    gdata = pin.GeometryData(geom)
    collided = False
    for i in [*list(range(0, len(q), every)), len(q) - 1]:
        pin.updateGeometryPlacements(model, data, geom, gdata, q[i])
        if not collided and pin.computeCollisions(geom, gdata, True):
            for k, res in enumerate(gdata.collisionResults):
                if res.isCollision():
                    pair = geom.collisionPairs[k]
                    result.violations.append(
                        f"self-collision {names[pair.first]} / {names[pair.second]} "
                        f"at t={t[i]:.2f} s"
                    )
                    collided = True
                    break
        for g, obj in enumerate(geom.geometryObjects):
            if any(obj.name.startswith(b) for b in BASE_LINKS):
                continue
            z = _lowest_z(obj, gdata.oMg[g])
            result.min_link_height_m = min(result.min_link_height_m, z)
    if result.min_link_height_m < -TABLE_TOLERANCE_M:
        result.violations.append(
            f"a link passes {abs(result.min_link_height_m) * 1000:.0f} mm through the table"
        )
    return result


def _lowest_z(obj: Any, placement: Any) -> float:
    """Lowest world z of a collision mesh (its vertices; spheres/capsules by radius)."""
    geometry = obj.geometry
    if hasattr(geometry, "vertices"):
        verts = np.asarray(geometry.vertices())
        return float((verts @ np.asarray(placement.rotation)[2] + placement.translation[2]).min())
    radius = float(getattr(geometry, "radius", 0.0))
    return float(placement.translation[2]) - radius
