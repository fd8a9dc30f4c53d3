"""Load, validate and save skill files, deployment bindings and VLM replies.

This is the pipeline's front door for every hand-edited or VLM-written artefact
(SPEC sections 5 and 6): bytes -> safe round-trip YAML (positions kept) -> format
migration -> pydantic model -> the cross-field rules of :mod:`strep.skill.rules` ->
file hashes. Every problem becomes an :class:`~strep.skill.issues.Issue` with file, line,
column and field path, and all issues of a file are raised at once as one
:class:`~strep.skill.issues.SkillValidationError` (a ``StrepInputError``: exit 2).

Saving writes edits back into the loaded ``CommentedMap`` so comments, key order and flow
style survive, re-validates the text and replaces the file atomically, so a broken model
never overwrites a good file. Imports stay light (no scipy, open3d; numpy only when a
``trajectory.npz`` is checked, by :mod:`strep.skill.trajectory`): ``strep validate``
starts fast.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, Literal, TypeVar, overload

from pydantic import BaseModel, ValidationError
from ruamel.yaml.comments import CommentedMap

from strep.fileio import write_text_output
from strep.skill import migrations, models, rules
from strep.skill.issues import FieldPath, Issue, SkillValidationError, format_path
from strep.skill.models import (
    BINDING_FORMAT_VERSION,
    FORMAT_VERSION,
    DeploymentBinding,
    DeployReply,
    GraspReply,
    Skill,
    SourceReply,
)
from strep.skill.yamlio import (
    MAX_FILE_BYTES,
    SKILL_MODELINE,
    ParseFailed,
    dump_yaml,
    merge_value,
    parse_yaml,
    position_of,
    positioned,
    to_node,
    to_plain,
)

M = TypeVar("M", bound=BaseModel)

SKILL_FILE = "skill.yaml"
BINDING_FILE = "deployment.yaml"
TRAJECTORY_FILE = "trajectory.npz"
SOURCE_DIR = "source"


# --------------------------------------------------------------------------- hashing


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def skill_dir_files(skill_dir: str | Path) -> dict[str, str]:
    """``{relative posix path: sha256}`` of ``trajectory.npz`` and every file under
    ``source/`` of a skill directory, sorted by path: the value of ``source.files``."""
    root = Path(skill_dir)
    found: dict[str, str] = {}
    trajectory = root / TRAJECTORY_FILE
    if trajectory.is_file():
        found[TRAJECTORY_FILE] = sha256_file(trajectory)
    source = root / SOURCE_DIR
    if source.is_dir():
        for path in sorted(source.rglob("*")):
            if path.is_file():
                found[path.relative_to(root).as_posix()] = sha256_file(path)
    return dict(sorted(found.items()))


# --------------------------------------------------------------------------- results


@dataclass
class LoadedSkill:
    """A validated skill together with the round-trip document it came from.

    ``doc`` is the ruamel ``CommentedMap`` (comments, order, styles); ``sha256`` hashes the
    file's bytes as read (the identity a deployment binding records); ``warnings`` are
    positioned notes that did not make the file invalid (normalised vectors, an upgraded
    format, unhashed or missing files without ``strict``).
    """

    skill: Skill
    path: Path
    sha256: str
    warnings: list[str] = field(default_factory=list)
    #: the file's bytes and origin, from which ``doc`` is parsed on first use when the
    #: skill came from the parse cache (:func:`_load_skill_clean`)
    _bytes: tuple[bytes, str] | None = field(default=None, repr=False, compare=False)
    _doc: CommentedMap | None = field(default=None, repr=False, compare=False)

    @property
    def skill_dir(self) -> Path:
        return self.path.parent

    @property
    def doc(self) -> CommentedMap:
        """The round-trip document (parsed now if the skill came from the parse cache:
        the same document the full load makes, format upgrade included)."""
        if self._doc is None:
            if self._bytes is None:
                raise ValueError("LoadedSkill without a document or its bytes")
            self._doc = _skill_document(*self._bytes)
        return self._doc

    @doc.setter
    def doc(self, value: CommentedMap) -> None:
        self._doc = value


# --------------------------------------------------------------------------- pydantic errors


@cache
def _known_fields() -> tuple[str, ...]:
    names: set[str] = set()
    for obj in vars(models).values():
        if isinstance(obj, type) and issubclass(obj, BaseModel) and obj is not BaseModel:
            names.update(obj.model_fields)
    return tuple(sorted(names))


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _pydantic_items(exc: ValidationError) -> list[tuple[FieldPath, str, bool]]:
    """(path, message, at_key) for each pydantic error, in friendlier words."""
    out: list[tuple[FieldPath, str, bool]] = []
    for err in exc.errors(include_url=False):
        loc: FieldPath = tuple(err["loc"])
        kind = err["type"]
        msg = str(err["msg"]).removeprefix("Value error, ").replace("valid array", "valid list")
        if kind == "missing":
            out.append((loc, "required key is missing", False))
        elif kind == "extra_forbidden":
            key = str(loc[-1]) if loc else "?"
            close = difflib.get_close_matches(key, _known_fields(), n=1, cutoff=0.75)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            out.append((loc, f"unknown key '{key}'{hint}", True))
        elif kind in ("model_type", "dict_type"):
            out.append((loc, f"must be a mapping, got {_short(err.get('input'))}", False))
        elif kind == "union_tag_invalid" or kind == "union_tag_not_found":
            out.append((loc, msg, False))
        else:
            out.append((loc, f"{msg} (got {_short(err.get('input'))})", False))
    return out


def _clean_path(doc: Any, loc: FieldPath) -> FieldPath:
    """Drop pydantic's union-tag parts (absent from the document) from a path."""
    node = doc
    kept: list[str | int] = []
    for i, part in enumerate(loc):
        last = i == len(loc) - 1
        if isinstance(node, dict):
            if part in node or last:
                kept.append(part)
                node = node.get(part) if part in node else None
            continue
        kept.append(part)
        if isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        else:
            node = None
    return tuple(kept)


