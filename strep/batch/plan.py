"""From a manifest to compile jobs: expand globs, pair skills with scenes, key every job.

Every (skill, scene) pair becomes one :class:`PairJob` whose output directory is
``OUT_DIR/<skill>__<scene>/`` (directory basenames) and whose ``key`` is a content
hash: sha256 over every file of the skill directory and of the scene directory
(relative path and bytes; hidden files and ``__pycache__`` left out), the settings
(canonical JSON), the instruction and the strep version. Equal keys mean equal inputs,
so a finished job with the same key need not run again; any edited byte gives a new key.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from strep.batch.manifest import BatchManifest, Pairing
from strep.errors import StrepInputError

#: Domain tag of the job key, bumped when the key's recipe changes.
KEY_RECIPE = "strep-batch-job/1"


@dataclass(frozen=True)
class PairJob:
    """One compile job: ``skill_dir`` x ``scene_dir`` -> ``out_dir`` (absolute paths)."""

    name: str
    skill_dir: Path
    scene_dir: Path
    out_dir: Path
    key: str
    settings: dict[str, Any] = field(default_factory=dict)
    instruction: str | None = None

    @property
    def skill_name(self) -> str:
        return self.skill_dir.name

    @property
    def scene_name(self) -> str:
        return self.scene_dir.name


def _skip(name: str) -> bool:
    return name.startswith(".") or name == "__pycache__"


def dir_files(root: Path) -> list[Path]:
    """The files under ``root`` that make up its content, sorted by relative POSIX path."""
    files = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if not _skip(d))
        for name in filenames:
            if not _skip(name):
                files.append(Path(dirpath, name))
    return sorted(files, key=lambda p: p.relative_to(root).as_posix())


def dir_digest(root: Path) -> str:
    """sha256 over the relative paths and bytes of every file of ``root`` (hex)."""
    h = hashlib.sha256()
    for path in dir_files(root):
        h.update(path.relative_to(root).as_posix().encode("utf-8") + b"\0")
        fh = hashlib.sha256()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                fh.update(chunk)
        h.update(fh.digest())
    return h.hexdigest()


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no spaces: equal values give equal strings."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def job_key(
    skill_digest: str,
    scene_digest: str,
    settings: dict[str, Any],
    instruction: str | None,
    *,
    version: str | None = None,
) -> str:
    """The content key of a compile job (hex sha256)."""
    if version is None:
        from strep import __version__ as version
    payload = canonical_json(
        {
            "recipe": KEY_RECIPE,
            "strep": version,
            "skill": skill_digest,
            "scene": scene_digest,
            "settings": settings,
            "instruction": instruction,
        }
    )
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def _is_glob(pattern: str) -> bool:
    return any(c in pattern for c in "*?[")


def expand(
    patterns: list[str], base: Path, *, kind: str, marker: str, field_name: str
) -> list[Path]:
    """Resolve paths and globs (relative to ``base``) to directories holding ``marker``.

    A plain path must be such a directory; a glob keeps the matching directories that
    hold ``marker`` (sorted) and must keep at least one. Duplicates are dropped, first
    occurrence first.
    """
    out: list[Path] = []
    for i, pattern in enumerate(patterns):
        full = Path(pattern).expanduser()
        full = full if full.is_absolute() else base / full
        where = f"{field_name}[{i}] {pattern!r}"
        if _is_glob(pattern):
            matches = [Path(m) for m in sorted(glob.glob(str(full)))]
            dirs = [m for m in matches if m.is_dir() and (m / marker).is_file()]
            if len(dirs) == 0:
                raise StrepInputError(
                    f"{where}: the glob matches no {kind} directory (one holding {marker}) "
                    f"under {base}"
                )
        else:
            if not full.is_dir():
                raise StrepInputError(f"{where}: no such {kind} directory: {full}")
            if not (full / marker).is_file():
                raise StrepInputError(f"{where}: {full} is not a {kind} directory (no {marker})")
            dirs = [full]
        for d in dirs:
            d = d.resolve()
            if d not in out:
                out.append(d)
    return out


def plan_jobs(manifest: BatchManifest, base: Path, out_root: Path) -> list[PairJob]:
    """The compile jobs of ``manifest`` (paths relative to ``base``), writing under ``out_root``.

    Raises ``StrepInputError`` for paths that do not resolve, zip lists of different
    lengths, settings that are not JSON, and two jobs that would share an output name.
    """
    base = base.resolve()
    out_root = out_root.resolve()
    try:
        settings = json.loads(canonical_json(manifest.settings))
    except (TypeError, ValueError) as exc:
        raise StrepInputError(
            f"settings: not plain data (numbers, strings, lists, maps): {exc}"
        ) from None
    if manifest.pairing is Pairing.explicit:
        triples = _explicit_triples(manifest, base)
    else:
        triples = _crossed_triples(manifest, base)
    return _keyed_jobs(triples, settings, out_root)


def _explicit_triples(manifest: BatchManifest, base: Path) -> list[tuple[Path, Path, str | None]]:
    """(skill, scene, instruction) of every listed pair (``pairing: explicit``); a pair's
    own instruction wins over the manifest's."""
    triples: list[tuple[Path, Path, str | None]] = []
    for i, pair in enumerate(manifest.pairs):
        (skill,) = expand(
            [pair.skill],
            base,
            kind="skill",
            marker="skill.yaml",
            field_name=f"pairs[{i}].skill",
        )
        (scene,) = expand(
            [pair.scene],
            base,
            kind="scene",
            marker="camera.yaml",
            field_name=f"pairs[{i}].scene",
        )
        instr = pair.instruction if pair.instruction is not None else manifest.instruction
        triples.append((skill, scene, instr))
    return triples


