"""The skill DSL: typed models, YAML loading with positions, rules, schema, diff, migrations.

Public API (re-exported here): :func:`load_skill`, :func:`save_skill`, :class:`LoadedSkill`,
:func:`load_binding`, :func:`save_binding`, :func:`validate_reply`, :func:`sha256_file`,
:func:`skill_dir_files`, :func:`check_skill`, :class:`SkillValidationError`,
:class:`Issue`. The models live in :mod:`strep.skill.models`.
"""

from __future__ import annotations

from strep.skill.issues import Issue, SkillValidationError
from strep.skill.loader import (
    LoadedSkill,
    check_skill,
    load_binding,
    load_binding_bytes,
    load_skill,
    load_skill_bytes,
    save_binding,
    save_skill,
    sha256_bytes,
    sha256_file,
    skill_dir_files,
    validate_reply,
)

__all__ = [
    "Issue",
    "LoadedSkill",
    "SkillValidationError",
    "check_skill",
    "load_binding",
    "load_binding_bytes",
    "load_skill",
    "load_skill_bytes",
    "save_binding",
    "save_skill",
    "sha256_bytes",
    "sha256_file",
    "skill_dir_files",
    "validate_reply",
]