def _validate(model: type[M], plain: Any, doc: Any, origin: str) -> tuple[M | None, list[Issue]]:
    # Strict JSON-mode validation: no "1" -> 1 or "0.5" -> 0.5 coercion, enums by value.
    # It applies the same type rules as the JSON Schema, so file, schema and model agree.
    try:
        return model.model_validate_json(json.dumps(plain, allow_nan=True), strict=True), []
    except ValidationError as exc:
        issues = []
        for loc, message, at_key in _pydantic_items(exc):
            path = _clean_path(plain, loc)
            line, col = position_of(doc, path, at_key=at_key) if doc is not None else (None, None)
            issues.append(Issue(origin, format_path(path), message, line, col))
        return None, issues


def _sorted(issues: list[Issue]) -> list[Issue]:
    unique = list(dict.fromkeys(issues))
    return sorted(unique, key=lambda i: (i.line or 0, i.col or 0))


# --------------------------------------------------------------------------- parse cache

#: ``strep.cache`` kind of the parse cache: a file's plain data (``to_plain`` of its
#: document after a format check that changed nothing) as JSON, keyed by its bytes.
PARSE_CACHE = "yaml-plain"
_SKILL_KIND = f"skill-format-{FORMAT_VERSION}"
_BINDING_KIND = f"binding-format-{BINDING_FORMAT_VERSION}"
#: The code that turns bytes into plain data (parsing, limits, alias expansion, format
#: check) and the YAML library: part of the cache key (:func:`strep.cache.code_fingerprint`).
PARSE_CODE = (("skill/yamlio.py", "skill/migrations.py"), ("ruamel.yaml",))


