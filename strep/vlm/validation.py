"""Validated VLM replies: schema, scene and skill checks, and the bounded retry loop.

A reply is parsed as JSON and validated by :func:`strep.skill.validate_reply` (its
pydantic model plus the SPEC rules: phases ordered and contiguous, policies, boxes not
inverted, target cues that match the geometry type), then checked against what the
schema cannot know: pixels inside the image, phase windows inside the video's frames,
a manipulated point inside its box, a target point inside (or within a few pixels of)
the target's box, and so the surface pixels of a ``point_normal`` target (a ``plane``'s
may lie beyond it: a wiped mark's box is smaller than its board), surface pixels that
span an area, and, for a
deployment reply, compatibility with the skill (same geometry, same phase names in
order, orientation only for ``retain_video`` phases). A live reply that fails goes back
to the VLM with its errors for a bounded number of retries; a recorded one fails at once
with every error.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel

from strep.skill.models import Skill
from strep.vlm.clients import Message, VLMClient
from strep.vlm.errors import ReplyInvalid
from strep.vocab import MotionSource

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

#: A reply longer than this is refused (a real one is a few kilobytes).
MAX_REPLY_CHARS = 2_000_000
#: Roughly where Python's JSON parser gives up (the interpreter's recursion limit).
MAX_JSON_DEPTH_HINT = 1000

_FENCE = re.compile(r"^\s*```(?:json|JSON)?\s*\n(.*?)\n?```\s*$", re.DOTALL)


def _loads(text: str) -> Any:
    """``json.loads`` with nesting past the interpreter's recursion limit as a ValueError."""
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError(f"nested deeper than {MAX_JSON_DEPTH_HINT} levels") from None


def parse_json(text: str) -> tuple[Any, str, list[str]]:
    """The JSON object in ``text`` (code fences or chatter around it tolerated), the JSON
    text it was parsed from, and the parse error if there is none. Oversize or too deeply
    nested text is an error like any other invalid JSON (never an exception)."""
    if len(text) > MAX_REPLY_CHARS:
        return (
            None,
            text[:200],
            [f"<reply>: {len(text)} characters; replies above {MAX_REPLY_CHARS} are refused"],
        )
    stripped = text.strip()
    if (m := _FENCE.match(stripped)) is not None:
        stripped = m.group(1).strip()
    try:
        data = _loads(stripped)
    except ValueError as exc:
        start, end = stripped.find("{"), stripped.rfind("}")
        data = None
        if 0 <= start < end:
            try:
                data = _loads(stripped[start : end + 1])
                stripped = stripped[start : end + 1]
            except ValueError:
                data = None
        if data is None:
            return None, stripped, [f"<reply>: not valid JSON: {exc}"]
    if not isinstance(data, dict):
        return None, stripped, [f"<reply>: expected a JSON object, got {type(data).__name__}"]
    return data, stripped, []


def validate_schema(kind: str, data: Any, *, origin: str) -> tuple[BaseModel | None, list[str]]:
    """Schema and the SPEC rules (phases, policies, cues by geometry, boxes) through
    :func:`strep.skill.validate_reply`; ``data`` is JSON text (errors then carry lines) or a
    parsed dict. Returns (model, []) or (None, ["path: message (line L)", ...])."""
    from strep.skill import SkillValidationError, validate_reply

    try:
        return validate_reply(kind, data, origin=origin), []  # type: ignore[call-overload]
    except SkillValidationError as exc:
        return None, [
            f"{i.path}: {i.message}" + (f" (line {i.line})" if i.line is not None else "")
            for i in exc.issues
        ]


# --------------------------------------------------------------------------- checks
# The checks below need the scene or the skill, which the schema cannot know. They read the
# parsed JSON defensively, so they run even when the schema failed: a reply's problems are
# all reported at once.


def _m(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _l(value: Any) -> list[Any]:
    return value if isinstance(value, list) else []


def _ints(value: Any, n: int) -> list[int] | None:
    if (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(x, int) and not isinstance(x, bool) for x in value)
    ):
        return value
    return None


def _pixel(where: str, value: Any, size: tuple[int, int], errors: list[str]) -> list[int] | None:
    uv = _ints(value, 2)
    if uv is None:
        return None
    w, h = size
    u, v = uv
    if not (0 <= u < w and 0 <= v < h):
        errors.append(
            f"{where}: pixel [{u}, {v}] is outside the {w}x{h} image "
            f"(u in 0..{w - 1}, v in 0..{h - 1})"
        )
        return None
    return uv


