"""The source reply's phase boundaries checked against the recovered motion: a boundary
put mid-motion moves to the object's nearest rest (with a warning in words), one at a
rest is left as it is, one with no rest near it is kept and said so."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from strep.skill.models import OrientationPolicy, Phase
from strep.transfer.transition import min_jerk
from strep.vlm.consistency import (
    AT_REST_SLACK,
    check_phase_windows,
    keyframe_interval,
    object_speed,
    rest_frames,
)
from strep.vocab import MotionSource, OrientationMode, Reference

FPS = 20.0


def _path(stops: list[np.ndarray], frames: list[int], hold: int = 3) -> tuple[np.ndarray, list]:
    """Poses (N, 4, 4) moving by minimum-jerk segments between ``stops`` (each ``frames``
    long), holding ``hold`` frames at each stop; and the last held frame of each stop
    after the first (the object's rest)."""
    p = [stops[0]] * hold
    ends = []
    for a, b, n in zip(stops[:-1], stops[1:], frames, strict=True):
        s = min_jerk(np.arange(1, n + 1) / n)
        p += [a + (b - a) * x for x in s]
        p += [b] * hold
        ends.append(len(p) - 1)
    T = np.tile(np.eye(4), (len(p), 1, 1))
    T[:, :3, 3] = np.asarray(p)
    return T, ends


def _phases(b: int, n: int) -> list[Phase]:
    return [
        Phase(name="carry", frames=[0, b - 1], motion=MotionSource.transition),
        Phase(
            name="place",
            frames=[b, n - 1],
            motion=MotionSource.retain_video,
            reference=Reference.target,
            orientation=OrientationPolicy(mode=OrientationMode.free),
        ),
    ]


STOPS = [np.array(p, float) for p in ([0, 0, 0], [0, 0, 0.12], [0.3, 0.1, 0.15], [0.3, 0.1, 0.02])]


def test_a_boundary_mid_motion_moves_to_the_nearest_rest_and_says_so() -> None:
    T, ends = _path(STOPS, [14, 16, 18], hold=1)
    n, rest = len(T), ends[1]  # the pause above the target, before the descent
    assert rest in rest_frames(object_speed(T, FPS))
    got = check_phase_windows(_phases(rest + 7, n), T, FPS, search_frames=12)
    assert got.changed
    assert [p.frames for p in got.phases] == [[0, rest], [rest + 1, n - 1]]
    (warning,) = got.warnings
    assert f"at frame {rest + 7}" in warning and f"moved to frame {rest + 1}" in warning
    assert "m/s" in warning


def test_a_boundary_at_a_rest_is_left_as_it_is() -> None:
    T, ends = _path(STOPS, [14, 16, 18], hold=1)
    for b in (ends[1] + 1, ends[1], ends[1] + 3):
        got = check_phase_windows(_phases(b, len(T)), T, FPS, search_frames=12)
        assert not got.changed and not got.warnings
        assert [p.frames for p in got.phases] == [p.frames for p in _phases(b, len(T))]


def test_no_rest_within_the_interval_keeps_the_boundary_with_a_warning() -> None:
    T, ends = _path(STOPS[:2] + STOPS[3:], [14, 60], hold=1)
    b = ends[0] + 30  # in the middle of a long move
    got = check_phase_windows(_phases(b, len(T)), T, FPS, search_frames=5)
    assert not got.changed
    assert [p.frames for p in got.phases] == [p.frames for p in _phases(b, len(T))]
    (warning,) = got.warnings
    assert "does not rest within 5 frames" in warning and "kept" in warning


def test_phases_of_one_motion_source_are_not_checked() -> None:
    T, ends = _path(STOPS, [14, 16, 18], hold=1)
    phases = _phases(ends[1] + 7, len(T))
    phases[0] = phases[1].model_copy(update={"name": "carry", "frames": phases[0].frames})
    got = check_phase_windows(phases, T, FPS, search_frames=12)
    assert not got.changed and not got.warnings


def test_keyframe_interval_is_the_spacing_of_the_shown_keyframes() -> None:
    assert keyframe_interval(92, 8) == 13
    assert keyframe_interval(10, 1) == 9
    assert keyframe_interval(3, 8) == 1


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    lengths=st.lists(st.integers(14, 24), min_size=3, max_size=3),
    tremor=st.floats(0.0, 0.001),
)
def test_a_boundary_at_the_true_pause_passes_in_any_frame(
    seed: int, lengths: list[int], tremor: float
) -> None:
    """Any rigid placement of the scene and a little tremor: the true boundary (the pause
    before the last move) is never moved; a shift by 3-5 frames comes back within 2, or
    stays where the object is already still (the last frames of its braking). Moves last
    14+ frames, so the true pause is the nearest; a shift past half the way to another
    pause snaps to that one (the limit docs/benchmark.md measures)."""
    rng = np.random.default_rng(seed)
    stops = [np.zeros(3), *(rng.uniform(-0.2, 0.2, 3) + np.array([0, 0, 0.1]) for _ in range(3))]
    T, ends = _path(stops, lengths, hold=1)
    G = np.eye(4)
    G[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    G[:3, 3] = rng.uniform(-1, 1, 3)
    T = G @ T
    T[:, :3, 3] += tremor * rng.normal(size=(len(T), 3))
    n, b = len(T), ends[1] + 1
    assert not check_phase_windows(_phases(b, n), T, FPS, search_frames=6).changed
    shift = int(rng.integers(3, 6)) * (1 if rng.random() < 0.5 else -1)
    got = check_phase_windows(_phases(b + shift, n), T, FPS, search_frames=6)
    new = got.phases[1].frames[0]
    rests = rest_frames(object_speed(T, FPS))
    assert np.min(np.abs(rests - (new - 1))) <= AT_REST_SLACK  # it ends at a rest
    assert abs(new - b) <= abs(shift), got.warnings  # and never further than the VLM's


def test_when_in_doubt_the_retained_phase_keeps_more_of_the_demonstration() -> None:
    """A boundary late in the descent is nearer the placement's final rest than the pause
    before the descent; it still moves back to the pause (a later one would hand the whole
    descent to the re-synthesised transition)."""
    T, ends = _path(STOPS, [14, 16, 18], hold=4)
    pause, final = ends[1] - 3, ends[2] - 3  # the first still frame of each stop
    b = pause + 13  # 13 frames after the pause, 6 before the final rest
    assert final - (b - 1) < (b - 1) - pause
    got = check_phase_windows(_phases(b, len(T)), T, FPS, search_frames=14)
    assert pause < got.phases[1].frames[0] <= ends[1] + 1, got.warnings  # in the pause


def test_acquire_moves_a_shifted_boundary_and_says_so(
    world_case: Callable[..., Path], tmp_path: Path
) -> None:
    """A world case whose recorded reply puts apple placement's boundary 6 frames into the
    descent: the skill gets the boundary back at the pause, the warning is printed and kept,
    and the recorded reply stays as the VLM gave it."""
    import json
    import shutil

    from strep.skill import load_skill
    from strep.stages.acquire import acquire, summary
    from strep.world import load_truth

    case = tmp_path / "case"  # a private copy: the fixture's cases are shared, read-only
    shutil.copytree(world_case("apple_placement"), case)
    true_b = load_truth(case).phases[1].frames[0]
    path = case / "source" / "vlm" / "source.json"
    reply = json.loads(path.read_text())
    reply["phases"][0]["frames"][1] = true_b + 5
    reply["phases"][1]["frames"][0] = true_b + 6
    path.write_text(json.dumps(reply))
    result = acquire(case / "source", tmp_path / "skill")
    skill = load_skill(tmp_path / "skill").skill
    assert abs(skill.phases[1].frames[0] - true_b) <= AT_REST_SLACK + 1
    assert skill.phases[0].frames[1] == skill.phases[1].frames[0] - 1
    (check,) = skill.provenance.motion["vlm_checks"]
    assert f"at frame {true_b + 6}" in check and "moved to frame" in check
    assert check in summary(result)["WARNING"]
    kept = json.loads((tmp_path / "skill" / "source" / "vlm" / "source.json").read_text())
    assert kept["phases"][1]["frames"][0] == true_b + 6
