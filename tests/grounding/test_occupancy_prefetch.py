"""The deployment occupancy computed in a forked child (:mod:`strep.grounding.occupancy_prefetch`)
is the in-process one bit for bit, is used only for the same inputs, and leaves no child
behind."""

from __future__ import annotations

import json
import os
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from strep.grounding import occupancy_prefetch as prefetch
from strep.grounding.errors import GroundingError
from strep.grounding.occupancy import SceneOccupancy, scene_occupancy
from strep.grounding.segment import segment_object
from strep.grounding.table import TablePlane, table_plane
from strep.scene import load_scene

DEPLOY = Path(__file__).resolve().parents[2] / "examples" / "bottle_placement" / "deploy"

pytestmark = pytest.mark.skipif(
    not prefetch.enabled(), reason="prefetch needs fork and more than one core"
)


def _inputs():
    """(scene, the bottle's segment, the table plane, a contact plane 5 cm above it)."""
    scene = load_scene(DEPLOY)
    cue = json.loads((DEPLOY / "vlm" / "deploy.json").read_text())["grounding"]["manipulated"]
    mask = segment_object(scene, cue["box"], point=cue.get("point"), cue="bottle")
    table = table_plane(scene)
    lifted = TablePlane(table.point + 0.05 * table.normal, table.normal, table.noise_m)
    return scene, mask, table, (lifted,)


def _same(a: SceneOccupancy, b: SceneOccupancy) -> None:
    for f in fields(SceneOccupancy):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f.name
            assert x.tobytes() == y.tobytes(), f.name
        else:
            assert type(x) is type(y) and x == y, f.name


def _gone(pid: int) -> bool:
    try:
        waited, _ = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True  # reaped: not our child any more
    return waited == pid


def test_the_prefetched_occupancy_is_the_in_process_one(monkeypatch) -> None:
    scene, mask, table, planes = _inputs()
    want = scene_occupancy(scene, exclude=mask, table=table, contact_planes=planes)
    assert prefetch.start(scene, exclude=mask, table=table, contact_planes=planes)
    (child,) = prefetch._PENDING.values()

    def not_here(*args, **kwargs):
        raise AssertionError("computed in process although the child had it")

    monkeypatch.setattr(prefetch, "scene_occupancy", not_here)  # the child has the real one
    again, *_ = _inputs()  # another scene object of the same content, as ground loads it
    got = prefetch.occupancy(again, exclude=mask.copy(), table=table, contact_planes=planes)
    _same(got, want)
    assert not prefetch._PENDING and _gone(child.pid)


def test_other_inputs_are_computed_in_process_and_the_child_ended() -> None:
    scene, mask, table, planes = _inputs()
    assert prefetch.start(scene, exclude=mask, table=table, contact_planes=planes)
    (child,) = prefetch._PENDING.values()
    got = prefetch.occupancy(scene, exclude=mask, table=table)  # without the contact plane
    _same(got, scene_occupancy(scene, exclude=mask, table=table))
    assert not prefetch._PENDING and _gone(child.pid)


def test_a_failing_child_leaves_the_error_to_the_process() -> None:
    scene, mask, table, _ = _inputs()
    wrong = mask[:-1]  # the exclusion mask's shape differs from the depth image's
    assert prefetch.start(scene, exclude=wrong, table=table)
    with pytest.raises(GroundingError, match="exclusion mask"):
        prefetch.occupancy(scene, exclude=wrong, table=table)
    assert not prefetch._PENDING


def test_cancel_ends_the_child_and_a_new_start_replaces_the_old() -> None:
    scene, mask, table, planes = _inputs()
    assert prefetch.start(scene, exclude=mask, table=table)
    (first,) = prefetch._PENDING.values()
    assert prefetch.start(scene, exclude=mask, table=table, contact_planes=planes)
    assert _gone(first.pid) and len(prefetch._PENDING) == 1
    (second,) = prefetch._PENDING.values()
    prefetch.cancel()
    assert not prefetch._PENDING and _gone(second.pid)


def test_off_by_environment(monkeypatch) -> None:
    scene, mask, table, _ = _inputs()
    monkeypatch.setenv(prefetch.ENV, "0")
    assert not prefetch.enabled()
    assert not prefetch.start(scene, exclude=mask, table=table)
    assert not prefetch._PENDING