def _crossed_triples(manifest: BatchManifest, base: Path) -> list[tuple[Path, Path, str | None]]:
    """(skill, scene, instruction) of the skill and scene lists, zipped (``pairing: zip``,
    equal lengths) or every skill with every scene, with the manifest's instruction."""
    skills = expand(manifest.skills, base, kind="skill", marker="skill.yaml", field_name="skills")
    scenes = expand(manifest.scenes, base, kind="scene", marker="camera.yaml", field_name="scenes")
    if manifest.pairing is Pairing.zip:
        if len(skills) != len(scenes):
            raise StrepInputError(
                f"pairing: zip needs as many skills as scenes; the manifest gives "
                f"{len(skills)} skills and {len(scenes)} scenes"
            )
        pairs = list(zip(skills, scenes, strict=True))
    else:
        pairs = [(sk, sc) for sk in skills for sc in scenes]
    return [(sk, sc, manifest.instruction) for sk, sc in pairs]


def _keyed_jobs(
    triples: list[tuple[Path, Path, str | None]], settings: dict[str, Any], out_root: Path
) -> list[PairJob]:
    """One :class:`PairJob` per (skill, scene, instruction), keyed by content (each
    directory hashed once); a pair listed twice or two jobs sharing an output name are
    input errors."""
    digests: dict[Path, str] = {}

    def digest(d: Path) -> str:
        if d not in digests:
            digests[d] = dir_digest(d)
        return digests[d]

    jobs: list[PairJob] = []
    seen: dict[str, tuple[Path, Path]] = {}
    for skill, scene, instr in triples:
        name = f"{skill.name}__{scene.name}"
        if name in seen:
            a, b = seen[name]
            if (a, b) == (skill, scene):
                raise StrepInputError(f"the pair {skill} x {scene} is listed twice")
            raise StrepInputError(
                f"two jobs would write to {out_root / name}: {a} x {b} and {skill} x {scene}; "
                "rename a directory so that skill and scene names are unique"
            )
        seen[name] = (skill, scene)
        key = job_key(digest(skill), digest(scene), settings, instr)
        jobs.append(
            PairJob(
                name=name,
                skill_dir=skill,
                scene_dir=scene,
                out_dir=out_root / name,
                key=key,
                settings=settings,
                instruction=instr,
            )
        )
    return jobs
