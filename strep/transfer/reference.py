"""The deployment object reference tau-hat^d handed from transfer to the optimizer.

This is the contract between ``strep.transfer`` (which builds it) and
``strep.optimize`` (which tracks it). All poses are world-from-object (4, 4) in
metres; directions are unit 3-vectors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from strep.vocab import MotionSource, OrientationMode, Reference, Relation

#: lambda_m of paper eq. E_pos: per-phase position weight by motion source.
POSITION_WEIGHT = {MotionSource.retain_video: 1.0, MotionSource.transition: 0.03}


@dataclass(frozen=True)
class PhaseSpec:
    """One phase's deployment policy c_k^d, resolved to numbers.

    ``axis_object`` is e in the object frame; ``axis_world`` is v in the world frame
    (already resolved from the target geometry, the reference pose at phase entry, or a
    world vector). ``fixed_residual`` is delta_k (residual: fixed_from_video).
    ``relation`` says how R_O e must relate to v (v itself is never flipped).
    ``frames`` is the phase's inclusive source-frame window w_k and ``reference`` its
    r_k (None for transitions).
    """

    name: str
    motion: MotionSource
    mode: OrientationMode
    axis_object: np.ndarray | None = None
    axis_world: np.ndarray | None = None
    relation: Relation | None = None
    fixed_residual: bool = False
    frames: tuple[int, int] | None = None
    reference: Reference | None = None

    @property
    def position_weight(self) -> float:
        """lambda_{m,k}: 1 for retain_video, 0.03 for transition."""
        return POSITION_WEIGHT[self.motion]


@dataclass(frozen=True)
class ObjectReference:
    """tau-hat^d sampled at the source video's frames.

    ``T_world_obj`` (N, 4, 4): reference object poses; ``phase`` (N,) int: index into
    ``phases`` of each sample; ``fps``: samples per second of the source video;
    ``first_frame``: the source frame of sample 0 (sample i is source frame
    ``first_frame + i``).
    """

    T_world_obj: np.ndarray
    phase: np.ndarray
    phases: tuple[PhaseSpec, ...]
    fps: float
    first_frame: int = 0

    def __post_init__(self) -> None:
        n = self.T_world_obj.shape[0]
        if self.T_world_obj.shape != (n, 4, 4) or self.phase.shape != (n,):
            raise ValueError("ObjectReference: T_world_obj must be (N,4,4) and phase (N,)")
        if n and (self.phase.min() < 0 or self.phase.max() >= len(self.phases)):
            raise ValueError("ObjectReference: phase index out of range")

    @property
    def n_samples(self) -> int:
        return int(self.T_world_obj.shape[0])

    @property
    def source_frames(self) -> np.ndarray:
        """(N,) source-video frame index of every sample."""
        return self.first_frame + np.arange(self.n_samples)

    def phase_slice(self, k: int) -> slice:
        """Samples of phase ``k`` (phases are contiguous)."""
        idx = np.flatnonzero(self.phase == k)
        return slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0)

    @property
    def duration(self) -> float:
        """Seconds spanned by the reference at the video's frame rate."""
        return max(self.n_samples - 1, 0) / self.fps
