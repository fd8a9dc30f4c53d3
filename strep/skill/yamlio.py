"""Round-trip YAML for skill and binding files: safe parsing with positions, writing back.

ruamel.yaml's round-trip mode keeps comments, key order, flow style and scalar spelling
(``0.10`` stays ``0.10``), so a person's skill file survives being loaded, edited in code
and saved. This module is the only place that touches ruamel: it turns bytes into a
``CommentedMap`` (refusing oversize, non-UTF-8 and alias-bomb input with positioned
issues), converts that into plain Python data for pydantic, finds the line and column of
a field path, merges an edited model back into the ``CommentedMap`` and writes files
atomically.
"""

from __future__ import annotations

import datetime as _dt
import io
import math
from collections.abc import Sequence
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.error import MarkedYAMLError, YAMLError
from ruamel.yaml.scalarstring import ScalarString

from strep.skill.issues import FieldPath, Issue, format_path

#: Files above this size are refused before parsing (a skill file is a few kilobytes).
MAX_FILE_BYTES = 10 * 1024 * 1024
#: Scalars + containers visited when expanding aliases; beyond it the file is refused
#: (an "alias bomb" expands exponentially while its text stays tiny).
MAX_NODES = 100_000
#: Deepest ``[``/``{`` nesting accepted (a skill file needs about 4).
MAX_FLOW_DEPTH = 64
#: Line 1 of every skill file: tells an editor's YAML language server which schema to use.
SKILL_MODELINE = "# yaml-language-server: $schema=../../schemas/skill.schema.json"


def make_yaml() -> YAML:
    """The round-trip YAML instance used for every skill/binding file (2-space maps, lists
    indented ``  - item``, long lines kept)."""
    yaml = YAML(typ="rt")
    yaml.preserve_quotes = True
    yaml.width = 4096
    yaml.indent(mapping=2, sequence=4, offset=2)
    yaml.allow_duplicate_keys = False
    yaml.representer.add_representer(type(None), _represent_null)
    return yaml


def _represent_null(representer: Any, _data: None) -> Any:
    # `direction: null` stays `null` (ruamel's default writes nothing after the colon)
    return representer.represent_scalar("tag:yaml.org,2002:null", "null")


class ParseFailed(Exception):
    def __init__(self, issue: Issue) -> None:
        super().__init__(str(issue))
        self.issue = issue


def _mark_issue(origin: str, exc: MarkedYAMLError) -> Issue:
    mark = exc.problem_mark or exc.context_mark
    problem = exc.problem or exc.context or "invalid YAML"
    problem = " ".join(str(problem).split())
    if "\t" in problem or "'\\t'" in problem or "tab" in problem:
        problem += " (YAML forbids tabs for indentation; use spaces)"
    if exc.context and exc.problem and exc.context not in problem:
        problem = f"{' '.join(str(exc.context).split())}: {problem}"
    if mark is None:
        return Issue(origin, "<yaml>", f"YAML syntax error: {problem}", 1, 1)
    return Issue(origin, "<yaml>", f"YAML syntax error: {problem}", mark.line + 1, mark.column + 1)


