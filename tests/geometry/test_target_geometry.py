"""Target (Gamma_g): file-model conversion, validation, rigid motion."""

from __future__ import annotations

import numpy as np
import pytest

from strep.errors import StrepInputError
from strep.geometry.se3 import make_pose, rotation_about
from strep.geometry.target import Target
from strep.skill.models import TargetGeometry

M = make_pose(rotation_about([0, 0, 1.0], 0.7), [0.1, -0.2, 0.3])


@pytest.mark.parametrize(
    "target",
    [
        Target("point", point=[0.5, 0.1, 0.0]),  # type: ignore[arg-type]
        Target("point_normal", point=np.array([0.5, 0.1, 0.0]), normal=np.array([0, 0, 1.0])),
        Target("plane", point=np.zeros(3), normal=np.array([0, 0.6, 0.8])),
        Target("axis", point=np.array([0.7, 0.2, 0]), direction=np.array([0, 0, 1.0])),
        Target("full_6D_pose", pose=M),
    ],
)
def test_model_roundtrip_and_rigid_motion(target: Target) -> None:
    back = Target.from_model(target.kind, target.to_model())
    assert back.missing() == [] and target.missing() == []
    np.testing.assert_allclose(back.reference_point, target.reference_point, atol=1e-9)
    moved = target.transformed(M)
    np.testing.assert_allclose(moved.reference_point, M[:3, :3] @ target.reference_point + M[:3, 3])
    if target.axis_vector is not None:
        assert moved.axis_vector is not None
        np.testing.assert_allclose(moved.axis_vector, M[:3, :3] @ target.axis_vector, atol=1e-12)
    assert isinstance(target.reference_point, np.ndarray)


def test_missing_keys_are_input_errors() -> None:
    with pytest.raises(StrepInputError, match="needs point, normal; missing: normal"):
        Target.from_model("plane", TargetGeometry(point=[0, 0, 0]))
    with pytest.raises(StrepInputError, match="missing: origin"):
        Target.from_model("axis", TargetGeometry(point=[0, 0, 0], direction=[0, 0, 1]))
    with pytest.raises(StrepInputError, match="zero vector"):
        Target.from_model(
            "point_normal", TargetGeometry.model_construct(point=[0, 0, 0], normal=[0, 0, 0])
        )
    with pytest.raises(StrepInputError, match="no reference point"):
        _ = Target("point").reference_point
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        Target("point", point=np.zeros(2))
    assert Target("axis", point=np.zeros(3)).missing() == ["direction"]