def _plain_key(kind: str, raw: bytes) -> str:
    from strep.cache import code_fingerprint

    h = hashlib.sha256()
    for part in (kind.encode("utf-8"), raw, code_fingerprint(*PARSE_CODE).encode("utf-8")):
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def _cached_plain(kind: str, raw: bytes) -> Any | None:
    """The plain data stored for ``raw`` by an earlier full load of a file of ``kind``, or
    None. JSON gives back the same dicts (key order), lists, str, int, float (``repr``
    round-trips; NaN and infinities as their JSON extensions), bool and None."""
    from strep.cache import load_text

    text = load_text(PARSE_CACHE, _plain_key(kind, raw))
    if text is None:
        return None
    try:
        return json.loads(text)
    except ValueError:
        return None


def _store_plain(kind: str, raw: bytes, plain: Any) -> None:
    from strep.cache import store_text

    store_text(PARSE_CACHE, _plain_key(kind, raw), json.dumps(plain, allow_nan=True))


# --------------------------------------------------------------------------- skill files


def _resolve_skill_file(path: str | Path) -> Path:
    p = Path(path)
    return p / SKILL_FILE if p.is_dir() else p


def _skill_file_for_write(path: str | Path) -> Path:
    """A skill directory (existing, or any path not ending in .yaml/.yml) or a file."""
    p = Path(path)
    return p / SKILL_FILE if p.is_dir() or p.suffix not in (".yaml", ".yml") else p


def _read_limited(path: Path, origin: str) -> bytes:
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise SkillValidationError(origin, [Issue(origin, "<file>", "no such file")]) from None
    except OSError as exc:
        raise SkillValidationError(origin, [Issue(origin, "<file>", str(exc))]) from None
    if size > MAX_FILE_BYTES:
        raise SkillValidationError(
            origin,
            [
                Issue(
                    origin,
                    "<file>",
                    f"file is {size / 1e6:.1f} MB; files above "
                    f"{MAX_FILE_BYTES // (1024 * 1024)} MB are refused",
                )
            ],
        )
    try:
        with open(path, "rb") as fh:
            return fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise SkillValidationError(origin, [Issue(origin, "<file>", str(exc))]) from None


def _file_checks(
    skill_plain: Any, doc: Any, origin: str, skill_dir: Path, *, strict: bool
) -> tuple[list[Issue], list[str]]:
    """Hashes of source.files, phase windows inside trajectory.npz, presence (strict)."""
    issues: list[Issue] = []
    warnings: list[str] = []

    def here(path: FieldPath, message: str, *, at_key: bool = True) -> Issue:
        line, col = position_of(doc, path, at_key=at_key)
        return Issue(origin, format_path(path), message, line, col)

    source = skill_plain.get("source") if isinstance(skill_plain, dict) else None
    files = source.get("files") if isinstance(source, dict) else None
    files = files if isinstance(files, dict) else {}
    for rel, recorded in files.items():
        parts = rel.replace("\\", "/").split("/")
        if rel.startswith("/") or ".." in parts or not isinstance(recorded, str):
            continue  # reported by the rules
        target = skill_dir / rel
        path = ("source", "files", rel)
        if not target.is_file():
            item = here(path, f"file {rel} is missing from the skill directory")
            if strict:
                issues.append(item)
            else:
                warnings.append(str(item))
            continue
        actual = sha256_file(target)
        if actual != recorded:
            issues.append(
                here(
                    path,
                    f"sha256 mismatch: {rel} hashes to {actual[:12]}..., the skill records "
                    f"{recorded[:12]}... (the file changed after acquisition)",
                    at_key=False,
                )
            )
    trajectory = skill_dir / TRAJECTORY_FILE
    if trajectory.is_file():
        from strep.errors import StrepInputError
        from strep.skill.trajectory import load_trajectory

        try:
            n_frames = load_trajectory(trajectory)[0].shape[0]
        except StrepInputError as exc:
            message = str(exc).removeprefix(f"{trajectory}: ")
            issues.append(Issue(origin, TRAJECTORY_FILE, message, None, None))
        else:
            phases = skill_plain.get("phases") if isinstance(skill_plain, dict) else None
            for k, phase in enumerate(phases if isinstance(phases, list) else []):
                window = rules._window(phase.get("frames") if isinstance(phase, dict) else None)
                if window is not None and window[1] >= n_frames:
                    issues.append(
                        here(
                            ("phases", k, "frames"),
                            f"window [{window[0]}, {window[1]}] ends after the last frame "
                            f"of trajectory.npz ({n_frames} frames: 0..{n_frames - 1})",
                            at_key=False,
                        )
                    )
        if TRAJECTORY_FILE not in files:
            warnings.append(str(here(("source", "files"), "trajectory.npz is not hashed here")))
    elif strict:
        issues.append(
            Issue(origin, TRAJECTORY_FILE, "missing (needed to compile the skill)", None, None)
        )
    if strict and not (skill_dir / SOURCE_DIR).is_dir():
        issues.append(Issue(origin, SOURCE_DIR, "source scene directory missing", None, None))
    for link, where in _escaping_links(skill_dir):
        item = Issue(origin, link, f"symbolic link points outside the skill directory (to {where})")
        if strict:
            issues.append(item)
        else:
            warnings.append(str(item))
    return issues, warnings


