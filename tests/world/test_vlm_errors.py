"""The imperfect-VLM error levels: exact replies unchanged, worse levels perturb phases,
cue pixels, policies and pointing, and every perturbed reply is still a valid reply."""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from strep.errors import StrepInputError
from strep.skill.models import DeployReply, GraspReply, SourceReply
from strep.world import generate_case, load_truth
from strep.world.case import WorldNoise
from strep.world.vlm_errors import VLM_LEVELS, VlmErrors, perturb, shift_boundaries


@settings(max_examples=60, deadline=None)
@given(
    cuts=st.lists(st.integers(3, 40), min_size=1, max_size=4),
    shift=st.integers(0, 6),
    shared=st.booleans(),
    seed=st.integers(0, 10_000),
)
def test_shifted_windows_stay_ordered_and_long_enough(
    cuts: list[int], shift: int, shared: bool, seed: int
) -> None:
    windows, start = [], 0
    for n in cuts:
        windows.append([start, start + n])
        start = start + n + (0 if shared else 1)
    n_frames = windows[-1][1] + 1
    out = shift_boundaries(
        windows,
        VlmErrors(keyframe_step=5, phase_shift_keyframes=shift),
        np.random.default_rng(seed),
        n_frames,
    )
    assert out[0][0] == windows[0][0] and out[-1][1] == windows[-1][1]
    for a1, b1 in out:
        assert b1 - a1 >= 1
    for (_, b), (a, _) in itertools.pairwise(out):
        assert a - b == (0 if shared else 1)


def _replies(case: Path) -> tuple[SourceReply, DeployReply, GraspReply]:
    read = lambda p: json.loads((case / p).read_text())  # noqa: E731
    return (
        SourceReply.model_validate(read("source/vlm/source.json")),
        DeployReply.model_validate(read("deploy/vlm/deploy.json")),
        GraspReply.model_validate(read("deploy/vlm/grasps.json")),
    )


def test_exact_changes_nothing_and_severe_changes_what_it_says(
    world_case_cached: Callable[..., Path],
) -> None:
    src, dep, grs = _replies(world_case_cached("bottle_placement"))
    n = max(p.frames[1] for p in src.phases) + 1
    same = perturb(
        src,
        dep,
        grs,
        VLM_LEVELS["exact"],
        np.random.default_rng(0),
        n_frames=n,
        image_size=(640, 480),
    )
    assert same[0] == src and same[1] == dep and same[2] == grs and not same[3]
    changed = 0
    for seed in range(6):
        s2, d2, g2, log = perturb(
            src,
            dep,
            grs,
            VLM_LEVELS["severe"],
            np.random.default_rng(seed),
            n_frames=n,
            image_size=(640, 480),
        )
        SourceReply.model_validate(s2.model_dump(mode="json"))  # still valid replies
        GraspReply.model_validate(g2.model_dump(mode="json"))
        assert s2.grounding.manipulated.point != src.grounding.manipulated.point or log
        changed += bool(log)
        if any("orientation" in line for line in log):
            assert any(
                a.orientation != b.orientation
                for a, b in zip(s2.phases + d2.phases, src.phases + dep.phases, strict=True)
            )
    assert changed == 6


def test_a_severe_case_records_its_errors(tmp_path: Path) -> None:
    generate_case("bottle_placement", tmp_path / "c", noise=WorldNoise(vlm="severe"), seed=3)
    truth = load_truth(tmp_path / "c")
    assert truth.demo_params["vlm_level"] == "severe"
    assert isinstance(truth.demo_params["vlm_errors"], list)


def test_an_unknown_level_is_refused(tmp_path: Path) -> None:
    with pytest.raises(StrepInputError, match="VLM error level"):
        generate_case("bottle_placement", tmp_path / "c", noise=WorldNoise(vlm="awful"))


def _cues(r: SourceReply | DeployReply) -> list:
    g = r.grounding.model_dump(mode="json")
    return [g["manipulated"]["point"], g["target"]]


def test_one_kind_applies_exactly_that_part_of_the_full_level(
    world_case_cached: Callable[..., Path],
) -> None:
    """``severe-<kind>`` makes the full level's errors of that kind and nothing else: the
    per-kind logs partition the full log, and every field is the full level's or exact."""
    src, dep, grs = _replies(world_case_cached("bottle_placement"))
    n = max(p.frames[1] for p in src.phases) + 1

    def run(level: str, seed: int) -> tuple[SourceReply, DeployReply, GraspReply, list[str]]:
        return perturb(
            src,
            dep,
            grs,
            VLM_LEVELS[level],
            np.random.default_rng(seed),
            n_frames=n,
            image_size=(640, 480),
        )

    for seed in range(8):
        full = run("severe", seed)
        parts = {k: run(f"severe-{k}", seed) for k in ("windows", "cues", "policy", "grasp")}
        assert sorted(full[3]) == sorted(line for p in parts.values() for line in p[3])
        w, c, p, g = parts["windows"], parts["cues"], parts["policy"], parts["grasp"]
        assert [x.frames for x in w[0].phases] == [x.frames for x in full[0].phases]
        assert _cues(w[0]) == _cues(src) and w[2] == grs
        assert _cues(c[0]) == _cues(full[0]) and _cues(c[1]) == _cues(full[1])
        assert [x.frames for x in c[0].phases] == [x.frames for x in src.phases]
        assert [x.orientation for x in p[0].phases + p[1].phases] == [
            x.orientation for x in full[0].phases + full[1].phases
        ]
        assert _cues(p[0]) == _cues(src) and p[2] == grs
        assert g[2] == full[2] and _cues(g[1]) == _cues(dep)
        assert [x.orientation for x in g[1].phases] == [x.orientation for x in dep.phases]


def test_an_unknown_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="kind"):
        VlmErrors(only="colours")
    assert not VLM_LEVELS["severe-windows"].exact and VLM_LEVELS["exact"].exact
