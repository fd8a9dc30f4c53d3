"""Every function in ``strep/`` is at most 80 lines (STYLE / HELPERS: small functions).

Length = ``end_lineno - lineno + 1`` of the ``def`` (signature and docstring included;
decorators not). The functions still too long are listed in :data:`ALLOWED` with the
length they had when listed: a listed function may shrink but not grow, an unlisted one
may not pass 80 lines, and a listed one that is split (now <= 80 lines, or gone) must be
removed from the list, so the list only ever shrinks.
"""

from __future__ import annotations

import ast
import functools
from collections.abc import Iterator
from pathlib import Path

MAX_LINES = 80
ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "strep"

#: "path::qualified.name" -> its length (lines) when it was listed. Only ever remove entries.
ALLOWED: dict[str, int] = {}


def _functions(tree: ast.AST, prefix: str = "") -> Iterator[tuple[str, int]]:
    """(qualified name, length in lines) of every function and method under ``tree``."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            name = prefix + node.name
            assert node.end_lineno is not None
            yield name, node.end_lineno - node.lineno + 1
            yield from _functions(node, name + ".")
        elif isinstance(node, ast.ClassDef):
            yield from _functions(node, prefix + node.name + ".")
        else:
            yield from _functions(node, prefix)


@functools.cache
def function_lengths(package: Path = PACKAGE) -> dict[str, int]:
    """ "path::qualified.name" -> length in lines, for every function of ``package``."""
    out: dict[str, int] = {}
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package.parent).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for name, n in _functions(tree):
            out[f"{rel}::{name}"] = max(n, out.get(f"{rel}::{name}", 0))
    return out


def test_no_new_long_functions() -> None:
    lengths = function_lengths()
    offenders = {k: n for k, n in lengths.items() if n > MAX_LINES and k not in ALLOWED}
    assert not offenders, (
        f"functions over {MAX_LINES} lines (split them by meaning):\n"
        + "\n".join(f"  {n:4d} {k}" for k, n in sorted(offenders.items(), key=lambda kv: -kv[1]))
    )


def test_listed_long_functions_do_not_grow() -> None:
    lengths = function_lengths()
    grown = {k: (lengths[k], n) for k, n in ALLOWED.items() if lengths.get(k, 0) > n}
    assert not grown, "allow-listed functions grew (they may only shrink):\n" + "\n".join(
        f"  {k}: {now} lines, listed at {was}" for k, (now, was) in sorted(grown.items())
    )


def test_allow_list_has_no_stale_entries() -> None:
    lengths = function_lengths()
    stale = sorted(k for k in ALLOWED if lengths.get(k, 0) <= MAX_LINES)
    assert not stale, (
        f"split or gone (now <= {MAX_LINES} lines): remove from ALLOWED in {__file__}:\n"
        + "\n".join(f"  {k} ({lengths.get(k, 'gone')})" for k in stale)
    )


def test_the_measure_counts_the_signature_and_nested_functions(tmp_path: Path) -> None:
    pkg = tmp_path / "strep"
    pkg.mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES - 2))
    (pkg / "m.py").write_text(
        "def short(\n    a: int,\n) -> None:\n" + body + "\n\n"
        "class C:\n    def method(self) -> None:\n        def inner() -> None:\n"
        + body.replace("    ", "            ")
        + "\n",
        encoding="utf-8",
    )
    lengths = function_lengths(pkg)
    assert lengths["strep/m.py::short"] == MAX_LINES + 1  # 3 signature lines + 78
    assert lengths["strep/m.py::C.method.inner"] == MAX_LINES - 1
    assert lengths["strep/m.py::C.method"] == MAX_LINES
