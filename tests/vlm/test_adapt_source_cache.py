"""``strep adapt`` keeps the skill's source grounding next to the skill
(:mod:`strep.grounding.source_cache`): the next adapt in a fresh process reads it,
detects only the deployment image, and binds exactly as without it."""

from __future__ import annotations

import shutil

from strep.grounding import memo, source_cache
from strep.stages.adapt import bind

TASK = "bottle_placement"


def _content(binding) -> dict:
    data = binding.model_dump(mode="json")
    data["provenance"].pop("created")
    return data


def test_second_adapt_reads_the_source_grounding_and_binds_the_same(
    count_sift_detections, world_case, skills, tmp_path, monkeypatch
) -> None:
    monkeypatch.delenv("STREP_CACHE", raising=False)
    skill = tmp_path / "skill"
    shutil.copytree(skills(TASK), skill)
    (skill / source_cache.FILE).unlink(missing_ok=True)
    deploy = tmp_path / "deploy"
    shutil.copytree(world_case(TASK) / "deploy", deploy)
    (deploy / "deployment.yaml").unlink(missing_ok=True)
    for m in memo._ALL:  # as a fresh process
        m.clear()
    cold = bind(skill, deploy).binding
    stored = skill / source_cache.FILE
    assert stored.is_file()
    written = stored.stat().st_mtime_ns
    calls = count_sift_detections()
    for m in memo._ALL:
        m.clear()
    warm = bind(skill, deploy).binding
    assert len(calls) == 1  # the deployment image only: the source's came from the file
    assert _content(warm) == _content(cold)
    assert stored.stat().st_mtime_ns == written  # nothing new to write
    monkeypatch.setenv("STREP_CACHE", "0")
    for m in memo._ALL:
        m.clear()
    off = bind(skill, deploy).binding
    assert len(calls) == 3  # both images again
    assert _content(off) == _content(cold)


def test_acquire_stores_the_source_grounding_so_the_first_adapt_detects_once(
    count_sift_detections, world_case, skills, tmp_path, monkeypatch
) -> None:
    monkeypatch.delenv("STREP_CACHE", raising=False)
    skill = tmp_path / "skill"
    shutil.copytree(skills(TASK), skill)  # as `strep acquire` left it
    stored = skill / source_cache.FILE
    assert stored.is_file()
    written = stored.stat().st_mtime_ns
    deploy = tmp_path / "deploy"
    shutil.copytree(world_case(TASK) / "deploy", deploy)
    (deploy / "deployment.yaml").unlink(missing_ok=True)
    calls = count_sift_detections()
    for m in memo._ALL:  # as a fresh process
        m.clear()
    first = bind(skill, deploy).binding
    assert len(calls) == 1  # the deployment image only
    assert stored.stat().st_mtime_ns == written  # acquire stored all the source side
    monkeypatch.setenv("STREP_CACHE", "0")
    for m in memo._ALL:
        m.clear()
    assert _content(bind(skill, deploy).binding) == _content(first)


def test_a_compiles_adapt_prefetches_the_occupancy_its_ground_stage_uses(
    world_case, skills, tmp_path, monkeypatch
) -> None:
    """A first compile's adapt starts the deployment occupancy in a forked child
    (:mod:`strep.grounding.prefetch`); the ground stage takes it: the same
    binding and the same grounding, bit for bit, as computed in process."""
    from dataclasses import fields

    import pytest

    from strep.grounding import prefetch
    from strep.stages import compile as stages

    if not prefetch.available():
        pytest.skip("prefetch needs fork and more than one core")
    monkeypatch.setenv(prefetch.ENV, "1")  # whatever the machine's load
    monkeypatch.setenv("STREP_CACHE_DIR", str(tmp_path / "cache"))
    deploy = tmp_path / "deploy"
    shutil.copytree(world_case(TASK) / "deploy", deploy)
    (deploy / "deployment.yaml").unlink(missing_ok=True)
    inputs = stages.load_inputs(skills(TASK), deploy, stages.CompileSettings())
    bound = stages.resolve_binding(inputs, tmp_path / "out", None)
    assert bound.adapted and len(prefetch._CHILD) == 1
    assert _content(bound.binding) == _content(bind(skills(TASK), deploy).binding)
    in_process = prefetch.scene_occupancy
    allowed = [False]

    def only_when_allowed(*args, **kwargs):
        assert allowed[0], "computed in process although the prefetch had it"
        return in_process(*args, **kwargs)

    monkeypatch.setattr(prefetch, "scene_occupancy", only_when_allowed)
    got = stages.ground(deploy, bound, tmp_path / "out")
    assert not prefetch._CHILD
    allowed[0] = True
    monkeypatch.setenv(prefetch.ENV, "0")
    monkeypatch.setenv("STREP_CACHE", "0")  # not the occupancy the first call stored
    want = stages.ground(deploy, bound, tmp_path / "out")
    for f in fields(want.occupancy):
        a, b = getattr(got.occupancy, f.name), getattr(want.occupancy, f.name)
        assert type(a) is type(b) and (
            a.tobytes() == b.tobytes() if hasattr(a, "tobytes") else a == b
        )
    assert got.points_obj.tobytes() == want.points_obj.tobytes()
    assert (got.contact_offset_m, got.table_z) == (want.contact_offset_m, want.table_z)
