"""The stricter rules of the task checks, each seen rejecting a plan that breaks it:
the bar's final placement is not a tap, the sponge may not be pressed through its foam,
the door is judged where it is at release, a drawer's handle does not turn; the door's
handle turn error is measured (recorded, not judged)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from bench_support import demonstrated, edited
from scipy.spatial.transform import Rotation

from strep.bench.checks import SPONGE_COMPLIANCE_M, check_task
from strep.world import WorldTruth, load_truth


@pytest.fixture(scope="module")
def truths(world_case_cached: Callable[..., Path]) -> dict[str, WorldTruth]:
    tasks = ("bar_tapping", "table_wiping", "microwave_opening", "drawer_matching")
    return {task: load_truth(world_case_cached(task)) for task in tasks}


def test_demonstrated_taps_are_counted_exactly(truths: dict[str, WorldTruth]) -> None:
    truth = truths["bar_tapping"]
    outcome = check_task(truth, demonstrated(truth))
    assert outcome.metrics["taps"] == truth.demo_params["n_taps"]


def test_bar_placed_without_tapping_fails(truths: dict[str, WorldTruth]) -> None:
    """Carried straight to its final pose and set down: one dip, the placement, 0 taps."""
    truth = truths["bar_tapping"]
    ex = demonstrated(truth)
    T = ex.T_world_obj.copy()
    g, r = ex.grasp_index, ex.release_index
    first_tap = int(truth.demo_params["tap_frames"][0])
    T_end = T[r].copy()
    hover = T_end.copy()
    hover[2, 3] += 0.04
    n = r - first_tap
    for k in range(first_tap, r + 1):
        s = (k - first_tap) / n
        T[k] = hover if s < 0.8 else T_end
    outcome = check_task(truth, edited(ex, T))
    assert outcome.metrics["taps"] == 0
    assert not outcome.success and "taps" in outcome.reasons[0]
    assert g < first_tap


def test_sponge_pressed_through_its_foam_fails(truths: dict[str, WorldTruth]) -> None:
    truth = truths["table_wiping"]
    ex = demonstrated(truth)
    press = np.eye(4)
    press[2, 3] = -(SPONGE_COMPLIANCE_M + 0.008)
    T = ex.T_world_obj.copy()
    T[ex.grasp_index :] = press @ T[ex.grasp_index :]
    outcome = check_task(truth, edited(ex, T))
    assert not outcome.success
    assert any("compliance" in r for r in outcome.reasons)
    assert outcome.metrics["max_penetration_m"] > SPONGE_COMPLIANCE_M


def test_door_closed_again_before_release_fails(truths: dict[str, WorldTruth]) -> None:
    """Opened fully, then pushed back to where it started, then released."""
    truth = truths["microwave_opening"]
    ex = demonstrated(truth)
    T = ex.T_world_obj.copy()
    g, r = ex.grasp_index, ex.release_index
    n = r - g + 1  # the demonstrated opening twice as fast, then the same path back
    forward = np.linspace(g, r, n - n // 2)
    backward = np.linspace(r, g, n // 2)
    T2 = T.copy()
    T2[g : r + 1] = T[np.round(np.r_[forward, backward]).astype(int)]
    outcome = check_task(truth, edited(ex, T2))
    assert outcome.metrics["max_opening_deg"] > outcome.metrics["required_deg"]
    assert not outcome.success and "at release" in outcome.reasons[0]


def test_drawer_handle_that_turns_fails(truths: dict[str, WorldTruth]) -> None:
    truth = truths["drawer_matching"]
    ex = demonstrated(truth)
    T = ex.T_world_obj.copy()
    g = ex.grasp_index
    k = np.arange(len(T) - g)
    angles = np.minimum(k / 10.0, 1.0) * np.radians(12.0)
    for i, a in zip(range(g, len(T)), angles, strict=True):
        T[i, :3, :3] = Rotation.from_rotvec([0.0, 0.0, a]).as_matrix() @ T[i, :3, :3]
    outcome = check_task(truth, edited(ex, T))
    assert not outcome.success and "turns" in outcome.reasons[-1]
    assert outcome.metrics["max_handle_rotation_deg"] == pytest.approx(12.0, abs=0.5)


def test_door_handle_that_does_not_turn_is_measured(truths: dict[str, WorldTruth]) -> None:
    """The demonstrated door turns its handle with it (error ~0); the same handle path
    with the handle's orientation frozen at the grasp has an error of the whole opening."""
    truth = truths["microwave_opening"]
    ex = demonstrated(truth)
    own = check_task(truth, ex)
    assert own.success and own.metrics["handle_turn_error_deg"] < 0.5
    T = ex.T_world_obj.copy()
    g, r = ex.grasp_index, ex.release_index
    T[g : r + 1, :3, :3] = T[g, :3, :3]
    frozen = check_task(truth, edited(ex, T))
    assert frozen.success  # position on the circle only: the rotation is not judged yet
    assert frozen.metrics["handle_turn_error_deg"] == pytest.approx(
        abs(frozen.metrics["max_opening_deg"]), abs=1.0
    )
