"""Rendering of the three task-independent VLM prompt templates (paper Sec. IV.A).

``prompts/source.j2`` asks for the source representation phi^s and grounding G^s,
``prompts/deploy.j2`` for the adapted orientation policies c_k^d and grounding G^d,
``prompts/grasps.j2`` for three grasp proposals. Everything a template says about the
vocabulary or the reply format is rendered from one source of truth: the enums of
:mod:`strep.vocab` (with the meanings in :data:`MEANINGS`), the geometry registry
:mod:`strep.skill.geometries` (each geometry's meaning and cue request) and the JSON
Schema of the reply models in :mod:`strep.skill.models`. Each template's sha256 is recorded in the
provenance of the skill or binding it helped build.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from enum import StrEnum
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel

from strep.errors import StrepInputError
from strep.skill import geometries
from strep.skill.models import DeployReply, GraspReply, Skill, SourceReply
from strep.vocab import (
    AxisReference,
    MotionSource,
    OpeningCue,
    OrientationMode,
    Pointing,
    Reference,
    Relation,
    ResidualPolicy,
)

ReplyKind = Literal["source", "deploy", "grasps"]
KINDS: tuple[ReplyKind, ...] = ("source", "deploy", "grasps")

#: The reply model of each prompt.
REPLY_MODELS: dict[str, type[BaseModel]] = {
    "source": SourceReply,
    "deploy": DeployReply,
    "grasps": GraspReply,
}

#: Maximum opening of the Panda's parallel jaws [m] (SPEC section 2).
MAX_OPENING_M = 0.08

#: What each vocabulary word means, as the prompts explain it (paper Sec. III.B-C), per enum
#: (keyed by enum class: equal words of different enums, e.g. ``free``, mean different things).
MEANINGS: dict[type[StrEnum], dict[str, str]] = {
    MotionSource: {
        "retain_video": "the object motion recovered from the video in this phase is kept and "
        "transferred to the new scene",
        "transition": "the video motion is replaced by a connecting motion to the entry pose "
        "of the next phase",
    },
    Reference: {
        "phase_initial": "the phase's motion is expressed relative to the object pose at "
        "phase entry",
        "target": "the phase's motion is expressed relative to the target geometry",
    },
    OrientationMode: {
        "free": "no task-specific orientation requirement",
        "axis_constrained": "one controlled object axis keeps a relation to a reference direction",
        "full_tracking": "the complete video-derived orientation is tracked at every frame",
    },
    AxisReference: {
        "target": "the direction of the target geometry (its normal or axis)",
        "phase_entry": "the controlled object axis as it points at phase entry",
        "world": "a fixed world direction, given in `direction`",
    },
    Relation: {
        "aligned": "the object axis points along the reference direction",
        "anti_aligned": "the object axis points opposite to the reference direction",
        "perpendicular": "the object axis is perpendicular to the reference direction",
    },
    ResidualPolicy: {
        "free": "the rotation about the constrained axis is left to the robot",
        "fixed_from_video": "the rotation about the constrained axis softly follows the video",
    },
    Pointing: {
        "down": "the gripper approaches straight down in the world",
        "inward": "the gripper approaches into the surface at the anchor, along its inward normal",
    },
    OpeningCue: {
        "normal": "the fingers open along the local surface normal at the anchor",
        "pixels": "the fingers open along the line through two given pixels, "
        "`pixels: [[u, v], [u, v]]`",
    },
}


def target_cues() -> dict[str, str]:
    """How the prompts ask for the target cues of each registered geometry (SPEC 6)."""
    return {g.name: g.cue_prompt for g in geometries.registered()}


def prompts_dir() -> Path:
    """The template folder: ``$STREP_PROMPTS_DIR`` or ``prompts/`` of the source tree."""
    env = os.environ.get("STREP_PROMPTS_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "prompts"


def template_path(kind: ReplyKind) -> Path:
    if kind not in KINDS:
        raise StrepInputError(f"unknown prompt kind {kind!r}; expected one of {', '.join(KINDS)}")
    path = prompts_dir() / f"{kind}.j2"
    if not path.is_file():
        raise StrepInputError(f"{path}: prompt template missing")
    return path


def template_sha256(kind: ReplyKind) -> str:
    """sha256 hex of the template file's bytes (what provenance.prompts records)."""
    return hashlib.sha256(template_path(kind).read_bytes()).hexdigest()


def reply_schema(kind: ReplyKind) -> dict[str, Any]:
    """The JSON Schema of a reply, generated from its pydantic model."""
    return REPLY_MODELS[kind].model_json_schema()


def _words(enum: type[StrEnum]) -> list[tuple[str, str]]:
    meanings = MEANINGS[enum]
    return [(member.value, meanings[member.value]) for member in enum]


