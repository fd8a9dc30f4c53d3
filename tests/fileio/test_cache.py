"""The on-disk cache (``strep.cache``): bit-exact round trip, keys, off switch, pruning."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from strep import cache


@pytest.fixture
def root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("STREP_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.delenv("STREP_CACHE", raising=False)
    return tmp_path / "c"


def test_arrays_round_trip_bit_for_bit(root: Path) -> None:
    rng = np.random.default_rng(0)
    arrays = {
        "sdf": rng.normal(size=(7, 5, 3)),
        "fortran": np.asfortranarray(rng.normal(size=(4, 6))),
        "scalar": np.array(0.1 + 0.2),
        "count": np.array(12345678901, dtype=np.int64),
        "empty": np.zeros((0, 3)),
    }
    assert cache.load_arrays("kind", "k1") is None
    cache.store_arrays("kind", "k1", arrays)
    back = cache.load_arrays("kind", "k1")
    assert back is not None and set(back) == set(arrays)
    for name, a in arrays.items():
        assert back[name].dtype == a.dtype and back[name].shape == a.shape
        assert back[name].tobytes() == np.ascontiguousarray(a).tobytes()
        assert np.array_equal(back[name], a)
    assert cache.load_arrays("kind", "k2") is None
    assert cache.load_arrays("other", "k1") is None


def test_off_switch_and_unreadable_entries(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STREP_CACHE", "0")
    cache.store_arrays("kind", "k", {"a": np.ones(3)})
    assert not root.exists()
    assert cache.load_arrays("kind", "k") is None
    monkeypatch.setenv("STREP_CACHE", "1")
    (root / "kind").mkdir(parents=True)
    (root / "kind" / "k.npz").write_bytes(b"not a zip")
    assert cache.load_arrays("kind", "k") is None


def test_each_kind_keeps_its_newest_entries(root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    monkeypatch.setattr(cache, "MAX_ENTRIES", 3)
    for i in range(5):
        cache.store_arrays("kind", f"k{i}", {"a": np.full(2, i)})
        os.utime(root / "kind" / f"k{i}.npz", (1000 + i, 1000 + i))
    cache.store_arrays("kind", "k5", {"a": np.full(2, 5)})
    kept = sorted(p.stem for p in (root / "kind").glob("*.npz"))
    assert kept == ["k3", "k4", "k5"]
    assert not list((root / "kind").glob(".tmp-*"))


def test_code_fingerprint_follows_the_sources(tmp_path: Path) -> None:
    a = cache.code_fingerprint(("grounding", "scene"), ("numpy",))
    assert a == cache.code_fingerprint(("grounding", "scene"), ("numpy",))
    assert a != cache.code_fingerprint(("grounding",), ("numpy",))
    assert a != cache.code_fingerprint(("grounding", "scene"), ("numpy", "no_such_module"))
    assert a != cache.code_fingerprint(("grounding", "scene"), ("scipy",))


def test_library_release_without_importing(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    imported = cache._library_release("numpy")
    monkeypatch.delitem(sys.modules, "cv2", raising=False)
    release = cache._library_release("cv2")
    assert "cv2" not in sys.modules and release.count(":") >= 2
    import cv2  # noqa: F401

    assert cache._library_release("cv2") == release  # the same key once it is imported
    assert imported == cache._library_release("numpy") and imported != release
    assert cache._library_release("no_such_module") == "-"