def _escaping_links(skill_dir: Path) -> list[tuple[str, str]]:
    """``(relative path, resolved target)`` of every symlink under ``skill_dir`` that leads
    outside it (a skill directory is copied and shared as a unit; such a link would make
    its hashes vouch for a file elsewhere)."""
    root = skill_dir.resolve()
    out: list[tuple[str, str]] = []
    for dirpath, dirnames, filenames in os.walk(skill_dir):
        for name in sorted([*dirnames, *filenames]):
            path = Path(dirpath) / name
            if not path.is_symlink():
                continue
            target = path.resolve()
            if target != root and root not in target.parents:
                out.append((path.relative_to(skill_dir).as_posix(), str(target)))
    return sorted(out)


def _parse_document(data: bytes, origin: str) -> CommentedMap:
    """The round-trip document (a mapping) of ``data``, or SkillValidationError."""
    try:
        doc = parse_yaml(data, origin)
    except ParseFailed as failed:
        raise SkillValidationError(origin, [failed.issue]) from None
    if not isinstance(doc, CommentedMap):
        kind = "a list" if isinstance(doc, list) else f"a {type(doc).__name__} scalar"
        raise SkillValidationError(
            origin, [Issue(origin, "<root>", f"expected a mapping at the top, got {kind}", 1, 1)]
        )
    return doc


def _to_plain(doc: Any, origin: str) -> Any:
    try:
        return to_plain(doc, origin)
    except ParseFailed as failed:
        raise SkillValidationError(origin, [failed.issue]) from None


def load_skill_bytes(
    data: bytes | str,
    *,
    origin: str = "<skill>",
    skill_dir: Path | None = None,
    strict: bool = False,
) -> LoadedSkill:
    """Validate a skill file's content. ``skill_dir`` (the directory holding trajectory.npz
    and source/) enables the file checks; ``strict`` turns missing files into errors.

    A file whose bytes were parsed before (the parse cache, :func:`_cached_plain`) and
    that is clean (valid, no warning but a missing modeline) is validated from the cached
    data, its ``doc`` parsed on first use; any other goes the full way, whose messages
    carry line and column."""
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    clean = _load_skill_clean(raw, origin, skill_dir, strict)
    if clean is not None:
        return clean
    return _load_skill_full(raw, origin, skill_dir, strict)


def _skill_document(raw: bytes, origin: str) -> CommentedMap:
    """The round-trip document of a clean skill file's bytes (format upgrade applied)."""
    doc = _parse_document(raw, origin)
    migrations.upgrade(doc)
    return doc


def _modeline_warnings(raw: bytes, origin: str) -> list[str]:
    if _has_modeline(raw):
        return []
    return [f"{origin}:1:1: <file>: line 1 should be the modeline '{SKILL_MODELINE}'"]


