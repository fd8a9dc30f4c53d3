"""build_reference: phase-wise assembly of tau-hat^d and PhaseSpec resolution."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.errors import StrepInputError
from strep.geometry.se3 import invert, make_pose, rotation_about, rotation_angle
from strep.geometry.target import Target
from strep.geometry.testing import poses
from strep.motion.synthetic import scripted_motion
from strep.skill.models import AxisConstraint, OrientationPolicy, Phase
from strep.transfer.build import build_reference
from strep.transfer.transition import min_jerk, transition_phase
from strep.vocab import MotionSource, OrientationMode, Reference, Relation

FPS = 30.0
T0_SRC = make_pose(np.eye(3), [0.5, 0.05, 0.06])
T_SRC = T0_SRC @ scripted_motion(90, FPS)


def _phase(name: str, a: int, b: int, motion: str, reference: str | None = None) -> Phase:
    return Phase(name=name, frames=[a, b], motion=MotionSource(motion), reference=reference)


def _axis_policy(
    ref: str, *, direction: list[float] | None = None, fixed: bool = False
) -> OrientationPolicy:
    return OrientationPolicy(
        mode=OrientationMode.axis_constrained,
        axis=AxisConstraint(object_axis=[0, 0, 1.0], reference=ref, direction=direction),
        residual="fixed_from_video" if fixed else "free",
    )


RETAIN_ONLY = [
    _phase("grab", 0, 19, "retain_video", "phase_initial"),
    _phase("place", 20, 59, "retain_video", "target"),
    _phase("shake", 60, 89, "retain_video", "phase_initial"),
]
WITH_TRANSITION = [
    _phase("approach", 0, 24, "transition"),
    _phase("place", 25, 59, "retain_video", "target"),
    _phase("move", 60, 69, "transition"),
    _phase("shake", 70, 89, "retain_video", "phase_initial"),
]
PN = Target("point_normal", point=np.array([0.6, 0.1, 0.0]), normal=np.array([0, 0, 1.0]))
SIX = Target("full_6D_pose", pose=make_pose(rotation_about([0, 0, 1.0], 0.3), [0.6, 0.1, 0.0]))


def test_deployment_equal_to_source_gives_back_the_source() -> None:
    for tgt in (PN, SIX):
        ref = build_reference(T_SRC, RETAIN_ONLY, [None] * 3, tgt.kind, tgt, tgt, T_SRC[0], fps=FPS)
        np.testing.assert_allclose(ref.T_world_obj, T_SRC, atol=1e-9)
        assert ref.n_samples == 90 and ref.first_frame == 0
        np.testing.assert_array_equal(ref.phase, np.repeat([0, 1, 2], [20, 40, 30]))


@settings(max_examples=25, deadline=None)
@given(st.floats(min_value=-3.1, max_value=3.1), poses())
def test_full_6D_pose_reference_moves_with_the_deployment_scene(
    angle: float, shift: np.ndarray
) -> None:
    M = make_pose(rotation_about([0, 0, 1.0], angle), shift[:3, 3])
    moved_tgt = Target("full_6D_pose", pose=M @ SIX.pose)
    args = (T_SRC, WITH_TRANSITION, [None] * 4, "full_6D_pose", SIX)
    T0d = make_pose(rotation_about([0, 0, 1.0], 0.4), [0.4, -0.1, 0.06])
    base = build_reference(*args, SIX, T0d, fps=FPS)
    moved = build_reference(*args, moved_tgt, M @ T0d, fps=FPS)
    np.testing.assert_allclose(moved.T_world_obj, M @ base.T_world_obj, atol=1e-8)


def test_transitions_connect_the_phases_smoothly() -> None:
    T0d = make_pose(rotation_about([0, 0, 1.0], 0.5), [0.4, -0.1, 0.06])
    tgt = Target("point_normal", point=np.array([0.55, -0.2, 0.0]), normal=np.array([0, 0.1, 1.0]))
    ref = build_reference(T_SRC, WITH_TRANSITION, [None] * 4, "point_normal", PN, tgt, T0d, fps=FPS)
    T = ref.T_world_obj
    np.testing.assert_allclose(T[0], T0d, atol=1e-12)  # first transition starts at rest at T^d(0)
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    src_step = np.linalg.norm(np.diff(T_SRC[:, :3, 3], axis=0), axis=1)
    # No jumps at phase boundaries: every step is within the transition/source speeds.
    assert step.max() < max(src_step.max(), 0.02) * 1.5
    # The second transition ends just before the phase_initial entry, which carries the
    # source displacement across the transition: T(70) = T(59) T^s(59)^-1 T^s(70).
    np.testing.assert_allclose(T[70], T[59] @ invert(T_SRC[59]) @ T_SRC[70], atol=1e-9)
    assert rotation_angle(T[69, :3, :3], T[70, :3, :3]) < np.radians(2)
    # The retain_video phase follows the point_normal rule.
    assert ref.phases[1].reference is Reference.target and ref.phases[0].reference is None


def test_transition_phase_is_minimum_jerk() -> None:
    Ta = make_pose(np.eye(3), [0, 0, 0])
    Tb = make_pose(rotation_about([0, 0, 1.0], 1.0), [0.3, 0, 0])
    rest = transition_phase(Ta, Tb, 10, starts_at_rest=True)
    assert rest.shape == (10, 4, 4)
    np.testing.assert_allclose(rest[0], Ta)
    np.testing.assert_allclose(rest[:, 0, 3], 0.3 * min_jerk(np.arange(10) / 10))
    later = transition_phase(Ta, Tb, 9, starts_at_rest=False)
    np.testing.assert_allclose(later[4, 0, 3], 0.15)  # s = 0.5 in the middle
    np.testing.assert_allclose(rotation_angle(Ta[:3, :3], later[4, :3, :3]), 0.5)
    np.testing.assert_allclose(min_jerk(np.array([0.0, 0.5, 1.0])), [0, 0.5, 1])


def test_phase_specs_resolve_the_axis_reference() -> None:
    tgt = Target("point_normal", point=np.zeros(3), normal=np.array([0, 1.0, 1.0]) / np.sqrt(2))
    policies = [
        None,
        _axis_policy("target", fixed=True),
        _axis_policy("world", direction=[0, 0, -1.0]),
        _axis_policy("phase_entry"),
    ]
    ref = build_reference(
        T_SRC, WITH_TRANSITION, policies, "point_normal", PN, tgt, T_SRC[0], fps=FPS
    )
    s0, s1, s2, s3 = ref.phases
    assert s0.mode is OrientationMode.free and s0.axis_world is None
    assert s0.position_weight == 0.03 and s1.position_weight == 1.0
    np.testing.assert_allclose(s1.axis_object, [0, 0, 1])
    np.testing.assert_allclose(s1.axis_world, tgt.normal)
    assert s1.fixed_residual and s1.relation is Relation.aligned and s1.frames == (25, 59)
    np.testing.assert_allclose(s2.axis_world, [0, 0, -1])
    entry = ref.T_world_obj[ref.phase_slice(3)][0]
    np.testing.assert_allclose(s3.axis_world, entry[:3, :3] @ [0, 0, 1.0])
    six = build_reference(
        T_SRC,
        WITH_TRANSITION,
        [None, _axis_policy("target"), None, None],
        "full_6D_pose",
        SIX,
        SIX,
        T_SRC[0],
        fps=FPS,
    )
    np.testing.assert_allclose(six.phases[1].axis_world, SIX.pose[:3, 2])


def test_bad_input_is_a_clear_error() -> None:
    pt = Target("point", point=np.zeros(3))
    with pytest.raises(StrepInputError, match="needs a target with a direction"):
        build_reference(
            T_SRC,
            WITH_TRANSITION,
            [None, _axis_policy("target"), None, None],
            "point",
            pt,
            pt,
            T_SRC[0],
            fps=FPS,
        )
    gap = [
        _phase("a", 0, 9, "retain_video", "target"),
        _phase("b", 11, 20, "retain_video", "target"),
    ]
    with pytest.raises(StrepInputError, match="contiguous"):
        build_reference(T_SRC, gap, [None, None], "point", pt, pt, T_SRC[0], fps=FPS)
    late = [_phase("a", 0, 95, "retain_video", "target")]
    with pytest.raises(StrepInputError, match="outside the source trajectory"):
        build_reference(T_SRC, late, [None], "point", pt, pt, T_SRC[0], fps=FPS)
    dangling = [_phase("a", 0, 9, "retain_video", "target"), _phase("b", 10, 20, "transition")]
    with pytest.raises(StrepInputError, match="followed by a retain_video"):
        build_reference(T_SRC, dangling, [None, None], "point", pt, pt, T_SRC[0], fps=FPS)
    with pytest.raises(StrepInputError, match="2 orientation policies for 3 phases"):
        build_reference(T_SRC, RETAIN_ONLY, [None, None], "point", pt, pt, T_SRC[0], fps=FPS)
    with pytest.raises(StrepInputError, match="skill's geometry is plane"):
        build_reference(T_SRC, RETAIN_ONLY, [None] * 3, "plane", pt, pt, T_SRC[0], fps=FPS)
    with pytest.raises(StrepInputError, match=r"\(N, 4, 4\)"):
        build_reference(T_SRC[0], RETAIN_ONLY, [None] * 3, "point", pt, pt, T_SRC[0], fps=FPS)


def test_plane_reference_keeps_the_contact_face_on_the_plane() -> None:
    src = Target("plane", point=np.zeros(3), normal=np.array([0, 0, 1.0]))
    dep = Target(
        "plane",
        point=np.array([0, 0, 0.3]),
        normal=np.array([0.2, 0, 1.0]) / np.hypot(0.2, 1),
    )
    phases = [
        _phase("approach", 0, 29, "transition"),
        _phase("wipe", 30, 89, "retain_video", "target"),
    ]
    ref = build_reference(
        T_SRC,
        phases,
        [None, None],
        "plane",
        src,
        dep,
        T_SRC[0],
        fps=FPS,
        contact_offset_m=0.06,
        press_depth_m=0.003,
    )
    wipe = ref.T_world_obj[ref.phase_slice(1)]
    np.testing.assert_allclose((wipe[:, :3, 3] - dep.point) @ dep.normal, 0.057, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(min_value=1, max_value=25), st.sampled_from(list(Reference))),
        min_size=1,
        max_size=5,
    ),
    st.sampled_from([PN, SIX]),
)
def test_any_retain_video_phase_split_gives_back_the_source(
    split: list[tuple[int, Reference]], tgt: Target
) -> None:
    phases, a = [], 0
    for k, (length, ref) in enumerate(split):
        b = min(a + length - 1, 89)
        phases.append(_phase(f"p{k}", a, b, "retain_video", ref.value))
        a = b + 1
        if a > 89:
            break
    ref_ = build_reference(
        T_SRC, phases, [None] * len(phases), tgt.kind, tgt, tgt, T_SRC[0], fps=FPS
    )
    np.testing.assert_allclose(ref_.T_world_obj, T_SRC[: phases[-1].frames[1] + 1], atol=1e-9)
    assert ref_.n_samples == phases[-1].frames[1] + 1
