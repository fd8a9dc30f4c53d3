"""Connecting motion of ``transition`` phases (paper Sec. III.D, "transition motion source").

A transition replaces the video's path by a smooth motion from the previous phase's
end pose (or the deployment's initial object pose when it is the first phase) to
the entry pose of the following ``retain_video`` phase. Position follows a
minimum-jerk profile, orientation a slerp with the same time scaling, so velocity
and acceleration vanish at both ends.
"""

from __future__ import annotations

import numpy as np

from strep.geometry.se3 import interpolate_poses


def min_jerk(s: np.ndarray) -> np.ndarray:
    """sigma(s) = 10 s^3 - 15 s^4 + 6 s^5 on [0, 1] (clamped)."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def transition_phase(
    T_start: np.ndarray, T_goal: np.ndarray, n_samples: int, *, starts_at_rest: bool
) -> np.ndarray:
    """n_samples poses (n, 4, 4) from ``T_start`` towards ``T_goal`` (world frame).

    The goal is reached at the sample *after* the window (the next phase's entry):
    sample i has phase s_i = i / n if ``starts_at_rest`` (first phase: sample 0 is the
    initial object pose itself) else s_i = (i + 1) / (n + 1) (``T_start`` is the
    previous phase's last sample, so it is not repeated). The pose is
    T(s) = (Slerp(R_start, R_goal; sigma(s)), p_start + sigma(s) (p_goal - p_start)).
    """
    if n_samples < 1:
        raise ValueError("a transition needs at least one sample")
    i = np.arange(n_samples, dtype=float)
    s = i / n_samples if starts_at_rest else (i + 1.0) / (n_samples + 1.0)
    return interpolate_poses(T_start, T_goal, min_jerk(s))
