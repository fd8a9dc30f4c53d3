"""Each task's success check accepts the demonstrated motion and rejects a plan that
misses its criterion."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from bench_support import demonstrated, edited
from scipy.spatial.transform import Rotation

from strep.bench.checks import Execution, check_task, count_taps
from strep.world import TASKS, WorldTruth, load_truth


@pytest.fixture(scope="module")
def truths(world_case_cached: Callable[..., Path]) -> dict[str, WorldTruth]:
    return {task: load_truth(world_case_cached(task)) for task in TASKS}


@pytest.mark.parametrize("task", TASKS)
def test_demonstration_succeeds(truths: dict[str, WorldTruth], task: str) -> None:
    outcome = check_task(truths[task], demonstrated(truths[task]))
    assert outcome.success, outcome.reasons


def _after(ex: Execution, start: int, change: Callable[[np.ndarray], np.ndarray]) -> Execution:
    T = ex.T_world_obj.copy()
    T[start:] = np.stack([change(M) for M in T[start:]])
    return edited(ex, T)


def test_placement_off_the_plate_fails(truths: dict[str, WorldTruth]) -> None:
    for task in ("apple_placement", "bottle_placement"):
        truth = truths[task]
        ex = demonstrated(truth)
        shift = np.eye(4)
        shift[:3, 3] = [0.0, 0.25, 0.0]
        moved = _after(ex, ex.grasp_index, lambda M, s=shift: s @ M)
        outcome = check_task(truth, moved)
        assert not outcome.success and "not resting" in outcome.reasons[0]


def test_placement_reports_where_the_plan_released_the_body(
    truths: dict[str, WorldTruth],
) -> None:
    """``release_distance_to_center_m`` is the body's centroid at the planned release
    (from the world's own body trajectory, not the check's object-to-body offset), so a
    release moved 20 mm along x moves it, and the settled distance stays near it."""
    for task in ("apple_placement", "bottle_placement"):
        truth = truths[task]
        ex = demonstrated(truth)
        shift = np.eye(4)
        shift[:3, 3] = [0.02, 0.0, 0.0]
        moved = _after(ex, ex.grasp_index, lambda M, s=shift: s @ M)
        center = np.asarray(truth.deploy.success["plate_center"][:2])
        verts = np.concatenate([v for v, _ in truth.body_meshes(truth.deploy.manipulated)])
        T_body = truth.body_trajectory_array()[ex.release_index]
        for execution, dx in ((ex, 0.0), (moved, 0.02)):
            outcome = check_task(truth, execution)
            centroid = (verts @ T_body[:3, :3].T + T_body[:3, 3]).mean(0)[:2]
            centroid[0] += dx
            expected = float(np.linalg.norm(centroid - center))
            got = outcome.metrics["release_distance_to_center_m"]
            assert abs(got - expected) < 1e-6, (task, dx, got, expected)
            assert abs(outcome.metrics["distance_to_center_m"] - got) < 0.005, outcome.metrics


def test_tilted_bottle_falls_and_fails(truths: dict[str, WorldTruth]) -> None:
    truth = truths["bottle_placement"]
    ex = demonstrated(truth)
    r = ex.release_index
    T = ex.T_world_obj.copy()
    tilt = Rotation.from_euler("x", 0.7).as_matrix()
    T[r, :3, :3] = tilt @ T[r, :3, :3]
    T[r, 2, 3] += 0.04
    outcome = check_task(truth, edited(ex, T))
    assert not outcome.success
    assert any("upright" in m or "resting" in m for m in outcome.reasons)


def test_bar_that_hovers_makes_no_taps(truths: dict[str, WorldTruth]) -> None:
    truth = truths["bar_tapping"]
    ex = demonstrated(truth)
    lift = np.eye(4)
    lift[2, 3] = 0.03
    outcome = check_task(truth, _after(ex, ex.grasp_index, lambda M: lift @ M))
    assert not outcome.success and "taps" in outcome.reasons[0]


def test_count_taps_needs_distinct_dips_and_ignores_the_final_placement() -> None:
    h = np.array([0.05, 0.005, 0.006, 0.004, 0.05, 0.002, 0.03, 0.001, 0.001])
    assert count_taps(h, touch=0.01) == 2  # the last dip never rises: the placement
    assert count_taps(np.r_[h, 0.05], touch=0.01) == 3
    assert count_taps(np.full(5, 0.02), touch=0.01) == 0


def test_drawer_pulled_too_little_or_sideways_fails(truths: dict[str, WorldTruth]) -> None:
    truth = truths["drawer_matching"]
    ex = demonstrated(truth)
    T = ex.T_world_obj.copy()
    start = T[ex.grasp_index, :3, 3].copy()
    T[ex.grasp_index :, :3, 3] = start + 0.4 * (T[ex.grasp_index :, :3, 3] - start)
    outcome = check_task(truth, edited(ex, T))
    assert not outcome.success and "extension" in outcome.reasons[0]
    T = ex.T_world_obj.copy()
    axis = np.asarray(truth.deploy.success["slide_axis"])
    side = np.cross(axis, [0.0, 0.0, 1.0])
    k = np.arange(len(T) - ex.grasp_index)
    T[ex.grasp_index :, :3, 3] += np.outer(np.minimum(k / 10.0, 1.0) * 0.03, side)
    outcome = check_task(truth, edited(ex, T))
    assert not outcome.success and "slide direction" in outcome.reasons[-1]


def test_door_opened_too_little_fails(truths: dict[str, WorldTruth]) -> None:
    truth = truths["microwave_opening"]
    ex = demonstrated(truth)
    T = ex.T_world_obj.copy()
    T[ex.grasp_index :] = T[ex.grasp_index]
    outcome = check_task(truth, edited(ex, T))
    assert not outcome.success and "at release" in outcome.reasons[0]


def test_sponge_above_the_table_wipes_nothing(truths: dict[str, WorldTruth]) -> None:
    truth = truths["table_wiping"]
    ex = demonstrated(truth)
    lift = np.eye(4)
    lift[2, 3] = 0.02
    outcome = check_task(truth, _after(ex, ex.grasp_index, lambda M: lift @ M))
    assert not outcome.success and "sweeps" in outcome.reasons[0]
