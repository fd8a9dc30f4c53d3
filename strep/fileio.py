"""Atomic file writes shared by every stage (docs/architecture.md: files are written atomically).

A file is written to a temporary file in its own directory, flushed to disk and moved
into place with ``os.replace``, so a reader (or a crash) sees the old file or the new
one, never half of one. A directory output (a skill, a batch job's output, a world case)
is built in a temporary directory beside its target and published with
:func:`replace_dir`, which keeps the old directory until the new one is in place.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from pathlib import Path


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8, ``\\n`` newlines) to ``path`` through a temporary file and
    ``os.replace``. Creates the parent directory; keeps an existing file's permissions
    (a new file gets 0o644)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o777)
        else:
            os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def replace_dir(tmp: str | os.PathLike[str], final: str | os.PathLike[str]) -> None:
    """Move the finished directory ``tmp`` to ``final`` (same filesystem, usually siblings).

    An existing ``final`` is first moved aside to ``.<name>.old-<random>`` beside it, and
    deleted only once ``tmp`` is in place; if that move fails, it is put back. So ``final``
    is always the old directory or the new one, and a failure never loses the old one.
    """
    tmp, final = Path(tmp), Path(final)
    if not final.exists():
        os.replace(tmp, final)
        return
    old = final.with_name(f".{final.name}.old-{uuid.uuid4().hex[:8]}")
    os.replace(final, old)
    try:
        os.replace(tmp, final)
    except BaseException:
        os.replace(old, final)
        raise
    shutil.rmtree(old, ignore_errors=True)
