"""The world's new tasks: one or more per geometry, unlike the paper's six, made by the
same task classes; their demonstrations, supports and success checks."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from strep.bench.checks import Execution, check_task
from strep.skill.geometries import names
from strep.world import ALL_TASKS, NEW_TASKS, TASKS, WorldTruth, load_truth
from strep.world.case import _rng
from strep.world.tasks import NEW_TASK_DEFS, TASK_DEFS


def test_every_geometry_has_a_new_task_and_the_papers_six_are_unchanged() -> None:
    assert tuple(TASK_DEFS) == TASKS and len(TASKS) == 6
    assert set(NEW_TASKS).isdisjoint(TASKS) and ALL_TASKS == TASKS + NEW_TASKS
    assert {t.geometry for t in NEW_TASK_DEFS.values()} == set(names())
    # the same code paths: every new task is one of the paper's task classes
    paper_classes = tuple({type(t).__mro__[1] for t in TASK_DEFS.values()})
    for name, task in NEW_TASK_DEFS.items():
        assert isinstance(task, paper_classes), name


def test_supports_are_raised_or_tilted_and_the_hinge_is_horizontal() -> None:
    d = NEW_TASK_DEFS
    for v in range(6):
        stand = d["block_on_stand"].layout(v)
        assert stand.target_geometry.point is not None and stand.target_geometry.point[2] >= 0.1
        for task in ("tin_on_ramp", "board_wiping"):
            n = np.asarray(d[task].layout(v).target_geometry.normal)
            assert 9.0 <= np.degrees(np.arccos(n[2])) <= 18.0, (task, v)
        lid = d["lid_opening"].layout(v).target_geometry.direction
        assert lid is not None and abs(lid[2]) < 1e-9  # horizontal hinge
        crate = d["box_stacking"].layout(v).poses["crate"]
        assert crate[2, 3] >= 0.08  # stacked on a raised support


@pytest.mark.parametrize("name", NEW_TASKS)
def test_demonstrations_have_the_phase_structure_and_end_on_the_target(name: str) -> None:
    task = NEW_TASK_DEFS[name]
    lay = task.layout(0)
    policies = task.phase_policies()
    for demo in range(5):
        d = task.demo(lay, demo, _rng(0, ALL_TASKS.index(name), 1, demo))
        assert 15 <= d.fps <= 30 and 60 <= d.n_frames <= 150, (name, demo, d.n_frames)
        assert [p[0] for p in d.phases] == [p.name for p in policies]
        assert d.phases[0][1] == 0 and d.phases[-1][2] == d.n_frames - 1
        assert all(a[2] + 1 == b[1] for a, b in itertools.pairwise(d.phases))
        assert 0 < d.grasp_frame < d.release_frame < d.n_frames - 1
        assert np.allclose(d.T_world_body[: d.grasp_frame + 1], d.T_world_body[0])
        end = d.T_world_body[d.release_frame]
        g = lay.target_geometry
        if g.normal is not None and name != "board_wiping":  # flat on the tilted board
            assert end[:3, 2] @ np.asarray(g.normal) > np.cos(np.deg2rad(1.0))
            assert np.linalg.norm(end[:3, 3] - np.asarray(g.point)) < 0.03


def demonstrated(truth: WorldTruth) -> Execution:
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


def _shifted(ex: Execution, offset: tuple[float, float, float]) -> Execution:
    T = ex.T_world_obj.copy()
    T[ex.grasp_index :, :3, 3] += np.asarray(offset)
    return Execution(ex.t, ex.q, T, ex.grasp_index, ex.release_index, ex.phase)


class _Truths:
    """Cases generated on first use, one per test (a module-wide fixture generating all
    five can exceed the per-test timeout on a loaded machine)."""

    def __init__(self, make: Callable[..., Path]) -> None:
        self.make = make

    def __getitem__(self, task: str) -> WorldTruth:
        return load_truth(self.make(task))


@pytest.fixture(scope="module")
def truths(world_case_cached: Callable[..., Path]) -> _Truths:
    return _Truths(world_case_cached)


@pytest.mark.parametrize("name", NEW_TASKS)
def test_check_accepts_the_demonstration_and_rejects_a_miss(truths: _Truths, name: str) -> None:
    truth = truths[name]
    ex = demonstrated(truth)
    ok = check_task(truth, ex)
    assert ok.success, ok.reasons
    if name == "lid_opening":
        # the lid not opened: the held motion frozen at its start
        T = ex.T_world_obj.copy()
        T[ex.grasp_index :] = T[ex.grasp_index]
        miss = Execution(ex.t, ex.q, T, ex.grasp_index, ex.release_index, ex.phase)
    else:
        miss = _shifted(ex, (0.0, 0.0, 0.03) if name == "board_wiping" else (0.0, 0.2, 0.0))
    bad = check_task(truth, miss)
    assert not bad.success and bad.reasons


def test_stacking_check_rejects_misaligned_edges(truths: _Truths) -> None:
    from scipy.spatial.transform import Rotation

    truth = truths["box_stacking"]
    ex = demonstrated(truth)
    r = ex.release_index
    T = ex.T_world_obj.copy()
    turn = Rotation.from_euler("z", np.deg2rad(30.0)).as_matrix()
    for k in range(r - 5, len(T)):
        T[k, :3, :3] = turn @ T[k, :3, :3]
    bad = check_task(truth, Execution(ex.t, ex.q, T, ex.grasp_index, r, ex.phase))
    assert not bad.success and any("edges not aligned" in m for m in bad.reasons)


def test_tin_check_rejects_a_tin_released_on_its_side(truths: _Truths) -> None:
    from scipy.spatial.transform import Rotation

    truth = truths["tin_on_ramp"]
    ex = demonstrated(truth)
    r = ex.release_index
    T = ex.T_world_obj.copy()
    n = np.asarray(truth.deploy.target_geometry.normal)
    side = Rotation.from_rotvec(np.cross(n, [1.0, 0.0, 0.0]) * (np.pi / 2)).as_matrix()
    for k in range(r - 5, len(T)):
        T[k, :3, :3] = side @ T[k, :3, :3]
        T[k, :3, 3] += n * 0.045
    bad = check_task(truth, Execution(ex.t, ex.q, T, ex.grasp_index, r, ex.phase))
    assert not bad.success, bad.metrics
