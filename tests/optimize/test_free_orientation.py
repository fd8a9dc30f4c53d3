"""With ``terms.orientation.beta_free`` a free phase's orientation is weakly the reference's.

The tracked point is the object frame's origin (the visible centroid, not the body's
centre), so an orientation the position term leaves open moves where a released body
lands; without the weak term the smoothness regulariser picks it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from strep.optimize.settings import OptimizerSettings
from strep.optimize.sqp import OptimizerContext, optimize_candidate
from strep.optimize.synthetic import box_points, placement_reference, top_grasps
from strep.vocab import OrientationMode


def _release_angle_deg(beta_free: float) -> tuple[float, float]:
    """(angle between the achieved and the reference orientation at the last knot,
    place phase's position max) for a free placement whose demo turns the object 0.6 rad."""
    T0 = np.eye(4)
    T0[:3, 3] = [0.35, -0.1, 0.05]
    ref = placement_reference(T0, n_samples=150, yaw_total=0.6, place_mode=OrientationMode.free)
    settings = OptimizerSettings.model_validate(
        {"terms": {"orientation": {"beta_free": beta_free}}}
    )
    ctx = OptimizerContext.create(
        ref, settings=settings, object_points_obj=box_points((0.03, 0.03, 0.05)), table_z=0.0
    )
    res = optimize_candidate(ctx, top_grasps(T0, 1)[0], T0)
    assert res.feasible, res.violations
    R_ach = ctx.panda_tcp(res.q[-1])[:3, :3] @ res.T_tcp_obj[:3, :3]
    R_ref = ref.T_world_obj[res.knot_sample_index[-1], :3, :3]
    angle = np.degrees(Rotation.from_matrix(R_ref.T @ R_ach).magnitude())
    return float(angle), res.phase_tracking["place"].position_max_m


def test_free_phase_releases_in_the_reference_orientation() -> None:
    held, _ = _release_angle_deg(0.0)
    assert OptimizerSettings().terms.orientation.beta_free == 0.0  # off by default
    weak, pos_max = _release_angle_deg(0.1)
    assert held > 10.0  # without the term the demo's turn is not reproduced
    assert weak < 2.0, weak
    assert pos_max < 1e-3  # the position still tracked to a millimetre
