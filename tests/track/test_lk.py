"""The classical tracker on videos made here with known motion and an occluder."""

from __future__ import annotations

import numpy as np
import pytest

from strep.errors import StrepInputError
from strep.track import available_trackers, get_tracker
from strep.track.lk import LKTracker


@pytest.fixture(scope="module")
def tracked(synth_video):  # type: ignore[no-untyped-def]
    return LKTracker()(synth_video.frames, synth_video.mask0)


def test_registry_has_the_classical_default() -> None:
    assert "lk" in available_trackers()
    assert isinstance(get_tracker("lk"), LKTracker)
    with pytest.raises(StrepInputError, match="unknown tracker"):
        get_tracker("nope")


def test_object_tracks_follow_the_true_motion(synth_video, tracked) -> None:  # type: ignore[no-untyped-def]
    obj = tracked.on_object
    assert obj.sum() >= 50
    truth = synth_video.object_truth(tracked.uv[0, obj].astype(float))
    err = np.linalg.norm(tracked.uv[:, obj] - truth, axis=-1)
    vis = tracked.visible[:, obj]
    # 80 px of translation and 20 deg of rotation over 40 frames: chained LK drifts a
    # little (about 0.015 px per frame), never by pixels
    assert np.median(err[vis]) < 0.4
    assert np.percentile(err[vis], 90) < 1.2
    assert np.median(err[-1][vis[-1]]) < 0.8


def test_background_tracks_stay_put(synth_video, tracked) -> None:  # type: ignore[no-untyped-def]
    bg = ~tracked.on_object
    assert bg.sum() >= 20
    err = np.linalg.norm(tracked.uv[:, bg] - tracked.uv[0, bg], axis=-1)
    assert np.median(err[tracked.visible[:, bg]]) < 0.2


def test_occluded_tracks_are_flagged_and_come_back(synth_video, tracked) -> None:  # type: ignore[no-untyped-def]
    obj = np.nonzero(tracked.on_object)[0]
    truth = synth_video.object_truth(tracked.uv[0, obj].astype(float))
    u = np.clip(np.rint(truth[..., 0]).astype(int), 0, synth_video.occ.shape[2] - 1)
    v = np.clip(np.rint(truth[..., 1]).astype(int), 0, synth_video.occ.shape[1] - 1)
    hidden = synth_video.occ[np.arange(len(truth))[:, None], v, u]  # (T, K)
    assert hidden.sum() > 100
    # hidden entries a pixel or more inside the bar are reported invisible
    assert tracked.visible[:, obj][hidden].mean() < 0.1
    # most tracks the bar hid are re-acquired once it is gone, with their frame-0 identity
    was_hidden = hidden.any(axis=0)
    back = tracked.visible[-1, obj][was_hidden]
    assert back.mean() > 0.7
    err_end = np.linalg.norm(tracked.uv[-1, obj] - truth[-1], axis=-1)[
        was_hidden & tracked.visible[-1, obj]
    ]
    assert np.median(err_end) < 0.8
    assert tracked.info["reacquired"] > 0


def test_deterministic(synth_video, tracked) -> None:  # type: ignore[no-untyped-def]
    again = LKTracker()(synth_video.frames, synth_video.mask0)
    assert np.array_equal(again.uv, tracked.uv)
    assert np.array_equal(again.visible, tracked.visible)


def test_bad_inputs_are_named(synth_video) -> None:  # type: ignore[no-untyped-def]
    trk = LKTracker()
    with pytest.raises(StrepInputError, match="uint8"):
        trk(synth_video.frames.astype(float), synth_video.mask0)
    with pytest.raises(StrepInputError, match="object mask"):
        trk(synth_video.frames, synth_video.mask0[:10])
    blank = np.zeros_like(synth_video.frames)
    with pytest.raises(StrepInputError, match="trackable features"):
        trk(blank, synth_video.mask0)
