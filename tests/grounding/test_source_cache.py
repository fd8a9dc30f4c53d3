"""The source-scene grounding kept next to a skill (:mod:`strep.grounding.source_cache`):
what it puts back is what a fresh computation gives, bit for bit, and a file of other
code, of another scene, unreadable or turned off is ignored."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from strep.grounding import memo, source_cache
from strep.grounding.frames import object_cloud
from strep.grounding.match import SiftMatcher
from strep.grounding.register import register_object
from strep.grounding.segment import segment_object
from strep.grounding.table import table_plane


def _clear() -> None:
    for m in memo._ALL:
        m.clear()


def _register(tabletop):
    src, dep = tabletop["source"], tabletop["deploy"]
    return register_object(src.scene, src.box_of("box"), dep.scene, dep.box_of("box"), label="box")


def _source_values(rendered):
    """The source side of a registration: mask, cloud, table plane, SIFT features."""
    scene = rendered.scene
    mask = segment_object(scene, rendered.box_of("box"), cue="box")
    uv, des = SiftMatcher()._detect(scene.rgb, mask)
    return mask, object_cloud(scene, mask, cue="box"), table_plane(scene), uv, des


def test_restored_entries_equal_a_fresh_computation(
    count_sift_detections, tabletop, tmp_path, monkeypatch
) -> None:
    monkeypatch.delenv("STREP_CACHE", raising=False)
    src = tabletop["source"]
    _clear()
    cold = _register(tabletop)
    fresh = _source_values(src)
    assert source_cache.store(tmp_path, src.scene, {})
    assert (tmp_path / source_cache.FILE).is_file()
    _clear()
    restored = source_cache.restore(tmp_path, src.scene)
    assert {name for name, _ in restored} == {"masks", "clouds", "table", "features"}
    calls = count_sift_detections()
    again = _source_values(src)
    assert not calls  # the source's features came from the file
    for a, b in zip(fresh[:2] + fresh[3:], again[:2] + again[3:], strict=True):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    plane_a, plane_b = fresh[2], again[2]
    assert plane_a.point.tobytes() == plane_b.point.tobytes()
    assert plane_a.normal.tobytes() == plane_b.normal.tobytes()
    assert plane_a.noise_m == plane_b.noise_m
    warm = _register(tabletop)
    assert len(calls) == 1  # only the deployment image is detected
    assert warm.T_dep_src.tobytes() == cold.T_dep_src.tobytes()
    assert (warm.n_matches, warm.n_inliers, warm.rmse_m) == (
        cold.n_matches,
        cold.n_inliers,
        cold.rmse_m,
    )
    # nothing new: the file is not written again
    assert not source_cache.store(tmp_path, src.scene, restored)


def _stored(tabletop, folder: Path) -> Path:
    _clear()
    _register(tabletop)
    assert source_cache.store(folder, tabletop["source"].scene, {})
    _clear()
    return folder / source_cache.FILE


def test_a_file_of_other_code_or_another_scene_is_ignored(tabletop, tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("STREP_CACHE", raising=False)
    src, dep = tabletop["source"], tabletop["deploy"]
    path = _stored(tabletop, tmp_path)
    assert source_cache.restore(tmp_path, dep.scene) == {}  # another scene's file
    monkeypatch.setattr(source_cache, "_fingerprint", lambda: "other code")
    assert source_cache.restore(tmp_path, src.scene) == {}
    assert all(not m.tagged(memo.scene_tags(src.scene)) for m in memo._ALL)
    monkeypatch.undo()
    monkeypatch.delenv("STREP_CACHE", raising=False)
    path.write_bytes(b"not an archive")
    assert source_cache.restore(tmp_path, src.scene) == {}
    path.write_bytes(path.read_bytes()[:10])
    assert source_cache.restore(tmp_path, src.scene) == {}
    # the unreadable file is replaced by a good one on the next store
    _register(tabletop)
    assert source_cache.store(tmp_path, src.scene, {})
    _clear()
    assert source_cache.restore(tmp_path, src.scene)


def test_turned_off_or_unwritable_means_no_file(tabletop, tmp_path, monkeypatch) -> None:
    src = tabletop["source"]
    _clear()
    _register(tabletop)
    monkeypatch.setenv("STREP_CACHE", "0")
    assert not source_cache.store(tmp_path, src.scene, {})
    assert not (tmp_path / source_cache.FILE).exists()
    monkeypatch.delenv("STREP_CACHE")
    missing = tmp_path / "no" / "such" / "skill"
    assert not source_cache.store(missing, src.scene, {})  # skipped silently
    assert source_cache.restore(missing, src.scene) == {}


@pytest.mark.parametrize("name", ["box_depth", "box_depth_grabcut"])
def test_builtin_segmenter_keys_do_not_depend_on_the_process(name: str, monkeypatch) -> None:
    from strep.grounding import segment

    assert segment._factory_token(name) == "builtin"
    monkeypatch.setitem(
        segment.SEGMENTERS.factories, "replaced", lambda: segment.BoxDepthSegmenter()
    )
    assert segment._factory_token("replaced") != "builtin"
    assert np.isscalar(segment._factory_token("replaced"))


def _cue(rendered):
    from strep.skill.models import ManipulatedCue

    vv, uu = np.nonzero(rendered.mask("box"))
    i = int(np.argmin((uu - uu.mean()) ** 2 + (vv - vv.mean()) ** 2))
    box = [int(b) for b in rendered.box_of("box")]
    return ManipulatedCue(label="box", point=[int(uu[i]), int(vv[i])], box=box)


def test_prepare_at_acquisition_leaves_adapt_only_the_deployment(
    count_sift_detections, tabletop, tmp_path, monkeypatch
) -> None:
    from strep.grounding.frames import deployment_object_frame

    monkeypatch.delenv("STREP_CACHE", raising=False)
    src, dep = tabletop["source"], tabletop["deploy"]
    _clear()
    cold = deployment_object_frame(src.scene, _cue(src), dep.scene, _cue(dep))
    _clear()
    assert source_cache.prepare(tmp_path, src.scene, _cue(src))
    _clear()
    assert source_cache.restore(tmp_path, src.scene)
    calls = count_sift_detections()
    warm = deployment_object_frame(src.scene, _cue(src), dep.scene, _cue(dep))
    assert len(calls) == 1  # the deployment image only
    assert warm.T_world_obj.tobytes() == cold.T_world_obj.tobytes()
    assert warm.points_obj.tobytes() == cold.points_obj.tobytes()
    assert warm.contact_offset_m == cold.contact_offset_m
