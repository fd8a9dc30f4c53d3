"""The parse cache of skill files and bindings (``strep.skill.loader``, kind
``yaml-plain`` of ``strep.cache``): a file loaded from it gives the model, warnings, hash
and document of a full load; what is not clean goes the full way, messages positioned."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from strep.skill import SkillValidationError, load_skill, save_skill, skill_dir_files
from strep.skill.loader import (
    PARSE_CACHE,
    binding_text,
    load_binding,
    load_binding_bytes,
    load_skill_bytes,
)
from strep.skill.yamlio import dump_yaml

ROOT = Path(__file__).resolve().parents[2]
SKILLS = ROOT / "skills"
SIX = [
    "apple_placement",
    "bottle_placement",
    "bar_tapping",
    "drawer_matching",
    "microwave_opening",
    "table_wiping",
]


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty cache of this test's own."""
    root = tmp_path / "cache"
    monkeypatch.setenv("STREP_CACHE_DIR", str(root))
    monkeypatch.delenv("STREP_CACHE", raising=False)
    return root


def _entries(cache: Path) -> list[Path]:
    return sorted((cache / PARSE_CACHE).glob("*.txt"))


def _uncached(monkeypatch: pytest.MonkeyPatch, load, *args, **kwargs):
    with monkeypatch.context() as m:
        m.setenv("STREP_CACHE", "0")
        return load(*args, **kwargs)


@pytest.mark.parametrize("name", SIX)
def test_a_cached_skill_is_the_full_loads_skill(
    name: str, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    full = _uncached(monkeypatch, load_skill, SKILLS / name)
    assert _entries(cache) == []
    first = load_skill(SKILLS / name)  # a miss: the full load, which stores
    assert len(_entries(cache)) == 1 and first._doc is not None
    hit = load_skill(SKILLS / name)
    assert hit._doc is None  # from the cache: the document is parsed on use
    assert hit.skill.model_dump_json() == full.skill.model_dump_json()
    assert hit.skill == full.skill
    assert (hit.path, hit.sha256, hit.warnings) == (full.path, full.sha256, full.warnings)
    assert dump_yaml(hit.doc) == dump_yaml(full.doc)  # comments, order, styles


def test_a_cached_binding_is_the_full_loads_binding(
    cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    scene = Path(__file__).parent / "data" / "scene"
    full = _uncached(monkeypatch, load_binding, scene)
    assert load_binding(scene) == full
    assert len(_entries(cache)) == 1
    hit = load_binding(scene)
    assert hit == full and hit.model_dump_json() == full.model_dump_json()
    # a binding's dump is validated by a load: the next load of that text is a hit
    text = binding_text(full)
    assert load_binding_bytes(text.encode()) == full
    assert len(_entries(cache)) == 2


def test_a_skill_whose_files_changed_gets_the_full_loads_positioned_error(
    tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    skill_dir = tmp_path / "bottle"
    shutil.copytree(SKILLS / "bottle_placement", skill_dir)
    (skill_dir / "source").mkdir()
    (skill_dir / "source" / "rgb.png").write_bytes(b"\x89PNG fake but hashed")
    loaded = load_skill(skill_dir)
    loaded.skill.source.files = skill_dir_files(skill_dir)
    save_skill(loaded)  # its check of the new text stored that text's data
    assert load_skill(skill_dir)._doc is None  # a hit
    (skill_dir / "source" / "rgb.png").write_bytes(b"changed")
    with pytest.raises(SkillValidationError) as cached:
        load_skill(skill_dir)
    with pytest.raises(SkillValidationError) as full:
        _uncached(monkeypatch, load_skill, skill_dir)
    assert str(cached.value) == str(full.value)
    assert "sha256 mismatch" in str(cached.value)
    assert all(i.line is not None and i.line > 1 for i in cached.value.issues)


def test_warnings_of_a_stored_file_are_the_full_loads(
    cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a near-unit normal (normalised, with a positioned warning) and no modeline
    text = (SKILLS / "bottle_placement" / "skill.yaml").read_text()
    text = text.split("\n", 1)[1].replace("normal: [0, 0, 1]", "normal: [0, 0, 1.0001]")
    assert "1.0001" in text
    full = _uncached(monkeypatch, load_skill_bytes, text, origin="s.yaml")
    assert len(full.warnings) == 2 and "normalised" in full.warnings[0]
    load_skill_bytes(text, origin="s.yaml")
    assert len(_entries(cache)) == 1  # its data is stored ...
    again = load_skill_bytes(text, origin="s.yaml")
    assert again._doc is not None  # ... but a file with a warning takes the full way
    assert again.warnings == full.warnings and again.skill == full.skill
    # the modeline warning alone is clean: it has no position to find
    plain = (SKILLS / "bottle_placement" / "skill.yaml").read_text().split("\n", 1)[1]
    load_skill_bytes(plain, origin="m.yaml")
    hit = load_skill_bytes(plain, origin="m.yaml")
    assert hit._doc is None
    assert hit.warnings == _uncached(monkeypatch, load_skill_bytes, plain, origin="m.yaml").warnings
    assert hit.warnings[0].startswith("m.yaml:1:1: <file>: line 1 should be the modeline")


def test_an_upgraded_file_is_not_stored(cache: Path) -> None:
    old = Path(__file__).parent / "data" / "format0_table_wiping.yaml"
    loaded = load_skill_bytes(old.read_bytes(), origin=str(old))
    assert any("upgraded" in w for w in loaded.warnings)
    assert _entries(cache) == []


def test_an_unreadable_entry_is_a_miss(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    load_skill(SKILLS / "table_wiping")
    (entry,) = _entries(cache)
    entry.write_text("{not json")
    loaded = load_skill(SKILLS / "table_wiping")
    assert loaded._doc is not None
    assert loaded.skill == _uncached(monkeypatch, load_skill, SKILLS / "table_wiping").skill


def test_a_cached_skill_saves_with_its_comments(tmp_path: Path, cache: Path) -> None:
    skill_dir = tmp_path / "wipe"
    shutil.copytree(SKILLS / "table_wiping", skill_dir)
    before = (skill_dir / "skill.yaml").read_text()
    load_skill(skill_dir)
    hit = load_skill(skill_dir)
    assert hit._doc is None
    save_skill(hit)
    assert (skill_dir / "skill.yaml").read_text() == before  # unchanged: byte-identical
    assert "#" in before.split("\n", 1)[1]  # the file has comments past the modeline
