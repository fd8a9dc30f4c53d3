"""Positioned validation problems and the error that carries all of them.

Every check of a skill, binding or VLM reply (YAML syntax, model shape, SPEC section 5
rules, file hashes) reports an :class:`Issue`; the loader collects all issues of a file
and raises one :class:`SkillValidationError` whose ``str()`` lists them as
``file:line:col: field.path: message`` (lines and columns 1-based).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from strep.errors import StrepInputError

#: A location inside a document: mapping keys and sequence indices from the root.
FieldPath = tuple[str | int, ...]


def format_path(path: Sequence[str | int]) -> str:
    """``("phases", 1, "frames")`` -> ``phases[1].frames``; the root is ``<root>``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _PLAIN_KEY.fullmatch(str(part)):
            out += ("." if out else "") + str(part)
        else:  # keys such as "trajectory.npz" or "source/rgb.png"
            out += f"[{str(part)!r}]"
    return out or "<root>"


_PLAIN_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")


@dataclass(frozen=True)
class Issue:
    """One problem: where (file, 1-based line and column when known, field path) and what."""

    file: str
    path: str
    message: str
    line: int | None = None
    col: int | None = None

    def __str__(self) -> str:
        where = self.file
        if self.line is not None:
            where += f":{self.line}"
            if self.col is not None:
                where += f":{self.col}"
        return f"{where}: {self.path}: {self.message}"


class SkillValidationError(StrepInputError):
    """A skill, deployment binding or VLM reply is invalid; ``issues`` lists every problem."""

    def __init__(self, origin: str, issues: Sequence[Issue]) -> None:
        self.origin = origin
        self.issues: list[Issue] = list(issues)
        super().__init__(self._text())

    def _text(self) -> str:
        n = len(self.issues)
        head = f"{self.origin}: {n} error{'s' if n != 1 else ''}"
        return "\n".join([head, *(f"  {issue}" for issue in self.issues)])

    def __str__(self) -> str:
        return self._text()
