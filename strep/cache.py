"""An on-disk cache of deterministic, expensive intermediate results (numpy archives, text).

What goes in is a pure function of its key: the key is a sha256 over the inputs' bytes
and a fingerprint of the code and libraries that compute the result
(:func:`code_fingerprint`), so a changed input, a changed strep module or another
installed numpy / scipy / OpenCV is a miss, never a stale hit. Arrays are stored uncompressed
with ``np.save``'s format and read back bit for bit; text (a parsed YAML file's data as
JSON, :mod:`strep.skill.loader`) as UTF-8.

Location: ``$STREP_CACHE_DIR``, else ``$XDG_CACHE_HOME/strep``, else
``~/.cache/strep``; ``STREP_CACHE=0`` turns the cache off (every lookup misses and
nothing is written). Each kind keeps its :data:`MAX_ENTRIES` most recently written
entries. Writes go to a temporary file renamed into place, so concurrent processes
never read a partial entry; an unreadable entry is a miss.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # numpy is imported on use: the skill loader's text entries need none
    import numpy as np

#: Entries kept per kind (the oldest written are removed beyond this).
MAX_ENTRIES = 64
#: strep's own package directory.
_STREP = Path(__file__).resolve().parent


def cache_dir() -> Path | None:
    """The cache's root directory, or None when ``STREP_CACHE=0``."""
    if os.environ.get("STREP_CACHE", "1").strip() in ("0", "false", "no", "off"):
        return None
    explicit = os.environ.get("STREP_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "strep"


@functools.cache
def code_fingerprint(modules: tuple[str, ...], libraries: tuple[str, ...]) -> str:
    """sha256 over the source bytes of strep's ``modules`` (paths relative to the
    package, a directory meaning all its ``.py`` files) and the installed release of
    each of ``libraries`` (import names; :func:`_library_release`)."""
    h = hashlib.sha256()
    for rel in modules:
        path = _STREP / rel
        files = sorted(path.glob("*.py")) if path.is_dir() else [path]
        for f in files:
            h.update(f.relative_to(_STREP).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    for lib in libraries:
        h.update(f"{lib}={_library_release(lib)}\0".encode())
    return h.hexdigest()


def _library_release(name: str) -> str:
    """What identifies the installed ``name``: its package file's path, size and
    modification time (a reinstall rewrites it), the same whether or not it is imported
    yet, and found without importing it; ``-`` when it is not installed. (Reading the
    distributions' metadata instead costs ~10 ms per library.)"""
    import importlib.util

    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        spec = None
    if spec is None or spec.origin is None:
        return "-"
    try:
        st = os.stat(spec.origin)
    except OSError:
        return "-"
    return f"{spec.origin}:{st.st_size}:{st.st_mtime_ns}"


def _entry(kind: str, key: str, suffix: str = ".npz") -> Path | None:
    root = cache_dir()
    return None if root is None else root / kind / f"{key}{suffix}"


def load_arrays(kind: str, key: str) -> dict[str, np.ndarray] | None:
    """The arrays stored under ``kind``/``key``, or None (a miss, a disabled cache, or
    an unreadable entry)."""
    path = _entry(kind, key)
    if path is None or not path.is_file():
        return None
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as z:
            return {name: z[name] for name in z.files}
    except (OSError, ValueError, KeyError, EOFError):
        return None


def store_arrays(kind: str, key: str, arrays: Mapping[str, np.ndarray]) -> None:
    """Store ``arrays`` under ``kind``/``key`` (atomically) and prune the kind to
    :data:`MAX_ENTRIES`; a cache that cannot be written is skipped silently."""
    import numpy as np

    payload: dict[str, Any] = {k: np.asarray(v) for k, v in arrays.items()}
    _store(kind, key, ".npz", lambda fh: np.savez(fh, **payload))


def load_text(kind: str, key: str) -> str | None:
    """The UTF-8 text stored under ``kind``/``key``, or None (a miss, a disabled cache, or
    an unreadable entry)."""
    path = _entry(kind, key, ".txt")
    if path is None:
        return None
    try:
        return path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def store_text(kind: str, key: str, text: str) -> None:
    """Store ``text`` under ``kind``/``key`` (atomically, UTF-8) and prune the kind to
    :data:`MAX_ENTRIES`; a cache that cannot be written is skipped silently."""
    data = text.encode("utf-8")
    _store(kind, key, ".txt", lambda fh: fh.write(data))


def _store(kind: str, key: str, suffix: str, write: Callable[[Any], Any]) -> None:
    """``write(binary file)`` into a temporary file renamed to the entry, then prune."""
    path = _entry(kind, key, suffix)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=suffix)
        try:
            with os.fdopen(fd, "wb") as fh:
                write(fh)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        _prune(path.parent, suffix)
    except OSError:
        return


def _prune(folder: Path, suffix: str = ".npz") -> None:
    entries = sorted(folder.glob(f"*{suffix}"), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in entries[MAX_ENTRIES:]:
        with contextlib.suppress(OSError):
            old.unlink()