def _load_skill_clean(
    raw: bytes, origin: str, skill_dir: Path | None, strict: bool
) -> LoadedSkill | None:
    """The skill of ``raw`` from the parse cache when the file is clean: the model
    validates, no rule or file check finds anything, no vector is normalised (and the
    cached data was stored after a format check that upgraded nothing). None otherwise:
    the full load then reports what it finds, positioned, exactly as without a cache."""
    plain = _cached_plain(_SKILL_KIND, raw)
    if plain is None:
        return None
    skill, issues = _validate(Skill, plain, None, origin)
    if skill is None or issues or rules.skill_rules(plain):
        return None
    if list(rules.near_unit_vectors(plain)):  # (a generator)
        return None
    if skill_dir is not None:
        file_issues, file_warnings = _file_checks(plain, None, origin, skill_dir, strict=strict)
        if file_issues or file_warnings:
            return None
    return LoadedSkill(
        skill=skill,
        path=Path(origin),
        sha256=sha256_bytes(raw),
        warnings=_modeline_warnings(raw, origin),
        _bytes=(raw, origin),
    )


def _load_skill_full(raw: bytes, origin: str, skill_dir: Path | None, strict: bool) -> LoadedSkill:
    """Parse, upgrade, validate and check ``raw``; every problem positioned."""
    doc = _parse_document(raw, origin)
    warnings: list[str] = []
    issues: list[Issue] = []
    try:
        warnings += [
            str(Issue(origin, "strep", note, *position_of(doc, ("strep",))))
            for note in migrations.upgrade(doc)
        ]
    except migrations.FormatProblem as problem:
        line, col = position_of(doc, ("strep",))
        issue = Issue(origin, "strep", str(problem), line, col)
        if problem.fatal:
            raise SkillValidationError(origin, [issue]) from None
        issues.append(issue)
    upgraded_nothing = not warnings and not issues
    plain = _to_plain(doc, origin)
    skill, shape_issues = _validate(Skill, plain, doc, origin)
    issues += [
        i
        for i in shape_issues
        if not (i.path == "strep" and any(j.path == "strep" for j in issues))
    ]
    issues += positioned(doc, origin, rules.skill_rules(plain))
    for path, norm in rules.near_unit_vectors(plain):
        line, col = position_of(doc, path)
        message = f"norm {norm:.6f}: normalised to unit length"
        warnings.append(str(Issue(origin, format_path(path), message, line, col)))
    warnings += _modeline_warnings(raw, origin)
    if skill_dir is not None:
        file_issues, file_warnings = _file_checks(plain, doc, origin, skill_dir, strict=strict)
        issues += file_issues
        warnings += file_warnings
    if issues or skill is None:
        raise SkillValidationError(origin, _sorted(issues))
    if upgraded_nothing:
        _store_plain(_SKILL_KIND, raw, plain)
    return LoadedSkill(
        skill=skill, path=Path(origin), sha256=sha256_bytes(raw), warnings=warnings, _doc=doc
    )


def _has_modeline(raw: bytes) -> bool:
    first = raw.split(b"\n", 1)[0].strip().removeprefix(b"\xef\xbb\xbf")
    return first.startswith(b"# yaml-language-server: $schema=")


def load_skill(path: str | Path, *, strict: bool = False, check_files: bool = True) -> LoadedSkill:
    """Load and validate a skill: a skill directory or its ``skill.yaml``.

    Raises SkillValidationError listing every problem (``file:line:col: field: message``).
    With ``check_files`` the hashes of ``source.files`` are verified and phase windows are
    checked against ``trajectory.npz`` when present; with ``strict`` missing files are
    errors rather than warnings.
    """
    file = _resolve_skill_file(path)
    origin = str(file)
    raw = _read_limited(file, origin)
    loaded = load_skill_bytes(
        raw, origin=origin, skill_dir=file.parent if check_files else None, strict=strict
    )
    loaded.path = file
    return loaded


def check_skill(skill: Skill, *, origin: str = "<skill>") -> list[Issue]:
    """The SPEC section 5 rules (no file checks) for a skill built in code."""
    plain = skill.model_dump(mode="json")
    return positioned(None, origin, rules.skill_rules(plain))


