"""``strep validate``, ``strep schema`` and ``strep diff``: the skill-DSL commands.

Thin layers over :mod:`strep.skill`: ``validate`` loads every skill (directory,
``skill.yaml``, or a folder searched recursively) and deployment binding and lists every
error of every invalid file (exit 2); ``schema`` writes or checks ``schemas/*.schema.json``
(exit 1 when stale); ``diff`` prints the semantic differences of two skills (exit 0 equal,
1 different). The skill modules are imported inside the command bodies so ``strep --help``
stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add validate, schema and diff to ``app``."""
    app.command("validate")(validate)
    app.command("schema")(schema)
    app.command("diff")(diff)


def _targets(paths: list[Path]) -> list[tuple[str, Path]]:
    """(kind, file) of every skill/binding named by ``paths`` (directories searched)."""
    found: list[tuple[str, Path]] = []
    for path in paths:
        if path.is_dir():
            if (path / "skill.yaml").is_file() or (path / "deployment.yaml").is_file():
                for name, kind in (("skill.yaml", "skill"), ("deployment.yaml", "binding")):
                    if (path / name).is_file():
                        found.append((kind, path / name))
                continue
            hits = sorted(
                [("skill", p) for p in path.rglob("skill.yaml")]
                + [("binding", p) for p in path.rglob("deployment.yaml")],
                key=lambda item: str(item[1]),
            )
            if not hits:
                found.append(("none", path))
            found.extend(hits)
        elif path.name.startswith("deployment") and path.suffix in (".yaml", ".yml"):
            found.append(("binding", path))
        else:
            found.append(("skill", path))
    return found


def validate(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="Skill directories, skill.yaml or deployment.yaml files, or folders to search."
        ),
    ],
    strict: Annotated[
        bool,
        typer.Option(
            "--strict", help="Also report a missing trajectory.npz, source/ or hashed file."
        ),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print errors only.")] = False,
) -> None:
    """Validate skills and deployment bindings; exit 2 listing every error when one is bad."""
    from strep.skill.issues import SkillValidationError
    from strep.skill.loader import load_binding, load_skill

    bad = 0
    for kind, file in _targets(paths):
        if kind == "none":
            typer.echo(f"{file}: no skill.yaml or deployment.yaml found", err=True)
            bad += 1
            continue
        try:
            if kind == "binding":
                load_binding(file)
                warnings: list[str] = []
            else:
                warnings = load_skill(file, strict=strict).warnings
        except SkillValidationError as exc:
            typer.echo(str(exc), err=True)
            bad += 1
            continue
        if not quiet:
            typer.echo(f"ok {file}")
            for warning in warnings:
                typer.echo(f"  warning: {warning}", err=True)
    if bad:
        typer.echo(f"{bad} invalid file{'s' if bad != 1 else ''}", err=True)
        raise typer.Exit(code=2)


def schema(
    check: Annotated[
        bool,
        typer.Option(
            "--check", help="Do not write: exit 1 when a schema file is missing or stale."
        ),
    ] = False,
    out: Annotated[Path, typer.Option("--dir", "-d", help="Schema folder.")] = Path("schemas"),
) -> None:
    """Write (or check) schemas/*.schema.json from the pydantic models."""
    from strep.skill.schema import check_schemas, write_schemas

    if check:
        problems = check_schemas(out)
        for problem in problems:
            typer.echo(problem, err=True)
        if problems:
            raise typer.Exit(code=1)
        typer.echo(f"schemas in {out} are up to date")
        return
    changed = write_schemas(out)
    for path in changed:
        typer.echo(f"wrote {path}")
    if not changed:
        typer.echo(f"schemas in {out} are up to date")


def diff(
    a: Annotated[Path, typer.Argument(help="First skill (directory or skill.yaml).")],
    b: Annotated[Path, typer.Argument(help="Second skill (directory or skill.yaml).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the changes as JSON.")] = False,
) -> None:
    """Semantic diff of two skills: exit 0 when equal, 1 when different."""
    from strep.skill.diff import diff_skills
    from strep.skill.issues import SkillValidationError
    from strep.skill.loader import load_skill

    try:
        changes = diff_skills(
            load_skill(a, check_files=False).skill, load_skill(b, check_files=False).skill
        )
    except SkillValidationError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(code=2) from None
    if as_json:
        typer.echo(json.dumps([c.as_dict() for c in changes], indent=2))
    elif not changes:
        typer.echo("skills are semantically equal")
    else:
        for change in changes:
            typer.echo(str(change))
    if changes:
        raise typer.Exit(code=1)
