"""A first compile's deployment grounding computed in a forked child
(:mod:`strep.grounding.prefetch`): the values are the in-process ones bit for bit, used
only for the same inputs, and no child is left behind."""

from __future__ import annotations

import json
import os
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from strep.grounding import frames, grasps, memo, prefetch, register
from strep.grounding.errors import GroundingError
from strep.grounding.lift import mask_points
from strep.grounding.occupancy import scene_occupancy
from strep.grounding.segment import segment_object
from strep.grounding.table import TablePlane, table_plane
from strep.scene import load_scene
from strep.skill import validate_reply

DEPLOY = Path(__file__).resolve().parents[2] / "examples" / "bottle_placement" / "deploy"

pytestmark = pytest.mark.skipif(
    not prefetch.available(), reason="prefetch needs fork and more than one core"
)


@pytest.fixture(autouse=True)
def _always(monkeypatch) -> None:
    """Fork whatever the machine's load (the default waits for an idle core)."""
    monkeypatch.setenv(prefetch.ENV, "1")


def _inputs():
    """(scene, the bottle's segment, the table plane, a contact plane 5 cm above it)."""
    scene = load_scene(DEPLOY)
    cue = json.loads((DEPLOY / "vlm" / "deploy.json").read_text())["grounding"]["manipulated"]
    mask = segment_object(scene, cue["box"], point=cue.get("point"), cue="bottle")
    table = table_plane(scene)
    lifted = TablePlane(table.point + 0.05 * table.normal, table.normal, table.noise_m)
    return scene, mask, table, (lifted,)


def _same_fields(a, b) -> None:
    """Every field of two dataclasses equal: arrays by dtype, shape and bytes, models by
    their dump, the rest by ``==`` and type."""
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            _same_array(x, y)
        elif hasattr(x, "model_dump"):
            assert x.model_dump() == y.model_dump(), f.name
        else:
            assert type(x) is type(y) and x == y, f.name


def _same_array(x: np.ndarray, y: np.ndarray) -> None:
    assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


def _gone(pid: int) -> bool:
    try:
        waited, _ = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True  # reaped: not our child any more
    return waited == pid


def _fail(*args, **kwargs):
    raise AssertionError("computed in process although the child had it")


def _clear_memos() -> None:
    for m in memo._ALL:
        m.clear()


def test_the_prefetched_values_are_the_in_process_ones(monkeypatch) -> None:
    scene, mask, table, planes = _inputs()
    want_occ = scene_occupancy(scene, exclude=mask, table=table, contact_planes=planes)
    want_cloud = frames.object_cloud(scene, mask, cue="bottle")
    D = register.voxel_down_sample(mask_points(scene, mask), register.REFINE_VOXEL_M)
    want_normals = register.estimate_normals(
        D, radius=register.NORMAL_RADIUS_M, max_nn=register.NORMAL_MAX_NN
    )
    reply = validate_reply("grasps", (DEPLOY / "vlm" / "grasps.json").read_bytes(), origin="g")
    want_grasps = grasps.grasp_candidates(scene, reply, mask)
    _clear_memos()
    started = prefetch.start_deployment(
        scene, mask=mask, table=table, contact_planes=planes, grasps=reply
    )
    assert started
    (child,) = prefetch._CHILD
    assert child.reader is not None
    child.reader.join()  # all three sent (the consumers below do not wait for two of them)
    # the child has the real functions; in process, only the look-ups may run now
    monkeypatch.setattr(prefetch, "scene_occupancy", _fail)
    monkeypatch.setattr(register, "estimate_normals", _fail)
    monkeypatch.setattr(frames, "mask_points", _fail)
    monkeypatch.setattr(grasps, "_grasp", _fail)
    _same_array(register.refine_normals(D), want_normals)
    again, *_ = _inputs()  # another scene object of the same content, as ground loads it
    _clear_memos()
    _same_array(frames.object_cloud(again, mask.copy(), cue="bottle"), want_cloud)
    got_grasps = grasps.grasp_candidates(again, reply, mask.copy())
    assert len(got_grasps) == len(want_grasps) > 0
    for a, b in zip(got_grasps, want_grasps, strict=True):
        _same_fields(a, b)
    got = prefetch.occupancy(again, exclude=mask.copy(), table=table, contact_planes=planes)
    _same_fields(got, want_occ)
    assert not prefetch._CHILD and _gone(child.pid)


def test_other_inputs_are_computed_in_process_and_the_child_ended() -> None:
    scene, mask, table, planes = _inputs()
    assert prefetch.start_deployment(scene, mask=mask, table=table, contact_planes=planes)
    (child,) = prefetch._CHILD
    got = prefetch.occupancy(scene, exclude=mask, table=table)  # without the contact plane
    _same_fields(got, scene_occupancy(scene, exclude=mask, table=table))
    assert not prefetch._CHILD and _gone(child.pid)


def test_a_failing_job_leaves_the_error_to_the_process() -> None:
    scene, mask, table, _ = _inputs()
    wrong = mask[:-1]  # the mask's shape differs from the depth image's
    assert prefetch.start_deployment(scene, mask=wrong, table=table)
    with pytest.raises(GroundingError, match="exclusion mask"):
        prefetch.occupancy(scene, exclude=wrong, table=table)
    assert not prefetch._CHILD


def test_cancel_ends_the_child_and_a_new_start_replaces_the_old() -> None:
    scene, mask, table, planes = _inputs()
    assert prefetch.start_deployment(scene, mask=mask, table=table)
    (first,) = prefetch._CHILD
    assert prefetch.start_deployment(scene, mask=mask, table=table, contact_planes=planes)
    assert _gone(first.pid) and len(prefetch._CHILD) == 1
    (second,) = prefetch._CHILD
    prefetch.cancel()
    assert not prefetch._CHILD and _gone(second.pid)
    assert prefetch.take("anything") is prefetch.MISSING


def test_off_by_environment(monkeypatch) -> None:
    scene, mask, table, _ = _inputs()
    monkeypatch.setenv(prefetch.ENV, "0")
    assert not prefetch.enabled()
    assert not prefetch.start_deployment(scene, mask=mask, table=table)
    assert not prefetch._CHILD


def test_by_default_only_while_a_core_is_idle(monkeypatch) -> None:
    monkeypatch.delenv(prefetch.ENV)
    monkeypatch.setattr(prefetch, "_idle_core", lambda: False)
    assert not prefetch.enabled()
    monkeypatch.setattr(prefetch, "_idle_core", lambda: True)
    assert prefetch.enabled()