def _box(where: str, value: Any, size: tuple[int, int], errors: list[str]) -> list[int] | None:
    box = _ints(value, 4)
    if box is None:
        return None
    u0, v0, u1, v1 = box
    a = _pixel(f"{where} corner [u0, v0]", [u0, v0], size, errors)
    b = _pixel(f"{where} corner [u1, v1]", [u1, v1], size, errors)
    if a is None or b is None or u1 < u0 or v1 < v0:  # inverted boxes: the schema rules say so
        return None
    return box


def _in_box(uv: Sequence[int], box: Sequence[int], margin: bool = False) -> bool:
    """Whether pixel ``uv`` lies in ``box`` [u0, v0, u1, v1]; with ``margin``, in the box
    grown by :data:`BOX_MARGIN` of its size (at least :data:`BOX_MARGIN_PX`) per side."""
    du = dv = 0.0
    if margin:
        du = max(BOX_MARGIN_PX, BOX_MARGIN * (box[2] - box[0]))
        dv = max(BOX_MARGIN_PX, BOX_MARGIN * (box[3] - box[1]))
    return box[0] - du <= uv[0] <= box[2] + du and box[1] - dv <= uv[1] <= box[3] + dv


#: How far outside its own box a target cue pixel may lie: a fraction of the box's size...
BOX_MARGIN = 0.05
#: ... and at least this many pixels (pointing noise at the box's edge is not a miss).
BOX_MARGIN_PX = 3


def _collinear(pixels: Sequence[Sequence[int]]) -> bool:
    p0 = pixels[0]
    for i in range(1, len(pixels)):
        for j in range(i + 1, len(pixels)):
            a = (pixels[i][0] - p0[0], pixels[i][1] - p0[1])
            b = (pixels[j][0] - p0[0], pixels[j][1] - p0[1])
            if a[0] * b[1] - a[1] * b[0] != 0:
                return False
    return True


def _surface_in_box(geometry: Any) -> bool:
    """Whether the geometry's surface pixels lie on the target itself, inside its box (a
    plane's surface extends beyond the box of the mark on it)."""
    from strep.skill import geometries

    if not (isinstance(geometry, str) and geometries.is_registered(geometry)):
        return False
    return geometries.get(geometry).surface_in_box


def check_grounding(
    grounding: Any, size: tuple[int, int], *, prefix: str = "grounding", geometry: Any = None
) -> list[str]:
    """Pixels and box corners inside the image (``size`` = (width, height)), the manipulated
    point inside its box, the target point (and, for a ``geometry`` whose surface is the
    target's own, ``surface_in_box``: point_normal, the surface pixels) inside or near the
    target's box,
    surface pixels not degenerate, axis pixels giving a direction."""
    errors: list[str] = []
    g = _m(grounding)
    m = _m(g.get("manipulated"))
    point = _pixel(f"{prefix}.manipulated.point", m.get("point"), size, errors)
    box = _box(f"{prefix}.manipulated.box", m.get("box"), size, errors)
    if point is not None and box is not None and not _in_box(point, box):
        errors.append(
            f"{prefix}.manipulated.point: [{point[0]}, {point[1]}] lies outside "
            f"manipulated.box {box}"
        )
    t = _m(g.get("target"))
    where = f"{prefix}.target"
    tbox = _box(f"{where}.box", t.get("box"), size, errors)

    def in_target(name: str, uv: list[int] | None) -> None:
        # a cue pixel far outside the target's own box points at something else (a miss)
        if uv is not None and tbox is not None and not _in_box(uv, tbox, margin=True):
            errors.append(
                f"{where}.{name}: [{uv[0]}, {uv[1]}] lies outside target.box {tbox} "
                "(it points at something other than the target)"
            )

    if "point" in t:
        in_target("point", _pixel(f"{where}.point", t.get("point"), size, errors))
    if isinstance(t.get("surface"), list):
        pixels = [
            uv
            for i, raw in enumerate(t["surface"])
            if (uv := _pixel(f"{where}.surface[{i}]", raw, size, errors)) is not None
        ]
        if _surface_in_box(geometry):
            for i, raw in enumerate(t["surface"]):
                if (uv := _ints(raw, 2)) is not None and uv in pixels:
                    in_target(f"surface[{i}]", uv)
        distinct = sorted({tuple(uv) for uv in pixels})
        if len(pixels) == len(t["surface"]) >= 3:
            if len(distinct) < 3:
                errors.append(
                    f"{where}.surface: needs at least 3 distinct pixels, got {len(distinct)}"
                )
            elif _collinear([list(p) for p in distinct]):
                errors.append(
                    f"{where}.surface: the pixels lie on one line; spread them over the surface"
                )
    axis = _m(t.get("axis"))
    if axis:
        along = [
            _pixel(f"{where}.axis.along[{i}]", raw, size, errors)
            for i, raw in enumerate(_l(axis.get("along")))
        ]
        _pixel(f"{where}.axis.origin", axis.get("origin"), size, errors)
        if len(along) >= 2 and along[0] is not None and along[0] == along[-1]:
            errors.append(
                f"{where}.axis.along: first and last pixel coincide, so they give no direction"
            )
    return errors