def _dump_checked(text: str, origin: str, loader: Any) -> None:
    """Re-read text about to be written; refuse to write it when it is not valid."""
    loader(text.encode("utf-8"), origin=origin)


def save_skill(obj: LoadedSkill | Skill, path: str | Path | None = None) -> str:
    """Write a skill atomically and return the sha256 of the written bytes.

    A :class:`LoadedSkill` is written back through its ``CommentedMap`` (comments, key order
    and flow style survive; only edited values change) to ``path`` or its own path, and its
    ``doc``, ``sha256`` and ``path`` are updated. A fresh :class:`Skill` becomes a new file
    starting with the schema modeline. ``path`` may be a skill directory. The text is
    validated before anything is replaced: an invalid skill raises SkillValidationError and
    leaves the old file untouched.
    """
    if isinstance(obj, LoadedSkill):
        target = _skill_file_for_write(path) if path is not None else obj.path
        skill = obj.skill
        issues = check_skill(skill, origin=str(target))
        if issues:
            raise SkillValidationError(str(target), issues)
        merge_value(obj.doc, skill.model_dump(mode="json", exclude_unset=True))
        text = dump_yaml(obj.doc)
        if not text.startswith("# yaml-language-server:"):
            text = SKILL_MODELINE + "\n" + text
    else:
        if path is None:
            raise TypeError("save_skill(skill, path): a fresh Skill needs a path")
        target = _skill_file_for_write(path)
        skill = obj
        issues = check_skill(skill, origin=str(target))
        if issues:
            raise SkillValidationError(str(target), issues)
        text = (
            SKILL_MODELINE
            + "\n"
            + dump_yaml(to_node(skill.model_dump(mode="json", exclude_none=True)))
        )
    reread = load_skill_bytes(text.encode("utf-8"), origin=str(target))
    write_text_output(target, text, what="skill file")
    if isinstance(obj, LoadedSkill):
        obj.path = target
        obj.sha256 = reread.sha256
        obj.doc = reread.doc
    return reread.sha256


# --------------------------------------------------------------------------- bindings


def load_binding_bytes(data: bytes | str, *, origin: str = "<deployment>") -> DeploymentBinding:
    """Validate the content of a ``deployment.yaml`` (from the parse cache when its bytes
    were parsed before and it is valid: :func:`load_skill_bytes`)."""
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    plain = _cached_plain(_BINDING_KIND, raw)
    if plain is not None:
        binding, issues = _validate(DeploymentBinding, plain, None, origin)
        if binding is not None and not issues and not rules.binding_rules(plain):
            return binding
    return _load_binding_full(raw, origin)


def _load_binding_full(raw: bytes, origin: str) -> DeploymentBinding:
    """Parse, check the format of and validate a binding's bytes; problems positioned."""
    doc = _parse_document(raw, origin)
    issues: list[Issue] = []
    try:
        migrations.upgrade(
            doc, current=BINDING_FORMAT_VERSION, oldest=BINDING_FORMAT_VERSION, steps={}
        )
    except migrations.FormatProblem as problem:
        line, col = position_of(doc, ("strep",))
        issue = Issue(origin, "strep", str(problem), line, col)
        if problem.fatal:
            raise SkillValidationError(origin, [issue]) from None
        issues.append(issue)
    plain = _to_plain(doc, origin)
    binding, shape_issues = _validate(DeploymentBinding, plain, doc, origin)
    issues += [i for i in shape_issues if not (i.path == "strep" and issues)]
    issues += positioned(doc, origin, rules.binding_rules(plain))
    if issues or binding is None:
        raise SkillValidationError(origin, _sorted(issues))
    _store_plain(_BINDING_KIND, raw, plain)  # valid: its format check changed nothing
    return binding


def load_binding(path: str | Path) -> DeploymentBinding:
    """Load and validate a deployment binding: a ``deployment.yaml`` or a scene directory
    holding one."""
    file = Path(path)
    if file.is_dir():
        file = file / BINDING_FILE
    origin = str(file)
    return load_binding_bytes(_read_limited(file, origin), origin=origin)