def vocabulary() -> dict[str, Any]:
    """The vocabulary context of every template, built from the enums of strep.vocab."""
    return {
        "geometry": [(g.name, g.meaning) for g in geometries.registered()],
        "motion": _words(MotionSource),
        "reference": _words(Reference),
        "orientation_mode": _words(OrientationMode),
        "axis_reference": _words(AxisReference),
        "relation": _words(Relation),
        "residual": _words(ResidualPolicy),
        "pointing": _words(Pointing),
        "opening": _words(OpeningCue),
        "cues": list(target_cues().items()),
    }


@dataclass(frozen=True)
class RenderedPrompt:
    """A rendered prompt: its text and the sha256 of the template it came from."""

    kind: ReplyKind
    text: str
    template: str
    sha256: str


@lru_cache(maxsize=1)
def _environment(folder: str) -> Any:
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(folder),
        undefined=jinja2.StrictUndefined,
        autoescape=False,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
    )


def warm() -> None:
    """Import jinja and compile every template once (for ``strep serve``'s preload: about
    0.05 s a forked worker no longer pays). The environment still reloads a template
    whose file changed; the reply schemas are built on every render, as geometries
    registered at run time change them."""
    import jinja2

    for kind in KINDS:
        try:
            path = template_path(kind)
            _environment(str(path.parent)).get_template(path.name)
        except (StrepInputError, jinja2.TemplateError):
            continue  # render names the problem when the template is used


def render(kind: ReplyKind, context: dict[str, Any]) -> RenderedPrompt:
    """Render template ``kind`` with ``context`` plus the vocabulary and reply schema."""
    import jinja2

    path = template_path(kind)
    env = _environment(str(path.parent))
    full = {
        "vocab": vocabulary(),
        "schema": json.dumps(reply_schema(kind), indent=1, sort_keys=True),
        **context,
    }
    try:
        text = env.get_template(path.name).render(**full)
    except jinja2.TemplateError as exc:
        raise StrepInputError(f"{path}: cannot render prompt: {exc}") from None
    return RenderedPrompt(kind=kind, text=text, template=path.name, sha256=template_sha256(kind))


def render_source(
    *,
    instruction: str,
    image_size: tuple[int, int],
    frame_count: int,
    keyframes: list[int],
    fps: float | None = None,
    sheet: bool = False,
) -> RenderedPrompt:
    """The source prompt. ``image_size`` is (width, height) of rgb.png in pixels;
    ``keyframes`` the frame indices of the attached keyframes, as one contact sheet
    (``sheet``) or one image each."""
    width, height = image_size
    return render(
        "source",
        {
            "instruction": instruction.strip(),
            "image": {"width": width, "height": height},
            "video": {
                "frame_count": int(frame_count),
                "fps": None if fps is None else round(float(fps), 3),
                "keyframes": [int(i) for i in keyframes],
                "sheet": bool(sheet),
            },
        },
    )


def skill_summary(skill: Skill) -> dict[str, Any]:
    """The part of a skill the deployment prompt shows the VLM: phi^s without numbers."""
    lines = []
    for phase in skill.phases:
        data = phase.model_dump(mode="json", exclude_none=True)
        ordered = {
            key: data[key]
            for key in ("name", "frames", "motion", "reference", "orientation")
            if key in data
        }
        lines.append("  - " + json.dumps(ordered))
    return {
        "instruction": skill.instruction,
        "objects": {"manipulated": skill.objects.manipulated, "target": skill.objects.target},
        "geometry": skill.geometry,
        "phases": "\n".join(lines),
        "retain_video": [p.name for p in skill.phases if p.motion is MotionSource.retain_video],
    }


def render_deploy(*, instruction: str, image_size: tuple[int, int], skill: Skill) -> RenderedPrompt:
    """The deployment prompt for ``skill`` in a scene of ``image_size`` (width, height)."""
    width, height = image_size
    return render(
        "deploy",
        {
            "instruction": instruction.strip(),
            "image": {"width": width, "height": height},
            "skill": skill_summary(skill),
            "target_cue": geometries.get(skill.geometry).cue_prompt,
        },
    )


def render_grasps(
    *,
    instruction: str,
    image_size: tuple[int, int],
    manipulated_label: str,
    manipulated_box: list[int],
) -> RenderedPrompt:
    """The grasp prompt for the object grounded by the deployment reply."""
    width, height = image_size
    return render(
        "grasps",
        {
            "instruction": instruction.strip(),
            "image": {"width": width, "height": height},
            "manipulated": {"label": manipulated_label, "box": list(manipulated_box)},
            "gripper": {"max_opening_m": MAX_OPENING_M},
        },
    )
