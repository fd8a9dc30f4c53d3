"""JSON Schemas: up to date, draft-07 clean, and in agreement with the models."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from strep.skill import SkillValidationError
from strep.skill.loader import _validate
from strep.skill.models import DeploymentBinding, Skill
from strep.skill.schema import SCHEMAS, check_schemas, generated, resolve_model, write_schemas
from strep.skill.yamlio import make_yaml, to_plain

ROOT = Path(__file__).resolve().parents[2]
SCHEMA_DIR = ROOT / "schemas"
DATA = Path(__file__).parent / "data"
BROKEN = Path(__file__).parent / "broken"


def _schema(name: str) -> dict[str, Any]:
    return json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text())


def _plain(path: Path) -> Any:
    return to_plain(make_yaml().load(path.read_text(encoding="utf-8")), str(path))


def test_committed_schemas_are_up_to_date() -> None:
    assert check_schemas(SCHEMA_DIR) == []


def test_every_registered_schema_is_written_and_the_missing_module_is_skipped(
    tmp_path: Path,
) -> None:
    written = {p.name for p in write_schemas(tmp_path)}
    assert {
        "skill.schema.json",
        "deployment.schema.json",
        "source-reply.schema.json",
        "deploy-reply.schema.json",
        "grasp-reply.schema.json",
    } <= written
    assert resolve_model("strep.no_such_module_yet:Model") is None
    assert check_schemas(tmp_path) == []
    (tmp_path / "skill.schema.json").write_text("{}\n")
    assert any("out of date" in p for p in check_schemas(tmp_path))


@pytest.mark.parametrize("text", list(generated().values()), ids=list(generated()))
def test_schemas_are_plain_draft07(text: str) -> None:
    schema = json.loads(text)
    assert schema["$schema"] == "http://json-schema.org/draft-07/schema#"
    jsonschema.Draft7Validator.check_schema(schema)
    jsonschema.Draft202012Validator.check_schema(schema)
    for word in ("prefixItems", "$defs", "unevaluatedProperties", "dependentRequired"):
        assert f'"{word}"' not in text
    assert "#/$defs/" not in text


@pytest.mark.parametrize("path", sorted((ROOT / "skills").glob("*/skill.yaml")), ids=str)
def test_six_skills_match_the_schema(path: Path) -> None:
    jsonschema.Draft7Validator(_schema("skill")).validate(_plain(path))


def test_examples_match_their_schemas() -> None:
    jsonschema.validate(_plain(DATA / "scene" / "deployment.yaml"), _schema("deployment"))
    for kind, name in (
        ("source", "source-reply"),
        ("deploy", "deploy-reply"),
        ("grasps", "grasp-reply"),
    ):
        data = json.loads((DATA / "replies" / f"{kind}.json").read_text())
        jsonschema.validate(data, _schema(name))


#: Model checks the schema cannot express: vector norms, finiteness, and integers written
#: as floats (JSON Schema's "integer" accepts 3.0; the model wants 3).
_VALUE_ONLY = ("unit vector", "zero vector", "finite")
_FLOAT_INT = re.compile(r"valid integer \(got -?\d+\.0\)")


def _shape_only(messages: list[str]) -> list[str]:
    return [
        m for m in messages if not any(w in m for w in _VALUE_ONLY) and not _FLOAT_INT.search(m)
    ]


def _model_shape_errors(model: type, plain: Any) -> list[str]:
    _, issues = _validate(model, plain, None, "x")
    return [i.message for i in issues]


def _corpus_plain() -> list[tuple[str, Any]]:
    out = []
    for path in sorted(BROKEN.rglob("*.yaml")):
        try:
            doc = make_yaml().load(path.read_bytes().decode("utf-8"))
            plain = to_plain(doc, str(path))
        except Exception:
            continue
        if isinstance(plain, dict):
            out.append((path.name, plain))
    return out


@pytest.mark.parametrize(("name", "plain"), _corpus_plain(), ids=[n for n, _ in _corpus_plain()])
def test_schema_and_model_agree_on_the_corpus(name: str, plain: Any) -> None:
    schema_errors = list(jsonschema.Draft7Validator(_schema("skill")).iter_errors(plain))
    model_errors = _model_shape_errors(Skill, plain)
    if schema_errors:
        assert model_errors, f"{name}: the schema rejects what the model accepts"
    shape_errors = _shape_only(model_errors)
    if shape_errors:
        assert schema_errors, f"{name}: the model rejects {shape_errors} but the schema accepts"


_SKILL_TEXTS = [p.read_text() for p in sorted((ROOT / "skills").glob("*/skill.yaml"))]
_LEAF = (
    st.none()
    | st.booleans()
    | st.integers(-3, 200)
    | st.floats(-2, 2)
    | st.sampled_from(["point", "free", "target", "retain_video", "1.0.0", "x", "", "a b"])
)
_VALUE = st.recursive(
    _LEAF,
    lambda s: (
        st.lists(s, max_size=4)
        | st.dictionaries(
            st.sampled_from(["mode", "axis", "name", "frames", "point", "pose", "extra"]),
            s,
            max_size=3,
        )
    ),
    max_leaves=8,
)


@st.composite
def _mutated_plain(draw: st.DrawFn) -> Any:
    plain = to_plain(make_yaml().load(draw(st.sampled_from(_SKILL_TEXTS))), "x")
    node = plain
    while True:
        if isinstance(node, dict) and node:
            key = draw(st.sampled_from(sorted(node)))
        elif isinstance(node, list) and node:
            key = draw(st.integers(0, len(node) - 1))
        else:
            return plain
        if draw(st.booleans()) or not isinstance(node[key], dict | list):
            if isinstance(node, dict) and draw(st.booleans()):
                del node[key]
            else:
                node[key] = draw(_VALUE)
            return plain
        node = node[key]


@settings(
    max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(_mutated_plain())
def test_schema_and_model_agree_on_mutated_skills(plain: Any) -> None:
    validator = jsonschema.Draft7Validator(_schema("skill"))
    schema_ok = validator.is_valid(plain)
    model_errors = _model_shape_errors(Skill, plain)
    shape_errors = _shape_only(model_errors)
    assert schema_ok == (not shape_errors), (plain, model_errors)


def test_binding_schema_rejects_what_the_model_rejects() -> None:
    plain = _plain(DATA / "scene" / "deployment.yaml")
    plain["grasps"]["proposals"][0]["opening"] = {"cue": "pixels"}
    assert not jsonschema.Draft7Validator(_schema("deployment")).is_valid(plain)
    with pytest.raises(ValidationError):
        DeploymentBinding.model_validate(plain)


def test_check_jsonschema_cli_accepts_the_skills() -> None:
    exe = Path(sys.executable).parent / "check-jsonschema"
    if not exe.exists():
        pytest.skip("check-jsonschema is not installed in this environment")
    files = sorted(str(p) for p in (ROOT / "skills").glob("*/skill.yaml"))
    out = subprocess.run(
        [str(exe), "--schemafile", str(SCHEMA_DIR / "skill.schema.json"), *files],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    bad = subprocess.run(
        [
            str(exe),
            "--schemafile",
            str(SCHEMA_DIR / "skill.schema.json"),
            str(BROKEN / "unknown_top_key.yaml"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode != 0


def test_registry_names_the_batch_manifest_lazily() -> None:
    entry = next(e for e in SCHEMAS if e.name == "batch-manifest")
    assert entry.model == "strep.batch.manifest:BatchManifest"
    assert SkillValidationError  # the loader module imports cleanly beside the registry
