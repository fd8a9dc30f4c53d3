"""File-format versions of ``skill.yaml`` and the migrations that upgrade older files.

The integer ``strep:`` key names the format. On load, a file of an older format is
upgraded step by step (``MIGRATIONS[n]`` turns format n into n + 1) on its round-trip
document, so comments survive, and the loader warns; a file of a newer format than this
code knows is refused with a clear message.

Format history (also in ``docs/skill-format.md``):

- **0** — the pre-release draft of the format, in which a phase's source-frame window was
  called ``window`` (the paper's symbol w_k). No released strep wrote format 0; the
  migration exists so the upgrade path is exercised by real code and tests from the start.
- **1** — the current format (SPEC section 5): the window is called ``frames``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ruamel.yaml.comments import CommentedMap

from strep.skill.models import FORMAT_VERSION

#: The oldest format this code can still upgrade.
OLDEST_FORMAT = 0


@dataclass(frozen=True)
class Migration:
    """Upgrade a document of format ``source`` to ``source + 1`` in place."""

    source: int
    summary: str
    apply: Callable[[CommentedMap], None]


def rename_key(mapping: CommentedMap, old: str, new: str) -> None:
    """Rename a key in place, keeping its position and its comments."""
    if old not in mapping or new in mapping:
        return
    keys = list(mapping.keys())
    position = keys.index(old)
    comment = mapping.ca.items.get(old)
    value = mapping.pop(old)
    mapping.insert(position, new, value)
    if comment is not None:
        mapping.ca.items[new] = comment
    if hasattr(mapping, "lc") and old in getattr(mapping.lc, "data", {}):
        mapping.lc.data[new] = mapping.lc.data[old]


def _window_to_frames(doc: CommentedMap) -> None:
    phases = doc.get("phases")
    if isinstance(phases, list):
        for phase in phases:
            if isinstance(phase, CommentedMap):
                rename_key(phase, "window", "frames")


MIGRATIONS: dict[int, Migration] = {
    0: Migration(0, "phase key 'window' renamed to 'frames'", _window_to_frames),
}


class FormatProblem(Exception):
    """The ``strep:`` key is missing, not an integer, too old or too new.

    ``fatal``: the file cannot be read as this format at all (too old or too new), so
    further checks would only add noise; otherwise validation goes on as the current format.
    """

    def __init__(self, message: str, *, fatal: bool = False) -> None:
        super().__init__(message)
        self.fatal = fatal


def upgrade(
    doc: Any,
    *,
    current: int = FORMAT_VERSION,
    oldest: int = OLDEST_FORMAT,
    steps: dict[int, Migration] | None = None,
) -> list[str]:
    """Upgrade ``doc`` (a round-trip document; by default a skill's) to ``current`` in place.

    Returns one warning per applied migration; raises FormatProblem when the file's format
    cannot be used. Deployment bindings pass their own ``current``/``oldest``/``steps``.
    """
    steps = MIGRATIONS if steps is None else steps
    if not isinstance(doc, CommentedMap):
        return []
    if "strep" not in doc:
        raise FormatProblem(
            f"missing the file-format key 'strep' (this strep reads and writes strep: {current})"
        )
    found = doc["strep"]
    if isinstance(found, bool) or not isinstance(found, int):
        raise FormatProblem(f"file-format version must be an integer, got {found!r}")
    found = int(found)
    if found > current:
        raise FormatProblem(
            f"file format {found} is newer than this strep understands (it reads formats "
            f"{oldest}..{current}); upgrade strep to read this file",
            fatal=True,
        )
    if found < oldest:
        raise FormatProblem(
            f"file format {found} is older than the oldest supported format {oldest}",
            fatal=True,
        )
    notes = []
    while found < current:
        step = steps[found]
        step.apply(doc)
        notes.append(f"file format {found} upgraded to {found + 1}: {step.summary}")
        found += 1
        doc["strep"] = found
    return notes
