"""The initial guess's orientation targets (issue 18, cand29): the shortcut for a knot
whose orientation already holds its phase's axis (:func:`_next_target`) gives
:func:`_constrained_target`'s value bit for bit, and it is taken where it applies
(else the test of equality would pass with the shortcut never used)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from strep.optimize.sqp import _axis_held, _constrained_target, _held_axes, _next_target
from strep.transfer.reference import PhaseSpec
from strep.vocab import MotionSource, OrientationMode, Relation


def _spec(mode: OrientationMode, relation: Relation | None, fixed: bool = False) -> PhaseSpec:
    return PhaseSpec(
        name="p",
        motion=MotionSource.retain_video,
        mode=mode,
        axis_object=np.array([0.0, 0.1, 1.0]),
        axis_world=np.array([0.002, 0.0015, 0.99]),
        relation=relation,
        fixed_residual=fixed,
    )


SPECS = [
    _spec(OrientationMode.axis_constrained, Relation.aligned),
    _spec(OrientationMode.axis_constrained, Relation.anti_aligned),
    _spec(OrientationMode.axis_constrained, Relation.perpendicular),
    _spec(OrientationMode.axis_constrained, Relation.aligned, fixed=True),
    _spec(OrientationMode.full_tracking, None),
    _spec(OrientationMode.free, None),
]


@pytest.mark.parametrize(
    "spec", SPECS, ids=lambda s: f"{s.mode.value}-{s.relation}-{s.fixed_residual}"
)
def test_chained_targets_equal_the_full_computation_bit_for_bit(spec: PhaseSpec) -> None:
    """Chains of 60 knots from random orientations (and ones that already hold the axis,
    exactly or within 1e-12 rad): the guess's step (shortcut, else the full target) and
    the full target agree exactly at every knot."""
    rng = np.random.default_rng(7)
    R_ref = Rotation.random(random_state=3).as_matrix()
    held = 0
    for trial in range(40):
        R_full = Rotation.random(random_state=trial).as_matrix()
        if trial % 2:  # start on the axis: the full target of a random orientation
            R_full = _constrained_target(R_full, spec, R_ref)
            tiny = Rotation.from_rotvec(rng.standard_normal(3) * 1e-12).as_matrix()
            R_full = tiny @ R_full if trial % 4 == 1 else R_full
        R_fast = R_full.copy()
        axes = _held_axes(spec)
        for _ in range(60):
            R_full = _constrained_target(R_full, spec, R_ref)
            held += _axis_held(R_fast, axes)
            R_fast = _next_target(R_fast, spec, axes, R_ref)
            assert np.array_equal(R_fast, R_full)
            assert np.array_equal(np.signbit(R_fast), np.signbit(R_full))
    fixed_axis = spec.relation in (Relation.aligned, Relation.anti_aligned) and not (
        spec.fixed_residual
    )
    if spec.mode == OrientationMode.axis_constrained and fixed_axis:
        assert held > 40 * 50  # after its first knot each chain holds the axis
    else:
        assert held == 0 and _held_axes(spec) is None


def test_a_turned_orientation_is_not_taken_for_one_holding_the_axis() -> None:
    """The shortcut answers False off the axis (1e-6 rad is a rotation R_min applies),
    for a reversed axis, and for non-finite orientations."""
    spec = SPECS[0]
    axes = _held_axes(spec)
    R = _constrained_target(np.eye(3), spec, np.eye(3))
    assert _axis_held(R, axes)
    assert not _axis_held(Rotation.from_rotvec([1e-6, 0.0, 0.0]).as_matrix() @ R, axes)
    assert not _axis_held(Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix() @ R, axes)
    assert not _axis_held(np.full((3, 3), np.nan), axes)
