"""Start-up trims for the commands that compile (``strep compile``, ``strep demo``,
``strep batch``): third-party import work those commands never use.

:func:`skip_scipy_doc_notes`: scipy (1.15+) decorates about 400 public functions with
``xp_capabilities`` when its modules are imported, and the decorator re-parses each
function's whole numpydoc docstring (``scipy._lib._docscrape.FunctionDoc``) to append an
"Array API Standard Support" table to it: about 0.1 s CPU of a compile's imports
(``benchmarks/bench_startup.py``), for text nobody reads in a compile. With the trim the
decorator still records each function's capabilities (the only thing scipy itself
reads back, in its test helpers) and the docstrings stay as written, without that
note. Nothing numeric is involved.
"""

from __future__ import annotations

import sys
from typing import Any


class _DocWithoutNotes:
    """Stands in for ``FunctionDoc`` inside ``xp_capabilities`` only: no parsing; the
    decorator appends its note to a throw-away list and gets the docstring back as is
    (behind the signature line it strips)."""

    def __init__(self, func: Any) -> None:
        self._doc = getattr(func, "__doc__", None) or ""

    def __getitem__(self, section: str) -> list[str]:
        return []

    def __str__(self) -> str:
        return "\n" + self._doc


def skip_scipy_doc_notes() -> None:
    """Replace ``FunctionDoc`` in ``scipy._lib._array_api`` by :class:`_DocWithoutNotes`,
    before scipy's public modules are imported; a no-op when they already are, or when
    this scipy has no such decorator."""
    if any(m in sys.modules for m in ("scipy.sparse", "scipy.interpolate", "scipy.spatial")):
        return
    try:
        import scipy._lib._array_api as xa
    except ImportError:
        return
    if hasattr(xa, "FunctionDoc") and hasattr(xa, "xp_capabilities"):
        xa.FunctionDoc = _DocWithoutNotes
