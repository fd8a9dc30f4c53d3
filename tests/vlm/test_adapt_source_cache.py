"""``strep adapt`` keeps the skill's source grounding next to the skill
(:mod:`strep.grounding.source_cache`): the next adapt in a fresh process reads it,
detects only the deployment image, and binds exactly as without it."""

from __future__ import annotations

import shutil

from strep.grounding import memo, source_cache
from strep.grounding.match import SiftMatcher
from strep.stages.adapt import bind

TASK = "bottle_placement"


def _content(binding) -> dict:
    data = binding.model_dump(mode="json")
    data["provenance"].pop("created")
    return data


def _count_detections(monkeypatch) -> list[int]:
    """One entry per SIFT detection run from now on (not served from a memo or the file)."""
    calls: list[int] = []
    fresh = SiftMatcher._detect_now

    def counted(self, rgb, mask):
        calls.append(1)
        return fresh(self, rgb, mask)

    monkeypatch.setattr(SiftMatcher, "_detect_now", counted)
    return calls


def test_second_adapt_reads_the_source_grounding_and_binds_the_same(
    world_case, skills, tmp_path, monkeypatch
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
    calls = _count_detections(monkeypatch)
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
    world_case, skills, tmp_path, monkeypatch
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
    calls = _count_detections(monkeypatch)
    for m in memo._ALL:  # as a fresh process
        m.clear()
    first = bind(skill, deploy).binding
    assert len(calls) == 1  # the deployment image only
    assert stored.stat().st_mtime_ns == written  # acquire stored all the source side
    monkeypatch.setenv("STREP_CACHE", "0")
    for m in memo._ALL:
        m.clear()
    assert _content(bind(skill, deploy).binding) == _content(first)