def decode_text(data: bytes, origin: str) -> str:
    """UTF-8 text of ``data`` (a leading BOM is dropped); non-UTF-8 raises ParseFailed."""
    if len(data) > MAX_FILE_BYTES:
        raise ParseFailed(
            Issue(
                origin,
                "<file>",
                f"file is {len(data) / 1e6:.1f} MB; files above "
                f"{MAX_FILE_BYTES // (1024 * 1024)} MB are refused",
                None,
                None,
            )
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        before = data[: exc.start]
        line = before.count(b"\n") + 1
        col = exc.start - (before.rfind(b"\n") + 1) + 1
        bad = data[exc.start : exc.start + 1].hex()
        raise ParseFailed(
            Issue(origin, "<file>", f"not UTF-8 text (byte 0x{bad} cannot be decoded)", line, col)
        ) from None
    return text.removeprefix("\ufeff")


def flow_depth(text: str) -> tuple[int, int, int]:
    """Deepest ``[``/``{`` nesting of YAML/JSON ``text`` outside quotes and comments, and the
    (line, column) where it is first reached. ruamel's parser slows quadratically with
    flow nesting (1000 levels: seconds), so deep input is refused before parsing."""
    depth = best = 0
    where = (1, 1)
    quote = ""
    line, col = 1, 0
    comment = False
    prev = "\n"
    for ch in text:
        col += 1
        if ch == "\n":
            line, col, comment = line + 1, 0, False
        elif comment:
            pass
        elif quote:
            if ch == quote and prev != "\\":
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#" and prev in " \t\n":
            comment = True
        elif ch in "[{":
            depth += 1
            if depth > best:
                best, where = depth, (line, col)
        elif ch in "]}":
            depth = max(depth - 1, 0)
        prev = ch
    return best, where[0], where[1]


def parse_yaml(data: bytes, origin: str) -> Any:
    """The round-trip document of ``data``; any failure becomes one positioned ParseFailed."""
    text = decode_text(data, origin)
    depth, line, col = flow_depth(text)
    if depth > MAX_FLOW_DEPTH:
        raise ParseFailed(
            Issue(
                origin,
                "<yaml>",
                f"nested {depth} levels deep; more than {MAX_FLOW_DEPTH} are refused",
                line,
                col,
            )
        )
    if text.strip() == "" or all(
        line.strip() == "" or line.lstrip().startswith("#") for line in text.splitlines()
    ):
        raise ParseFailed(Issue(origin, "<root>", "empty file: expected a mapping", 1, 1))
    try:
        return make_yaml().load(text)
    except MarkedYAMLError as exc:
        raise ParseFailed(_mark_issue(origin, exc)) from None
    except YAMLError as exc:
        raise ParseFailed(
            Issue(origin, "<yaml>", f"YAML error: {' '.join(str(exc).split())}", 1, 1)
        ) from None
    except RecursionError:
        raise ParseFailed(Issue(origin, "<yaml>", "YAML nesting too deep", 1, 1)) from None
    except Exception as exc:  # ruamel's constructors raise assorted errors on odd input
        raise ParseFailed(
            Issue(origin, "<yaml>", f"YAML could not be read: {type(exc).__name__}: {exc}", 1, 1)
        ) from None


def to_plain(doc: Any, origin: str) -> Any:
    """Plain dict/list/str/int/float/bool/None data of a round-trip document, for pydantic.

    Aliases are expanded with a budget of MAX_NODES and recursive aliases are refused;
    timestamps become ISO-8601 strings; other tagged values (scalars, sequences and
    mappings with an explicit tag such as ``!foo`` or ``!!python/...``) are refused.
    """
    budget = [MAX_NODES]
    active: set[int] = set()

    def fail(path: list[str | int], message: str) -> ParseFailed:
        line, col = position_of(doc, tuple(path))
        return ParseFailed(Issue(origin, format_path(path), message, line, col))

    def walk(node: Any, path: list[str | int]) -> Any:
        budget[0] -= 1
        if budget[0] < 0:
            raise fail(
                [],
                f"document expands to more than {MAX_NODES} values through aliases "
                "(an alias bomb?); refused",
            )
        if isinstance(node, dict | list):
            tag = getattr(getattr(node, "tag", None), "value", None)
            if tag is not None:
                tag = str(tag).replace("tag:yaml.org,2002:", "!!")
                kind = "mapping" if isinstance(node, dict) else "sequence"
                raise fail(path, f"YAML tag {tag} on a {kind} is not allowed (tags are refused)")
            if id(node) in active:
                raise fail(path, "recursive alias: a value contains itself")
            active.add(id(node))
            try:
                if isinstance(node, dict):
                    out: dict[str, Any] = {}
                    for key, value in node.items():
                        if not isinstance(key, str | int | float | bool) and key is not None:
                            raise fail(path, f"keys must be plain scalars, got {key!r}")
                        out[str(key)] = walk(value, [*path, str(key)])
                    return out
                return [walk(item, [*path, i]) for i, item in enumerate(node)]
            finally:
                active.discard(id(node))
        if node is None or isinstance(node, bool):
            return node
        if isinstance(node, int):
            return int(node)
        if isinstance(node, float):
            return float(node)
        if isinstance(node, str):
            return str(node)
        if isinstance(node, _dt.datetime | _dt.date):
            return node.isoformat()
        raise fail(path, f"unsupported YAML value {type(node).__name__} (tags are not allowed)")

    return walk(doc, [])


def position_of(
    doc: Any, path: FieldPath, *, at_key: bool = False
) -> tuple[int | None, int | None]:
    """1-based (line, column) of ``path`` in ``doc``: of the value (or, ``at_key``, of the key
    of the last part); of the deepest existing ancestor when the path does not exist.
    Path parts absent from a mapping that are not the last part (pydantic union tags) are
    skipped."""
    node = doc
    pos: tuple[int, int] | None = (0, 0)
    try:
        for i, part in enumerate(path):
            last = i == len(path) - 1
            if isinstance(node, CommentedMap):
                key = _find_key(node, part)
                if key is _MISSING:
                    if last:
                        break
                    continue
                pos = node.lc.key(key) if (last and at_key) else node.lc.value(key)
                node = node[key]
            elif isinstance(node, CommentedSeq) and isinstance(part, int):
                if not 0 <= part < len(node):
                    break
                pos = node.lc.item(part)
                node = node[part]
            else:
                break
    except (KeyError, IndexError, AttributeError, TypeError):
        pass
    if pos is None:
        return None, None
    return pos[0] + 1, pos[1] + 1


_MISSING = object()


def _find_key(node: CommentedMap, part: str | int) -> Any:
    if part in node:
        return part
    for key in node:  # plain conversion turned non-str keys into str
        if str(key) == str(part):
            return key
    return _MISSING


# --------------------------------------------------------------------------- writing


def _is_scalar(value: Any) -> bool:
    return value is None or isinstance(value, str | int | float | bool)


def to_node(value: Any) -> Any:
    """A round-trip node for fresh plain data: vectors, pixels and windows in flow style."""
    if isinstance(value, dict):
        m = CommentedMap()
        for k, v in value.items():
            m[k] = to_node(v)
        if not value:
            m.fa.set_flow_style()
        return m
    if isinstance(value, list):
        s = CommentedSeq(to_node(v) for v in value)
        if all(_is_scalar(v) or (isinstance(v, list) and all(map(_is_scalar, v))) for v in value):
            s.fa.set_flow_style()
        return s
    return value


def _same_scalar(old: Any, new: Any) -> bool:
    if isinstance(old, bool) or isinstance(new, bool):
        return isinstance(old, bool) and isinstance(new, bool) and bool(old) == bool(new)
    if isinstance(old, int | float) and isinstance(new, int | float):
        return math.isclose(float(old), float(new), rel_tol=0.0, abs_tol=1e-12)
    if isinstance(old, str) and isinstance(new, str):
        return str(old) == new
    return old is None and new is None


def merge_value(old: Any, new: Any) -> Any:
    """``new`` (plain data) written into ``old`` (a round-trip node) keeping what is unchanged:
    comments, key order, flow style and the spelling of equal scalars."""
    if isinstance(old, CommentedMap) and isinstance(new, dict):
        merge_mapping(old, new)
        return old
    if isinstance(old, CommentedSeq) and isinstance(new, list):
        for i in range(min(len(old), len(new))):
            merged = merge_value(old[i], new[i])
            if merged is not old[i]:
                old[i] = merged
        del old[len(new) :]
        for item in new[len(old) :]:
            old.append(to_node(item))
        return old
    if _is_scalar(old) and _is_scalar(new) and _same_scalar(old, new):
        return old
    if isinstance(old, ScalarString) and isinstance(new, str):
        return type(old)(new)
    return to_node(new)


def merge_mapping(old: CommentedMap, new: dict[str, Any]) -> None:
    # None means "absent", except that an explicit `key: null` already in the file stays
    new = {k: v for k, v in new.items() if v is not None or (k in old and old[k] is None)}
    for key in list(old.keys()):
        if str(key) not in new and old[key] is not None:  # an explicit `key: null` stays
            del old[key]
    new_keys = list(new)
    for index, key in enumerate(new_keys):
        if key in old:
            merged = merge_value(old[key], new[key])
            if merged is not old[key]:
                old[key] = merged
            continue
        position = len(old)
        for previous in reversed(new_keys[:index]):
            if previous in old:
                position = list(old.keys()).index(previous) + 1
                break
        else:
            position = 0 if index == 0 else len(old)
        old.insert(position, key, to_node(new[key]))


def dump_yaml(doc: Any) -> str:
    """Text of a round-trip document."""
    stream = io.StringIO()
    make_yaml().dump(doc, stream)
    return stream.getvalue()


def positioned(
    doc: Any, origin: str, items: Sequence[tuple[FieldPath, str]], *, at_key: bool = False
) -> list[Issue]:
    """Issues for (path, message) pairs, positioned in ``doc`` when it is a round-trip doc."""
    out = []
    for path, message in items:
        line, col = position_of(doc, path, at_key=at_key) if doc is not None else (None, None)
        out.append(Issue(origin, format_path(path), message, line, col))
    return out
