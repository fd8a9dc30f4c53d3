"""The batch manifest: which skills to compile in which deployment scenes, with which settings.

A manifest is a YAML file validated into :class:`BatchManifest` (unknown keys are
errors; ``schemas/batch-manifest.schema.json`` is generated from this model by ``strep
schema``). Paths and globs are relative to the manifest's folder::

    # yaml-language-server: $schema=../schemas/batch-manifest.schema.json
    strep: 1
    skills: [skills/*]              # skill directories, or globs matching them
    scenes: [scenes/deploy_*]       # deployment scene directories, or globs
    pairing: product                # product | zip | explicit
    settings: {plan: {rate_hz: 100}} # CompileSettings, passed to the compiler unchanged
    instruction: null               # optional: overrides every scene's instruction.txt

With ``pairing: zip`` the i-th skill goes with the i-th scene (both lists expanded and
the same length); with ``pairing: explicit`` the pairs are listed one by one under
``pairs`` (each may carry its own ``instruction``) and ``skills``/``scenes`` stay empty.
:func:`load_manifest` reads the file and reports every error with its line and field.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator

from strep.errors import StrepInputError
from strep.skill.models import StrictModel

#: Current manifest format version (the integer ``strep:`` key).
MANIFEST_VERSION = 1


class Pairing(StrEnum):
    """How skills and scenes become compile jobs."""

    product = "product"  # every skill in every scene
    zip = "zip"  # the i-th skill in the i-th scene
    explicit = "explicit"  # the pairs listed under ``pairs``


class PairSpec(StrictModel):
    """One explicit (skill, scene) pair; paths relative to the manifest's folder."""

    skill: str = Field(min_length=1, description="a skill directory (holding skill.yaml)")
    scene: str = Field(min_length=1, description="a deployment scene directory")
    instruction: str | None = Field(
        default=None, min_length=1, description="overrides the manifest's and the scene's"
    )


class BatchManifest(StrictModel):
    """A ``strep batch`` manifest: skills x scenes, the pairing and the compile settings."""

    strep: Literal[1] = Field(default=1, description="manifest format version")
    skills: list[str] = Field(
        default_factory=list,
        description="skill directories or globs, relative to the manifest's folder",
    )
    scenes: list[str] = Field(
        default_factory=list,
        description="deployment scene directories or globs, relative to the manifest's folder",
    )
    pairing: Pairing = Pairing.product
    pairs: list[PairSpec] = Field(
        default_factory=list, description="the pairs, for pairing: explicit only"
    )
    settings: dict[str, Any] = Field(
        default_factory=dict,
        description="compile settings (rate_hz, ...), passed to the compiler unchanged",
    )
    instruction: str | None = Field(
        default=None,
        min_length=1,
        description="task instruction for every job (else each scene's instruction.txt)",
    )

    @model_validator(mode="after")
    def _pairing_fields(self) -> BatchManifest:
        if self.pairing is Pairing.explicit:
            if len(self.pairs) == 0:
                raise ValueError("pairing: explicit needs a non-empty 'pairs' list")
            if len(self.skills) > 0 or len(self.scenes) > 0:
                raise ValueError(
                    "pairing: explicit takes its paths from 'pairs'; leave 'skills' and "
                    "'scenes' out"
                )
        else:
            if len(self.pairs) > 0:
                raise ValueError(f"'pairs' is only for pairing: explicit (this is {self.pairing})")
            if len(self.skills) == 0 or len(self.scenes) == 0:
                raise ValueError(f"pairing: {self.pairing} needs non-empty 'skills' and 'scenes'")
        return self


def _line_of(data: Any, loc: tuple[Any, ...]) -> int | None:
    """1-based line of the deepest key or item of ``loc`` found in a ruamel tree."""
    from strep.skill.yamlio import position_of

    if len(loc) == 0:
        return None
    return position_of(data, loc, at_key=True)[0]


def load_manifest(path: str | Path) -> BatchManifest:
    """Read and validate a manifest; raise ``StrepInputError`` listing every problem.

    Parsed like a skill file (:mod:`strep.skill.yamlio`): size cap, UTF-8, no tags, no
    duplicate keys, alias bombs and deep nesting refused, each with its line.
    """
    from strep.skill.yamlio import ParseFailed, parse_yaml, to_plain

    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise StrepInputError(f"{path}: cannot read the batch manifest: {exc}") from None
    try:
        data = parse_yaml(raw, str(path))
        if not isinstance(data, dict):
            raise StrepInputError(f"{path}: a batch manifest is a mapping (skills, scenes, ...)")
        plain = to_plain(data, str(path))
    except ParseFailed as failed:
        raise StrepInputError(f"invalid batch manifest: {failed.issue}") from None
    try:
        return BatchManifest.model_validate(plain)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            loc = tuple(err["loc"])
            field = ".".join(str(p) for p in loc) or "<root>"
            line = _line_of(data, loc)
            where = f"{path}:{line}" if line is not None else str(path)
            msg = err["msg"].removeprefix("Value error, ")
            lines.append(f"{where}: {field}: {msg}")
        raise StrepInputError("invalid batch manifest:\n  " + "\n  ".join(lines)) from None
