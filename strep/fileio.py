"""Atomic file writes shared by every stage (docs/architecture.md: files are written atomically).

A file is written to a temporary file in its own directory, flushed to disk and moved
into place with ``os.replace``, so a reader (or a crash) sees the old file or the new
one, never half of one. Directory outputs (a skill, a compile output) use the same idea
with a temporary directory in their own modules.
"""

from __future__ import annotations

import os
import tempfile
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
