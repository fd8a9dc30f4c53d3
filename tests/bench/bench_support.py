"""Executions made from a case's demonstration, for the check tests."""

from __future__ import annotations

import numpy as np

from strep.bench.checks import Execution
from strep.world import WorldTruth


def demonstrated(truth: WorldTruth) -> Execution:
    """The demonstration itself as an execution (deployment = source configuration)."""
    T = truth.trajectory_array()
    n = len(T)
    return Execution(
        t=np.arange(n) / truth.fps,
        q=np.zeros((n, 7)),
        T_world_obj=T,
        grasp_index=truth.grasp_frame,
        release_index=truth.release_frame,
        phase=np.zeros(n, dtype=int),
    )


def edited(ex: Execution, T_world_obj: np.ndarray) -> Execution:
    """The same execution with other object poses."""
    return Execution(ex.t, ex.q, T_world_obj, ex.grasp_index, ex.release_index, ex.phase)
