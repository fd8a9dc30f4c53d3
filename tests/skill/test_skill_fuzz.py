"""Property tests: the loaders never raise anything but SkillValidationError.

Random text, random bytes, mutated copies of real skills and random YAML-shaped data are
fed to the skill loader, the binding loader and the reply validator; each either returns
a model or raises the project's own validation error, never another exception.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from strep.skill import SkillValidationError, load_binding_bytes, load_skill_bytes, validate_reply
from strep.skill.yamlio import dump_yaml, to_node

SKILLS = Path(__file__).resolve().parents[2] / "skills"
TEXTS = [p.read_text() for p in sorted(SKILLS.glob("*/skill.yaml"))]
FUZZ = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)


def _load_quietly(data: bytes | str) -> None:
    try:
        load_skill_bytes(data, origin="fuzz.yaml")
    except SkillValidationError as exc:
        assert exc.issues, "an error always names at least one issue"
        assert str(exc).startswith("fuzz.yaml: ")


@FUZZ
@given(st.text(max_size=400))
def test_random_text(text: str) -> None:
    _load_quietly(text)


@FUZZ
@given(st.binary(max_size=400))
def test_random_bytes(data: bytes) -> None:
    _load_quietly(data)


_SNIPPETS = st.sampled_from(
    [
        "\t",
        "&a ",
        "*a",
        "!!binary ",
        "!tag ",
        "{",
        "}",
        "[",
        "]",
        ": ",
        "- ",
        "#",
        "'",
        '"',
        "\n",
        "  ",
        "null",
        "~",
        "1e999",
        ".nan",
        "-0",
        "2026-13-45",
        "? ",
        "<<: *a",
        "|",
        ">",
        "---",
        "...",
        "%YAML 1.1",
        "\x00",
        "\ufeff",
        "\u2028",
        "0x1F",
        "yes",
        "1_000",
    ]
)


@st.composite
def _mutated(draw: st.DrawFn) -> str:
    text = draw(st.sampled_from(TEXTS))
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        j = min(len(text), i + draw(st.integers(0, 12)))
        op = draw(st.sampled_from(["delete", "insert", "replace", "dupline", "swaplines"]))
        if op == "delete":
            text = text[:i] + text[j:]
        elif op == "insert":
            text = text[:i] + draw(_SNIPPETS | st.text(max_size=6)) + text[i:]
        elif op == "replace":
            text = text[:i] + draw(_SNIPPETS) + text[j:]
        else:
            lines = text.split("\n")
            a = draw(st.integers(0, len(lines) - 1))
            b = draw(st.integers(0, len(lines) - 1))
            if op == "dupline":
                lines.insert(b, lines[a])
            else:
                lines[a], lines[b] = lines[b], lines[a]
            text = "\n".join(lines)
    return text


@FUZZ
@given(_mutated())
def test_mutated_skills(text: str) -> None:
    _load_quietly(text)


_SCALARS = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
)
_KEYS = st.sampled_from(
    [
        "strep",
        "name",
        "version",
        "phases",
        "frames",
        "motion",
        "reference",
        "orientation",
        "mode",
        "axis",
        "object_axis",
        "direction",
        "source",
        "target",
        "point",
        "normal",
        "pose",
        "quaternion",
        "files",
        "geometry",
        "objects",
        "x",
    ]
)
_DATA = st.recursive(
    _SCALARS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_KEYS, inner, max_size=5),
    max_leaves=25,
)


@FUZZ
@given(_DATA)
def test_random_yaml_shaped_data(data: object) -> None:
    try:
        text = dump_yaml(to_node(data))
    except Exception:
        return
    _load_quietly(text)
    with contextlib.suppress(SkillValidationError):
        load_binding_bytes(text, origin="fuzz-binding.yaml")


@st.composite
def _mutated_skill_data(draw: st.DrawFn) -> str:
    from strep.skill.yamlio import make_yaml

    doc = make_yaml().load(draw(st.sampled_from(TEXTS)))
    node = doc
    for _ in range(draw(st.integers(1, 4))):
        if isinstance(node, dict) and node:
            key = draw(st.sampled_from(sorted(node, key=str)))
            if draw(st.booleans()) or not isinstance(node[key], dict | list):
                node[key] = draw(_DATA)
                break
            node = node[key]
        elif isinstance(node, list) and node:
            i = draw(st.integers(0, len(node) - 1))
            if draw(st.booleans()) or not isinstance(node[i], dict | list):
                node[i] = draw(_DATA)
                break
            node = node[i]
    return dump_yaml(doc)


@settings(FUZZ, max_examples=60)
@given(_mutated_skill_data())
def test_skills_with_a_random_value(text: str) -> None:
    _load_quietly(text)


@FUZZ
@given(st.sampled_from(["source", "deploy", "grasps"]), _DATA)
def test_replies(kind: str, data: object) -> None:
    for payload in (data, json.dumps(data, allow_nan=True)):
        with contextlib.suppress(SkillValidationError):
            validate_reply(kind, payload, origin="reply.json")  # type: ignore[call-overload]


_REL = st.lists(
    st.sampled_from([*"ab./\\:~ \x00-_", "..", "source/", "trajectory.npz", "rgb.png"]),
    max_size=8,
).map("".join)


@FUZZ
@given(st.dictionaries(_REL, st.text(alphabet="0123456789abcdefABC", max_size=70), max_size=4))
def test_random_source_files_with_file_checks(files: dict[str, str]) -> None:
    skill_dir = Path(__file__).parent / "data" / "scene"  # a real folder, no skill files
    text = TEXTS[0].replace("  files: {}", "  files: " + json.dumps(files))
    for strict in (False, True):
        try:
            load_skill_bytes(text, origin="fuzz.yaml", skill_dir=skill_dir, strict=strict)
        except SkillValidationError as exc:
            assert exc.issues
