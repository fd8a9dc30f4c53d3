"""A named registry of backend factories, shared by the seams (segmenter, matcher, tracker).

Each seam keeps one :class:`Backends`: backends register a zero-argument factory by name
at import; optional (learned) backends live in their own modules, imported once on the
first look-up and skipped when their libraries do not import.
"""

from __future__ import annotations

import contextlib
import importlib
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class Backends(Generic[T]):
    """Factories by name; ``optional`` modules register more of them when they import.

    ``unknown(name, available)`` builds the exception raised for a name nobody
    registered (each seam has its own error type and install hints).
    """

    def __init__(
        self,
        unknown: Callable[[str, list[str]], Exception],
        optional: tuple[str, ...] = (),
    ) -> None:
        self.factories: dict[str, Callable[[], T]] = {}
        self._unknown = unknown
        self._optional = optional
        self._optional_loaded = not optional

    def register(self, name: str, factory: Callable[[], T]) -> None:
        """Register ``factory`` under ``name`` (a later registration replaces it)."""
        self.factories[name] = factory

    def _load_optional(self) -> None:
        if self._optional_loaded:
            return
        self._optional_loaded = True
        for module in self._optional:
            with contextlib.suppress(ImportError):
                importlib.import_module(module)

    def names(self) -> list[str]:
        """The registered names, sorted (optional backends included where they import)."""
        self._load_optional()
        return sorted(self.factories)

    def get(self, name: str) -> T:
        """A new instance of the backend ``name``; the seam's error if none has it."""
        self._load_optional()
        if name not in self.factories:
            raise self._unknown(name, self.names())
        return self.factories[name]()
