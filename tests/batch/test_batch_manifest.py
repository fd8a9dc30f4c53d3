"""The batch manifest: validation with lines and fields, globs, pairing, content keys."""

from __future__ import annotations

from pathlib import Path

import pytest

from strep.batch.manifest import BatchManifest, Pairing, load_manifest
from strep.batch.plan import dir_digest, plan_jobs
from strep.batch.runner import plan_batch
from strep.errors import StrepInputError


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_product_manifest_plans_every_pair_sorted(workspace: Path) -> None:
    jobs = plan_batch(workspace / "batch.yaml", workspace / "out")
    assert [j.name for j in jobs] == [
        "insert__desk",
        "insert__kitchen",
        "place__desk",
        "place__kitchen",
        "pour__desk",
        "pour__kitchen",
    ]
    assert all(j.out_dir == (workspace / "out" / j.name).resolve() for j in jobs)
    assert all(j.settings == {"rate_hz": 50} for j in jobs)
    assert len({j.key for j in jobs}) == 6


def test_unknown_key_is_an_error_with_its_line(workspace: Path) -> None:
    m = write(workspace / "bad.yaml", "skills: [skills/*]\nscenes: [scenes/*]\nrate_hz: 50\n")
    with pytest.raises(StrepInputError) as err:
        load_manifest(m)
    assert f"{m}:3: rate_hz: Extra inputs are not permitted" in str(err.value)


def test_wrong_pairing_and_field_types_are_listed_together(workspace: Path) -> None:
    m = write(workspace / "bad.yaml", "skills: skills/*\nscenes: [scenes/*]\npairing: cross\n")
    with pytest.raises(StrepInputError) as err:
        load_manifest(m)
    text = str(err.value)
    assert f"{m}:1: skills:" in text
    assert f"{m}:3: pairing:" in text


def test_explicit_pairs_need_pairs_and_nothing_else(workspace: Path) -> None:
    with pytest.raises(StrepInputError, match="explicit needs a non-empty 'pairs'"):
        load_manifest(write(workspace / "m.yaml", "pairing: explicit\n"))
    with pytest.raises(StrepInputError, match="only for pairing: explicit"):
        load_manifest(
            write(
                workspace / "m.yaml",
                "skills: [a]\nscenes: [b]\npairs: [{skill: a, scene: b}]\n",
            )
        )


def test_explicit_and_zip_pairing(workspace: Path) -> None:
    m = write(
        workspace / "m.yaml",
        "pairing: explicit\npairs:\n"
        "  - {skill: skills/pour, scene: scenes/desk, instruction: Pour the tea.}\n"
        "  - {skill: skills/place, scene: scenes/kitchen}\n"
        "instruction: Do it.\n",
    )
    jobs = plan_batch(m, workspace / "out")
    assert [(j.name, j.instruction) for j in jobs] == [
        ("pour__desk", "Pour the tea."),
        ("place__kitchen", "Do it."),
    ]
    z = write(
        workspace / "z.yaml",
        "pairing: zip\nskills: [skills/pour, skills/place]\nscenes: [scenes/*]\n",
    )
    assert [j.name for j in plan_batch(z, workspace / "out")] == [
        "pour__desk",
        "place__kitchen",
    ]
    z3 = write(workspace / "z3.yaml", "pairing: zip\nskills: [skills/*]\nscenes: [scenes/*]\n")
    with pytest.raises(StrepInputError, match="3 skills and 2 scenes"):
        plan_batch(z3, workspace / "out")


def test_paths_that_do_not_resolve_are_named(workspace: Path) -> None:
    m = write(workspace / "m.yaml", "skills: [skills/pour, skills/nope]\nscenes: [scenes/*]\n")
    with pytest.raises(StrepInputError, match=r"skills\[1\] 'skills/nope': no such skill"):
        plan_batch(m, workspace / "out")
    m = write(workspace / "m.yaml", "skills: [scenes/desk]\nscenes: [scenes/*]\n")
    with pytest.raises(StrepInputError, match="not a skill directory"):
        plan_batch(m, workspace / "out")
    m = write(workspace / "m.yaml", "skills: [skills/*]\nscenes: [scen*/x*]\n")
    with pytest.raises(StrepInputError, match="matches no scene directory"):
        plan_batch(m, workspace / "out")


def test_two_jobs_with_one_output_name_are_refused(workspace: Path) -> None:
    other = workspace / "more" / "desk"
    other.mkdir(parents=True)
    (other / "camera.yaml").write_text("x: 1\n", encoding="utf-8")
    m = write(workspace / "m.yaml", "skills: [skills/pour]\nscenes: [scenes/desk, more/desk]\n")
    with pytest.raises(StrepInputError, match="two jobs would write to"):
        plan_batch(m, workspace / "out")


def test_key_follows_every_input_byte_and_setting(workspace: Path) -> None:
    def keys(settings: dict[str, object] | None = None) -> dict[str, str]:
        manifest = BatchManifest(
            skills=["skills/*"],
            scenes=["scenes/*"],
            pairing=Pairing.product,
            settings=settings or {"rate_hz": 50},
        )
        return {j.name: j.key for j in plan_jobs(manifest, workspace, workspace / "out")}

    before = keys()
    assert keys() == before
    (workspace / "scenes" / "desk" / "rgb.png").write_bytes(b"rgb-edited")
    after = keys()
    changed = {n for n in before if before[n] != after[n]}
    assert changed == {"pour__desk", "place__desk", "insert__desk"}
    (workspace / "scenes" / "desk" / ".hidden").write_bytes(b"x")  # hidden files are ignored
    assert keys() == after
    assert all(keys({"rate_hz": 100})[n] != after[n] for n in after)


def test_dir_digest_sees_renames(tmp_path: Path) -> None:
    (tmp_path / "a.txt").write_text("x")
    d1 = dir_digest(tmp_path)
    (tmp_path / "a.txt").rename(tmp_path / "b.txt")
    assert dir_digest(tmp_path) != d1


def test_schema_has_the_fields(workspace: Path) -> None:
    schema = BatchManifest.model_json_schema()
    assert set(schema["properties"]) == {
        "strep",
        "skills",
        "scenes",
        "pairing",
        "pairs",
        "settings",
        "instruction",
    }
    assert schema["additionalProperties"] is False


def test_generated_schema_accepts_the_documented_manifests(workspace: Path) -> None:
    import json

    import jsonschema

    schema_path = Path(__file__).resolve().parents[2] / "schemas" / "batch-manifest.schema.json"
    schema = json.loads(schema_path.read_text(encoding="utf-8"))
    validator = jsonschema.Draft7Validator(schema)
    good = [
        {"strep": 1, "skills": ["skills/*"], "scenes": ["scenes/*"], "settings": {"a": 1}},
        {"pairing": "explicit", "pairs": [{"skill": "a", "scene": "b", "instruction": "Go."}]},
    ]
    for doc in good:
        assert list(validator.iter_errors(doc)) == []
        BatchManifest.model_validate(doc)
    assert list(validator.iter_errors({"skills": [], "rate_hz": 1})) != []
