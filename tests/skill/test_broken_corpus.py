"""The broken-skill corpus: every file in tests/skill/broken is refused with exit 2, the
expected message at the expected line (expected.tsv), and no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from strep.cli import app
from strep.skill import SkillValidationError, load_skill
from strep.skill.yamlio import MAX_FILE_BYTES

BROKEN = Path(__file__).parent / "broken"


def _table() -> list[tuple[str, int | None, str]]:
    rows = []
    for line in (BROKEN / "expected.tsv").read_text(encoding="utf-8").splitlines():
        if line.startswith("#") or not line.strip():
            continue
        name, ln, fragment = line.split("\t")
        rows.append((name, None if ln == "-" else int(ln), fragment))
    return rows


CASES = _table()


def test_corpus_is_large_and_complete() -> None:
    names = [name for name, _, _ in CASES]
    assert len(names) >= 40
    assert len(set(names)) == len(names)
    on_disk = {p.name for p in BROKEN.iterdir() if p.name != "expected.tsv"}
    assert on_disk == set(names), "every corpus entry needs a row in expected.tsv and back"
    assert len({fragment for _, _, fragment in CASES}) == len(CASES), "fragments are distinct"


@pytest.mark.parametrize(("name", "line", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_broken_file_is_refused_with_its_message(
    name: str, line: int | None, fragment: str
) -> None:
    with pytest.raises(SkillValidationError) as info:
        load_skill(BROKEN / name)
    hits = [issue for issue in info.value.issues if fragment in str(issue)]
    assert hits, f"expected {fragment!r} in:\n{info.value}"
    if line is not None:
        assert any(issue.line == line for issue in hits), str(info.value)
    for issue in info.value.issues:  # file:line:col: path: message
        assert str(issue).startswith(str(BROKEN / name))


@pytest.mark.parametrize(("name", "line", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_cli_validate_exits_2_without_traceback(name: str, line: int | None, fragment: str) -> None:
    result = CliRunner().invoke(app, ["validate", str(BROKEN / name)])
    assert result.exit_code == 2, result.output
    assert fragment in result.output
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_real_process_reports_all_and_no_traceback() -> None:
    """One subprocess over the whole corpus: exit 2, every file named, no traceback."""
    paths = [str(BROKEN / name) for name, _, _ in CASES]
    out = subprocess.run(
        [sys.executable, "-c", "from strep.cli import main; main()", "validate", *paths],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    for name, _, fragment in CASES:
        assert fragment in out.stderr, name


def test_file_above_size_limit_is_refused(tmp_path: Path) -> None:
    big = tmp_path / "skill.yaml"
    with open(big, "wb") as fh:  # 50 MB of a valid-looking comment: never parsed
        fh.write(b"# yaml-language-server: $schema=../../schemas/skill.schema.json\n")
        block = b"# " + b"x" * 1021 + b"\n"
        for _ in range(50 * 1024):
            fh.write(block)
    assert big.stat().st_size > MAX_FILE_BYTES
    result = CliRunner().invoke(app, ["validate", str(big)])
    assert result.exit_code == 2
    assert "files above 10 MB are refused" in result.output
    assert "Traceback" not in result.output
