"""strep.fileio: atomic text writes and directory replacement."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from strep.fileio import atomic_write_text, replace_dir


def test_atomic_write_text_replaces_keeps_mode_and_leaves_no_temporaries(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "a.txt"
    atomic_write_text(path, "one\n")
    assert path.read_text(encoding="utf-8") == "one\n"
    assert path.stat().st_mode & 0o777 == 0o644
    os.chmod(path, 0o600)
    atomic_write_text(path, "two\r\n")
    assert path.read_bytes() == b"two\r\n"  # written as given, no newline translation
    assert path.stat().st_mode & 0o777 == 0o600
    assert sorted(p.name for p in path.parent.iterdir()) == ["a.txt"]


def test_replace_dir_swaps_an_existing_directory(tmp_path: Path) -> None:
    final, new = tmp_path / "out", tmp_path / ".out.new"
    final.mkdir()
    (final / "old.txt").write_text("old")
    new.mkdir()
    (new / "new.txt").write_text("new")
    replace_dir(new, final)
    assert sorted(p.name for p in final.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_replace_dir_into_a_new_place(tmp_path: Path) -> None:
    new = tmp_path / ".x.new"
    new.mkdir()
    replace_dir(new, tmp_path / "x")
    assert (tmp_path / "x").is_dir() and not new.exists()


def test_replace_dir_failure_keeps_the_old_directory(tmp_path: Path) -> None:
    final = tmp_path / "out"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with pytest.raises(OSError):
        replace_dir(tmp_path / "missing", final)
    assert (final / "old.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
