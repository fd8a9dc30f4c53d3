"""The release sweep (:func:`strep.plan.release_clearance.release_sweep`) gives, bit for
bit, what :func:`strep.optimize.gripper_fit.check_fit` at every checked sample gives:
its own-cloud check without approach, built once per sweep, is the same computation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strep.optimize.gripper_fit import check_fit, gripper_hulls
from strep.optimize.robot import load_panda
from strep.plan.release_clearance import EVERY, ReleaseSweep, release_sweep


@pytest.fixture(scope="module")
def hulls():
    return gripper_hulls(load_panda())


class _Plan:
    """The fields of a plan the sweep reads: TCP poses (n, 4, 4) and times (n,)."""

    def __init__(self, tcp: np.ndarray, open_m: float, release: int) -> None:
        n = len(tcp)
        self.t = np.arange(n, dtype=float) * 0.01
        self.tcp = tcp
        self.gripper = np.full(n, open_m)
        self.object_achieved = np.repeat(np.eye(4)[None], n, axis=0)
        self.release_index = release


def _sweep_by_check_fit(plan, hulls, own_world, own_tol_m=0.001) -> ReleaseSweep:
    """The sweep as written before: one ``check_fit`` per checked sample."""
    r = int(plan.release_index)
    open_m = float(np.max(plan.gripper))
    worst = ReleaseSweep(0.0, None, None)
    for i in sorted({*range(r, len(plan.t), EVERY), len(plan.t) - 1}):
        fit = check_fit(
            hulls, plan.tcp[i], open_m, own_world, None, approach_m=0.0, own_tol_m=own_tol_m
        )
        if not fit.fits and fit.own_m > worst.depth_m:
            worst = ReleaseSweep(fit.own_m, fit.own_link, float(plan.t[i]))
    return worst


def _path(rng: np.random.Generator, n: int) -> np.ndarray:
    """A TCP path (n, 4, 4): a random start near the origin, drifting and turning."""
    tcp = np.repeat(np.eye(4)[None], n, axis=0)
    rot = Rotation.from_rotvec(rng.normal(0.0, 1.0, 3))
    turn = Rotation.from_rotvec(rng.normal(0.0, 0.03, 3))
    pos, step = rng.normal(0.0, 0.02, 3), rng.normal(0.0, 0.004, 3)
    for i in range(n):
        tcp[i, :3, :3] = rot.as_matrix()
        tcp[i, :3, 3] = pos
        rot, pos = turn * rot, pos + step
    return tcp


def _case(seed: int) -> tuple[_Plan, np.ndarray]:
    """A random path and a cloud around its start: a slab, a blob and scattered points,
    so some samples see points deep in the hand or a finger and some see none."""
    rng = np.random.default_rng(seed)
    slab = rng.uniform([-0.08, -0.08, 0.0], [0.08, 0.08, 0.004], (800, 3))
    blob = rng.normal(0.0, 0.03, (600, 3))
    far = rng.uniform(-0.5, 0.5, (300, 3))
    cloud = np.vstack([slab, blob, far]) + rng.normal(0.0, 0.01, 3)
    plan = _Plan(_path(rng, 90), float(rng.uniform(0.01, 0.08)), int(rng.integers(0, 30)))
    return plan, cloud


SEEDS = range(12)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_sweep_equals_check_fit_at_every_sample(hulls, seed: int) -> None:
    plan, cloud = _case(seed)
    got = release_sweep(plan, hulls, cloud, np.eye(4))  # type: ignore[arg-type]
    want = _sweep_by_check_fit(plan, hulls, cloud)
    assert got == want  # floats compared exactly
    assert type(got.depth_m) is type(want.depth_m)


def test_the_cases_cover_a_clear_sweep_the_hand_and_a_finger(hulls) -> None:
    links = set()
    for seed in SEEDS:
        plan, cloud = _case(seed)
        links.add(release_sweep(plan, hulls, cloud, np.eye(4)).link)  # type: ignore[arg-type]
    assert None in links and "panda_hand" in links
    assert any(link is not None and "finger" in link for link in links)
