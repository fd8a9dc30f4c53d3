"""Validated VLM replies: schema, scene and skill checks, and the bounded retry loop.

A reply is parsed as JSON, validated into its pydantic model (SPEC section 6), then
checked against what the schema cannot know: pixels inside the image, boxes not
inverted, phase windows inside the video, target cues that match the geometry type,
phase rules of the skill (SPEC section 5), and, for a deployment reply, compatibility
with the skill (same geometry, same phase names in order, orientation only for
``retain_video`` phases). A live reply that fails goes back to the VLM with its errors
for a bounded number of retries; a recorded one fails at once with every error.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ValidationError

from strep.skill.models import (
    DeployReply,
    GraspReply,
    Grounding,
    OrientationPolicy,
    Phase,
    Skill,
    SourceReply,
)
from strep.vlm.clients import Message, VLMClient
from strep.vlm.errors import ReplyInvalid
from strep.vlm.prompts import REPLY_MODELS
from strep.vocab import (
    DIRECTIONAL_GEOMETRIES,
    AxisReference,
    Geometry,
    MotionSource,
    OrientationMode,
)

#: Default number of re-asks after an invalid live reply.
DEFAULT_RETRIES = 2


@dataclass(frozen=True)
class ReplyContext:
    """What a reply is checked against. ``image_size`` = (width, height) in pixels;
    ``frame_count`` = frames of the source video (source replies); ``skill`` = the skill a
    deployment reply must be compatible with."""

    image_size: tuple[int, int]
    frame_count: int | None = None
    skill: Skill | None = None


# --------------------------------------------------------------------------- parsing

_FENCE = re.compile(r"^\s*```(?:json|JSON)?\s*\n(.*?)\n?```\s*$", re.DOTALL)


def parse_json(text: str) -> tuple[Any, list[str]]:
    """The JSON object in ``text`` (code fences tolerated), or the parse error."""
    stripped = text.strip()
    if (m := _FENCE.match(stripped)) is not None:
        stripped = m.group(1).strip()
    try:
        data = json.loads(stripped)
    except ValueError as exc:
        start, end = stripped.find("{"), stripped.rfind("}")
        data = None
        if 0 <= start < end:
            try:
                data = json.loads(stripped[start : end + 1])
            except ValueError:
                data = None
        if data is None:
            return None, [f"<reply>: not valid JSON: {exc}"]
    if not isinstance(data, dict):
        return None, [f"<reply>: expected a JSON object, got {type(data).__name__}"]
    return data, []


def _loc(loc: Sequence[int | str]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "<root>"


def schema_errors(exc: ValidationError) -> list[str]:
    """Readable pydantic errors: ``field.path: message (got value)``."""
    out = []
    for err in exc.errors(include_url=False):
        text = f"{_loc(err['loc'])}: {err['msg']}"
        if err.get("type") not in ("missing",) and "input" in err:
            got = json.dumps(err["input"], default=str)
            if len(got) <= 80:
                text += f" (got {got})"
        out.append(text)
    return out


def validate_schema(kind: str, data: Any) -> tuple[BaseModel | None, list[str]]:
    """Validate ``data`` into the reply model of ``kind``; (model, []) or (None, errors)."""
    try:
        return REPLY_MODELS[kind].model_validate(data), []
    except ValidationError as exc:
        return None, schema_errors(exc)


# --------------------------------------------------------------------------- checks


def _pixel(where: str, uv: Sequence[int], size: tuple[int, int], errors: list[str]) -> None:
    w, h = size
    u, v = uv
    if not (0 <= u < w and 0 <= v < h):
        errors.append(
            f"{where}: pixel [{u}, {v}] is outside the {w}x{h} image "
            f"(u in 0..{w - 1}, v in 0..{h - 1})"
        )


def _box(where: str, box: Sequence[int], size: tuple[int, int], errors: list[str]) -> bool:
    u0, v0, u1, v1 = box
    ok = True
    if u1 < u0 or v1 < v0:
        errors.append(
            f"{where}: box [{u0}, {v0}, {u1}, {v1}] is inverted (need u0 <= u1 and v0 <= v1)"
        )
        ok = False
    before = len(errors)
    _pixel(f"{where} corner [u0, v0]", (u0, v0), size, errors)
    _pixel(f"{where} corner [u1, v1]", (u1, v1), size, errors)
    return ok and len(errors) == before


def _in_box(uv: Sequence[int], box: Sequence[int]) -> bool:
    return box[0] <= uv[0] <= box[2] and box[1] <= uv[1] <= box[3]


def _collinear(pixels: Sequence[Sequence[int]]) -> bool:
    p0 = pixels[0]
    for i in range(1, len(pixels)):
        for j in range(i + 1, len(pixels)):
            a = (pixels[i][0] - p0[0], pixels[i][1] - p0[1])
            b = (pixels[j][0] - p0[0], pixels[j][1] - p0[1])
            if a[0] * b[1] - a[1] * b[0] != 0:
                return False
    return True


def check_grounding(
    grounding: Grounding, geometry: Geometry, size: tuple[int, int], *, prefix: str = "grounding"
) -> list[str]:
    """Pixels inside the image, boxes not inverted, target cues of the geometry type."""
    errors: list[str] = []
    m = grounding.manipulated
    _pixel(f"{prefix}.manipulated.point", m.point, size, errors)
    if _box(f"{prefix}.manipulated.box", m.box, size, errors) and not _in_box(m.point, m.box):
        errors.append(
            f"{prefix}.manipulated.point: [{m.point[0]}, {m.point[1]}] lies outside "
            f"manipulated.box {list(m.box)}"
        )
    t = grounding.target
    _box(f"{prefix}.target.box", t.box, size, errors)
    where = f"{prefix}.target"
    present = {name for name in ("point", "surface", "axis") if getattr(t, name) is not None}
    needed = {
        Geometry.point: {"point"},
        Geometry.point_normal: {"surface"},
        Geometry.plane: {"surface"},
        Geometry.axis: {"axis"},
        Geometry.full_6D_pose: set(),
    }[geometry]
    for name in sorted(needed - present):
        errors.append(f"{where}.{name}: missing; geometry {geometry.value} needs it")
    for name in sorted(present - needed):
        errors.append(
            f"{where}.{name}: not a cue of geometry {geometry.value} "
            f"(it takes {', '.join(sorted(needed)) or 'the box alone'})"
        )
    if t.point is not None:
        _pixel(f"{where}.point", t.point, size, errors)
    if t.surface is not None:
        for i, uv in enumerate(t.surface):
            _pixel(f"{where}.surface[{i}]", uv, size, errors)
        distinct = {tuple(uv) for uv in t.surface}
        if len(distinct) < 3:
            errors.append(f"{where}.surface: needs at least 3 distinct pixels, got {len(distinct)}")
        elif _collinear([list(p) for p in distinct]):
            errors.append(
                f"{where}.surface: the pixels lie on one line; spread them over the surface"
            )
    if t.axis is not None:
        for i, uv in enumerate(t.axis.along):
            _pixel(f"{where}.axis.along[{i}]", uv, size, errors)
        _pixel(f"{where}.axis.origin", t.axis.origin, size, errors)
        if tuple(t.axis.along[0]) == tuple(t.axis.along[-1]):
            errors.append(
                f"{where}.axis.along: first and last pixel coincide, so they give no direction"
            )
    return errors


def check_orientation(
    where: str, policy: OrientationPolicy, geometry: Geometry, errors: list[str]
) -> None:
    """The orientation-policy rules of SPEC section 5."""
    if policy.mode is OrientationMode.axis_constrained:
        if policy.axis is None:
            errors.append(f"{where}.axis: missing; mode axis_constrained needs it")
    elif policy.axis is not None:
        errors.append(f"{where}.axis: only for mode axis_constrained (mode is {policy.mode.value})")
    if policy.residual is not None and policy.mode is not OrientationMode.axis_constrained:
        errors.append(
            f"{where}.residual: only for mode axis_constrained (mode is {policy.mode.value})"
        )
    axis = policy.axis
    if axis is None:
        return
    if all(abs(x) < 1e-9 for x in axis.object_axis):
        errors.append(f"{where}.axis.object_axis: zero vector")
    if axis.reference is AxisReference.world:
        if axis.direction is None:
            errors.append(f"{where}.axis.direction: missing; reference world needs it")
        elif all(abs(x) < 1e-9 for x in axis.direction):
            errors.append(f"{where}.axis.direction: zero vector")
    elif axis.direction is not None:
        errors.append(
            f"{where}.axis.direction: only for reference world (reference is "
            f"{axis.reference.value})"
        )
    if axis.reference is AxisReference.target and geometry not in DIRECTIONAL_GEOMETRIES:
        errors.append(
            f"{where}.axis.reference: target needs a geometry with a direction, not "
            f"{geometry.value}"
        )


def check_phases(phases: Sequence[Phase], geometry: Geometry, frame_count: int | None) -> list[str]:
    """Phase rules of SPEC section 5 on the source reply, windows inside the video."""
    errors: list[str] = []
    names = [p.name for p in phases]
    for name in sorted({n for n in names if names.count(n) > 1}):
        errors.append(f"phases: name {name!r} is used more than once")
    prev_end: int | None = None
    for k, phase in enumerate(phases):
        where = f"phases[{k}] ({phase.name})"
        first, last = phase.frames
        if last < first:
            errors.append(f"{where}.frames: window [{first}, {last}] is inverted")
        if first < 0:
            errors.append(f"{where}.frames: first frame {first} is negative")
        if frame_count is not None and last > frame_count - 1:
            errors.append(
                f"{where}.frames: last frame {last} is beyond the video's last frame "
                f"{frame_count - 1} ({frame_count} frames)"
            )
        if prev_end is not None and first != prev_end + 1:
            kind = "overlaps" if first <= prev_end else "leaves a gap after"
            errors.append(
                f"{where}.frames: starts at {first}, so it {kind} the previous phase ending at "
                f"{prev_end} (phases are contiguous: start at {prev_end + 1})"
            )
        prev_end = last
        retain = phase.motion is MotionSource.retain_video
        if retain and phase.reference is None:
            errors.append(f"{where}.reference: missing; retain_video phases need one")
        if retain and phase.orientation is None:
            errors.append(
                f"{where}.orientation: missing; retain_video phases need a policy "
                "(mode: free, axis_constrained or full_tracking)"
            )
        if not retain and phase.reference is not None:
            errors.append(f"{where}.reference: only for retain_video phases")
        if phase.orientation is not None:
            if not retain:
                errors.append(f"{where}.orientation: only for retain_video phases")
            check_orientation(f"{where}.orientation", phase.orientation, geometry, errors)
        if not retain:
            nxt = phases[k + 1] if k + 1 < len(phases) else None
            if nxt is None or nxt.motion is not MotionSource.retain_video:
                errors.append(f"{where}: a transition must be followed by a retain_video phase")
    if not any(p.motion is MotionSource.retain_video for p in phases):
        errors.append("phases: at least one phase must be retain_video")
    return errors


def check_source(reply: SourceReply, ctx: ReplyContext) -> list[str]:
    errors = check_phases(reply.phases, reply.geometry, ctx.frame_count)
    return errors + check_grounding(reply.grounding, reply.geometry, ctx.image_size)


def check_deploy(reply: DeployReply, ctx: ReplyContext) -> list[str]:
    """Compatibility with the skill (paper Sec. III.B) plus the grounding checks."""
    skill = ctx.skill
    if skill is None:
        raise ValueError("check_deploy needs the skill in the context")
    errors: list[str] = []
    if reply.geometry is not skill.geometry:
        errors.append(
            f"geometry: must stay the skill's {skill.geometry.value}, got {reply.geometry.value}"
        )
    want = [p.name for p in skill.phases]
    got = [p.name for p in reply.phases]
    if got != want:
        errors.append(f"phases: must list the skill's phases {want} in order by name, got {got}")
    by_name = {p.name: p for p in skill.phases}
    for k, phase in enumerate(reply.phases):
        src = by_name.get(phase.name)
        if phase.orientation is None or src is None:
            continue
        where = f"phases[{k}] ({phase.name}).orientation"
        if src.motion is not MotionSource.retain_video:
            errors.append(f"{where}: only for retain_video phases ({phase.name} is a transition)")
        check_orientation(where, phase.orientation, skill.geometry, errors)
    return errors + check_grounding(reply.grounding, skill.geometry, ctx.image_size)


def check_grasps(reply: GraspReply, ctx: ReplyContext) -> list[str]:
    errors: list[str] = []
    for i, p in enumerate(reply.proposals):
        _pixel(f"proposals[{i}].anchor", p.anchor, ctx.image_size, errors)
        pixels = getattr(p.opening, "pixels", None)
        if pixels is not None:
            for j, uv in enumerate(pixels):
                _pixel(f"proposals[{i}].opening.pixels[{j}]", uv, ctx.image_size, errors)
    return errors


CHECKS = {"source": check_source, "deploy": check_deploy, "grasps": check_grasps}


def validate(kind: str, data: Any, ctx: ReplyContext) -> tuple[BaseModel | None, list[str]]:
    """Schema then semantic checks of one parsed reply: (model, errors)."""
    model, errors = validate_schema(kind, data)
    if model is None:
        return None, errors
    errors = CHECKS[kind](model, ctx)  # type: ignore[operator]
    return (model if not errors else None), errors


def validate_text(
    kind: str, text: str, ctx: ReplyContext
) -> tuple[BaseModel | None, Any, list[str]]:
    """Parse and validate one raw reply: (model or None, parsed JSON or None, errors)."""
    data, errors = parse_json(text)
    if data is None:
        return None, None, errors
    model, errors = validate(kind, data, ctx)
    return model, data, errors


# --------------------------------------------------------------------------- loop


@dataclass(frozen=True)
class ValidatedReply:
    """A reply that passed every check: its model, JSON data, origin and attempts used."""

    kind: str
    model: BaseModel
    data: dict[str, Any]
    origin: str
    attempts: int
    transcript: list[Message] = field(default_factory=list)


def retry_message(errors: Sequence[str]) -> Message:
    """The user message that sends a failed reply's errors back to the VLM."""
    lines = "\n".join(f"- {e}" for e in errors)
    return Message(
        "user",
        "Your reply is not valid:\n"
        f"{lines}\n"
        "Reply again with the complete corrected JSON object only, following the same schema "
        "and rules.",
    )


def obtain_reply(
    client: VLMClient,
    kind: str,
    messages: Sequence[Message],
    ctx: ReplyContext,
    *,
    max_retries: int = DEFAULT_RETRIES,
) -> ValidatedReply:
    """Ask ``client`` until a reply validates; raise :class:`ReplyInvalid` when none does.

    A live client gets the invalid reply and its errors back up to ``max_retries`` times;
    a recorded reply cannot improve, so it fails at once with every error.
    """
    conversation = list(messages)
    attempts = 1 + (max_retries if client.live else 0)
    errors: list[str] = []
    origin = ""
    for attempt in range(1, attempts + 1):
        reply = client.complete(kind, conversation)
        origin = reply.origin
        model, data, errors = validate_text(kind, reply.text, ctx)
        if model is not None:
            return ValidatedReply(kind, model, data, origin, attempt, conversation)
        conversation += [Message("assistant", reply.text), retry_message(errors)]
    listing = "\n".join(f"  - {e}" for e in errors)
    if client.live:
        head = f"{origin}: the {kind} reply is still invalid after {attempts} attempts"
    else:
        head = f"{origin}: invalid {kind} reply"
    raise ReplyInvalid(f"{head}:\n{listing}", errors)