def check_source(data: Any, ctx: ReplyContext) -> list[str]:
    """Phase windows inside the video's ``frame_count`` frames, and the grounding checks."""
    errors: list[str] = []
    if ctx.frame_count is not None:
        last_frame = ctx.frame_count - 1
        for k, phase in enumerate(_l(_m(data).get("phases"))):
            window = _ints(_m(phase).get("frames"), 2)
            name = _m(phase).get("name", f"#{k}")
            if window is not None and window[1] > last_frame:
                errors.append(
                    f"phases[{k}].frames: phase {name!r} ends at frame {window[1]}, beyond the "
                    f"video's last frame {last_frame} ({ctx.frame_count} frames)"
                )
    d = _m(data)
    return errors + check_grounding(d.get("grounding"), ctx.image_size, geometry=d.get("geometry"))


def check_deploy(data: Any, ctx: ReplyContext) -> list[str]:
    """Compatibility with the skill (paper Sec. III.B): same geometry, same phase names in
    order, orientation only for retain_video phases; then the grounding checks."""
    skill = ctx.skill
    if skill is None:
        raise ValueError("check_deploy needs the skill in the context")
    d = _m(data)
    errors: list[str] = []
    geometry = d.get("geometry")
    if isinstance(geometry, str) and geometry != skill.geometry:
        errors.append(
            f"geometry: must stay the skill's {skill.geometry!r}, got {geometry!r} "
            "(the target geometry type is inherited at deployment)"
        )
    phases = _l(d.get("phases"))
    want = [p.name for p in skill.phases]
    got = [_m(p).get("name") for p in phases]
    if "phases" in d and got != want:
        errors.append(f"phases: must list the skill's phases {want} in order by name, got {got}")
    motion = {p.name: p.motion for p in skill.phases}
    for k, phase in enumerate(phases):
        p = _m(phase)
        name = p.get("name")
        transition = isinstance(name, str) and motion.get(name) is MotionSource.transition
        if p.get("orientation") is not None and transition:
            errors.append(
                f"phases[{k}].orientation: only retain_video phases take an orientation "
                f"({name!r} is a transition in the skill)"
            )
    return errors + check_grounding(d.get("grounding"), ctx.image_size, geometry=geometry)


def check_grasps(data: Any, ctx: ReplyContext) -> list[str]:
    """Anchor and opening pixels inside the image."""
    errors: list[str] = []
    for i, prop in enumerate(_l(_m(data).get("proposals"))):
        p = _m(prop)
        _pixel(f"proposals[{i}].anchor", p.get("anchor"), ctx.image_size, errors)
        for j, raw in enumerate(_l(_m(p.get("opening")).get("pixels"))):
            _pixel(f"proposals[{i}].opening.pixels[{j}]", raw, ctx.image_size, errors)
    return errors


CHECKS = {"source": check_source, "deploy": check_deploy, "grasps": check_grasps}


def validate(
    kind: str, data: Any, ctx: ReplyContext, *, origin: str = "<reply>", text: str | None = None
) -> tuple[BaseModel | None, list[str]]:
    """Schema, SPEC rules and the scene/skill checks of one parsed reply: (model, errors).

    ``text`` (the JSON text ``data`` was parsed from) lets schema errors name their line."""
    model, errors = validate_schema(kind, text if text is not None else data, origin=origin)
    errors += CHECKS[kind](data, ctx)
    return (model if not errors else None), errors


def validate_text(
    kind: str, text: str, ctx: ReplyContext, *, origin: str = "<reply>"
) -> tuple[BaseModel | None, Any, list[str]]:
    """Parse and validate one raw reply: (model or None, parsed JSON or None, errors)."""
    data, json_text, errors = parse_json(text)
    if data is None:
        return None, None, errors
    model, errors = validate(kind, data, ctx, origin=origin, text=json_text)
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
        model, data, errors = validate_text(kind, reply.text, ctx, origin=reply.origin)
        if model is not None:
            return ValidatedReply(kind, model, data, origin, attempt, conversation)
        conversation += [Message("assistant", reply.text), retry_message(errors)]
    listing = "\n".join(f"  - {e}" for e in errors)
    if client.live:
        head = f"{origin}: the {kind} reply is still invalid after {attempts} attempts"
    else:
        head = f"{origin}: invalid {kind} reply"
    raise ReplyInvalid(f"{head}:\n{listing}", errors)
