"""Human-like demonstration motion: minimum-jerk segments, speed changes and tremor.

A :class:`Script` strings together pose segments of a rigid body (``T_world_body``,
(4, 4), metres) at a fixed frame rate: minimum-jerk moves with a slightly skewed
velocity profile (people accelerate and brake unevenly), holds, and an optional
tremor weight per frame. Rotations are interpolated with scipy's Slerp
(:func:`strep.geometry.se3.interpolate_poses`).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import interpolate_poses
from strep.transfer.transition import min_jerk

__all__ = ["Script", "min_jerk"]


class Script:
    """Builds a body trajectory frame by frame. ``rng`` draws the human variability."""

    def __init__(self, T_start: np.ndarray, fps: float, rng: np.random.Generator) -> None:
        self.fps = fps
        self.rng = rng
        self.poses: list[np.ndarray] = [np.asarray(T_start, float)]
        self.tremor: list[float] = [0.0]

    @property
    def frame(self) -> int:
        """Index of the last frame written."""
        return len(self.poses) - 1

    @property
    def current(self) -> np.ndarray:
        return self.poses[-1]

    def frames_for(self, seconds: float, *, jitter: float = 0.15) -> int:
        """Frame count for a duration, scaled by a random speed factor (1 +- jitter)."""
        scale = 1.0 + self.rng.uniform(-jitter, jitter)
        return max(2, round(seconds * scale * self.fps))

    def move(
        self,
        T_end: np.ndarray,
        seconds: float,
        *,
        tremor: float = 1.0,
        jitter: float = 0.15,
        skew: float = 0.25,
    ) -> range:
        """Minimum-jerk move to ``T_end``; returns the frames added."""
        n = self.frames_for(seconds, jitter=jitter)
        u = np.arange(1, n + 1) / n
        gamma = 1.0 + self.rng.uniform(-skew, skew)  # uneven acceleration / braking
        s = min_jerk(u**gamma)
        start = self.frame + 1
        for T in interpolate_poses(self.current, np.asarray(T_end, float), s):
            self.poses.append(T)
            self.tremor.append(tremor)
        return range(start, self.frame + 1)

    def hold(self, seconds: float, *, tremor: float = 0.0, jitter: float = 0.2) -> range:
        n = self.frames_for(seconds, jitter=jitter)
        start = self.frame + 1
        for _ in range(n):
            self.poses.append(self.current.copy())
            self.tremor.append(tremor)
        return range(start, self.frame + 1)

    def result(self, *, tremor_m: float = 0.0015, tremor_rad: float = 0.006) -> np.ndarray:
        """The trajectory (N, 4, 4) with band-limited tremor added where its weight is > 0."""
        T = np.stack(self.poses)
        raw = np.asarray(self.tremor, float)
        # smooth where it trembles; exactly still where it rests or touches something
        w = gaussian_filter1d(raw, 1.0) * (raw > 0)
        if tremor_m <= 0 and tremor_rad <= 0:
            return T
        n = len(T)
        dp = gaussian_filter1d(self.rng.normal(0, 1, (n, 3)), 1.5, axis=0)
        dr = gaussian_filter1d(self.rng.normal(0, 1, (n, 3)), 1.5, axis=0)
        dp *= tremor_m / max(float(dp.std()), 1e-9)
        dr *= tremor_rad / max(float(dr.std()), 1e-9)
        out = T.copy()
        out[:, :3, 3] += w[:, None] * dp
        out[:, :3, :3] = (
            Rotation.from_rotvec(w[:, None] * dr) * Rotation.from_matrix(T[:, :3, :3])
        ).as_matrix()
        return out