def binding_text(binding: DeploymentBinding, *, origin: str = BINDING_FILE) -> str:
    """The validated ``deployment.yaml`` text of a binding (what :func:`save_binding` writes)."""
    issues = positioned(None, origin, rules.binding_rules(binding.model_dump(mode="json")))
    if issues:
        raise SkillValidationError(origin, issues)
    text = dump_yaml(to_node(binding.model_dump(mode="json", exclude_none=True)))
    load_binding_bytes(text.encode("utf-8"), origin=origin)
    return text


def save_binding(binding: DeploymentBinding, path: str | Path) -> str:
    """Write a binding atomically (validated first); returns the sha256 of the bytes."""
    target = Path(path)
    if target.is_dir():
        target = target / BINDING_FILE
    text = binding_text(binding, origin=str(target))
    write_text_output(target, text, what="deployment binding")
    return sha256_bytes(text.encode("utf-8"))


# --------------------------------------------------------------------------- VLM replies

ReplyKind = Literal["source", "deploy", "grasps"]
_REPLIES: dict[str, tuple[type[BaseModel], Any]] = {
    "source": (SourceReply, rules.source_reply_rules),
    "deploy": (DeployReply, rules.deploy_reply_rules),
    "grasps": (GraspReply, rules.grasp_reply_rules),
}


def _json_positions(text: str) -> Any:
    try:
        from strep.skill.yamlio import MAX_FLOW_DEPTH, flow_depth, make_yaml

        if flow_depth(text)[0] > MAX_FLOW_DEPTH:  # ruamel is slow on deep nesting
            return None
        return make_yaml().load(text)
    except Exception:  # positions are a nicety: JSON that YAML cannot read has none
        return None


def _reject_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


@overload
def validate_reply(
    kind: Literal["source"], data: bytes | str | dict[str, Any], *, origin: str
) -> SourceReply: ...
@overload
def validate_reply(
    kind: Literal["deploy"], data: bytes | str | dict[str, Any], *, origin: str
) -> DeployReply: ...
@overload
def validate_reply(
    kind: Literal["grasps"], data: bytes | str | dict[str, Any], *, origin: str
) -> GraspReply: ...
def validate_reply(
    kind: ReplyKind, data: bytes | str | dict[str, Any], *, origin: str
) -> BaseModel:
    """Validate a VLM reply (JSON text, bytes or parsed dict) into SourceReply, DeployReply
    or GraspReply. Raises SkillValidationError whose ``issues`` (positioned in the JSON text
    when given as text) can be sent back to the VLM for a retry."""
    if kind not in _REPLIES:
        raise ValueError(f"unknown reply kind {kind!r}; expected one of {sorted(_REPLIES)}")
    model, rule = _REPLIES[kind]
    doc: Any = None
    if not isinstance(data, str | bytes | bytearray):
        plain: Any = data  # already parsed JSON
    else:
        raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
        try:
            from strep.skill.yamlio import decode_text

            text = decode_text(raw, origin)
        except ParseFailed as failed:
            raise SkillValidationError(origin, [failed.issue]) from None
        try:
            plain = json.loads(text, object_pairs_hook=_reject_duplicates)
        except json.JSONDecodeError as exc:
            raise SkillValidationError(
                origin, [Issue(origin, "<json>", f"invalid JSON: {exc.msg}", exc.lineno, exc.colno)]
            ) from None
        except (ValueError, RecursionError) as exc:
            raise SkillValidationError(
                origin, [Issue(origin, "<json>", f"invalid JSON: {exc}")]
            ) from None
        doc = _json_positions(text)
        if not isinstance(doc, CommentedMap):
            doc = None
    if not isinstance(plain, dict):
        raise SkillValidationError(
            origin, [Issue(origin, "<root>", f"expected a JSON object, got {type(plain).__name__}")]
        )
    reply, issues = _validate(model, plain, doc, origin)
    issues += positioned(doc, origin, rule(plain))
    if issues or reply is None:
        raise SkillValidationError(origin, _sorted(issues))
    return reply
