"""The rules of SPEC section 5 (and their counterparts for bindings and VLM replies).

Pydantic checks the shape of a file; these functions check what relates fields to each
other: phase windows ordered, contiguous and non-overlapping; at least one retain_video
phase; every transition followed by a retain_video phase; ``reference`` and
``orientation`` present exactly for retain_video phases; ``axis`` exactly for
axis_constrained (``residual`` only there); an axis ``direction`` exactly for
``reference: world``; ``reference: target`` only with a geometry that has a direction;
target keys by geometry; grounding cues by geometry (each geometry's module in
``strep.skill.geometries`` declares its keys, cues and whether it has a direction).

They work on *plain data* (the dicts and lists the YAML or JSON parses to), reading it
defensively, so they run even when pydantic found shape errors and a file's problems are
all reported at once. Each returns ``(field path, message)`` pairs; the loader adds the
file, line and column.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

from strep.skill import geometries
from strep.skill.issues import FieldPath
from strep.skill.models import UNIT_EXACT_TOL, UNIT_NEAR_TOL, ZERO_NORM

RuleIssue = tuple[FieldPath, str]

# Target keys, grounding cues and directions by geometry type come from the registry
# (strep.skill.geometries): each geometry's module declares its own.


def _target_keys(geometry: str) -> tuple[str, ...]:
    """Keys of ``source.target`` (and a binding's ``target``) of the geometry (SPEC 5)."""
    return geometries.get(geometry).target_keys


def _target_cues(geometry: str) -> tuple[str, ...]:
    """Target cues of a VLM grounding of the geometry (SPEC 6); the box is always there."""
    return geometries.get(geometry).cues


#: Keys whose values are unit vectors or unit quaternions in every model.
_UNIT_KEYS = ("object_axis", "normal", "direction", "quaternion")


def _map(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else []


def _window(value: Any) -> tuple[int, int] | None:
    if (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    ):
        return value[0], value[1]
    return None


def _frames(first: int, last: int) -> str:
    return f"frame {first} belongs to" if first == last else f"frames {first}..{last} belong to"


def _geometry(value: Any) -> str | None:
    return value if isinstance(value, str) and geometries.is_registered(value) else None


def orientation_rules(policy: Any, geometry: str | None, path: FieldPath) -> list[RuleIssue]:
    """c_k: axis exactly for axis_constrained, residual only there, direction exactly for
    reference: world, reference: target only with a directional geometry."""
    out: list[RuleIssue] = []
    o = _map(policy)
    mode = o.get("mode")
    axis = o.get("axis")
    if mode == "axis_constrained":
        if axis is None:
            out.append(((*path, "axis"), "mode axis_constrained needs an axis"))
    elif isinstance(mode, str):
        if axis is not None:
            out.append(
                ((*path, "axis"), f"axis is only for mode axis_constrained (mode is {mode})")
            )
        if o.get("residual") is not None:
            out.append(
                (
                    (*path, "residual"),
                    f"residual is only for mode axis_constrained (mode is {mode})",
                )
            )
    a = _map(axis)
    ref = a.get("reference")
    if ref == "world" and a.get("direction") is None:
        out.append(((*path, "axis", "direction"), "reference: world needs a direction vector"))
    if isinstance(ref, str) and ref != "world" and a.get("direction") is not None:
        out.append(
            (
                (*path, "axis", "direction"),
                f"direction is only for reference: world (reference is {ref})",
            )
        )
    if ref == "target" and geometry is not None and not geometries.get(geometry).directional:
        with_direction = [g.name for g in geometries.registered() if g.directional]
        *head, last = with_direction or ["none"]
        use = f"{', '.join(head)} or {last}" if head else last
        out.append(
            (
                (*path, "axis", "reference"),
                f"reference: target needs a target geometry with a direction; geometry "
                f"'{geometry}' has none (use {use}, or reference: world / phase_entry)",
            )
        )
    return out


def _window_rules(
    window: tuple[int, int], previous: tuple[str, tuple[int, int]] | None, here: FieldPath
) -> list[RuleIssue]:
    """w_k: well formed, after the previous phase's window and contiguous with it."""
    first, last = window
    at = (*here, "frames")
    if last < first:
        return [(at, f"window [{first}, {last}] ends before it starts")]
    if previous is None:
        return []
    prev_name, (prev_first, prev_last) = previous
    if first < prev_first:
        return [
            (
                at,
                f"phases out of order: starts at frame {first}, before phase "
                f"'{prev_name}' (starts at {prev_first})",
            )
        ]
    if first <= prev_last:
        return [
            (
                at,
                f"overlaps phase '{prev_name}' [{prev_first}, {prev_last}]: "
                f"must start at frame {prev_last + 1}",
            )
        ]
    if first > prev_last + 1:
        return [
            (
                at,
                f"gap after phase '{prev_name}': {_frames(prev_last + 1, first - 1)} "
                f"no phase (phases must be contiguous; start at {prev_last + 1})",
            )
        ]
    return []


def _motion_key_rules(p: dict[str, Any], here: FieldPath) -> list[RuleIssue]:
    """``reference`` and ``orientation`` exactly for retain_video phases."""
    motion = p.get("motion")
    out: list[RuleIssue] = []
    if motion == "retain_video":
        if p.get("reference") is None:
            out.append(
                (
                    (*here, "reference"),
                    "a retain_video phase needs a reference (phase_initial or target)",
                )
            )
        if p.get("orientation") is None:
            out.append(
                (
                    (*here, "orientation"),
                    "a retain_video phase needs an orientation policy (mode: free, "
                    "axis_constrained or full_tracking)",
                )
            )
    elif motion == "transition":
        if p.get("reference") is not None:
            out.append(
                (
                    (*here, "reference"),
                    "only retain_video phases have a reference (unused for transition)",
                )
            )
        if p.get("orientation") is not None:
            out.append(
                ((*here, "orientation"), "only retain_video phases have an orientation policy")
            )
    return out


def _sequence_rules(items: list[Any], motions: list[Any], path: FieldPath) -> list[RuleIssue]:
    """At least one retain_video phase; every transition followed by a retain_video phase."""
    out: list[RuleIssue] = []
    if items and all(isinstance(m, str) for m in motions) and "retain_video" not in motions:
        out.append((path, "no retain_video phase: a skill needs at least one"))
    for k, motion in enumerate(motions):
        if motion != "transition":
            continue
        if k == len(motions) - 1:
            out.append(
                (
                    (*path, k, "motion"),
                    "the last phase is a transition: every transition must be followed by a "
                    "retain_video phase",
                )
            )
        elif motions[k + 1] == "transition":
            nxt = _map(items[k + 1]).get("name", f"#{k + 1}")
            out.append(
                (
                    (*path, k, "motion"),
                    f"transition followed by transition phase '{nxt}': every transition must "
                    "be followed by a retain_video phase",
                )
            )
    return out


def phase_rules(phases: Any, geometry: str | None, path: FieldPath) -> list[RuleIssue]:
    """psi_1..psi_K of a skill or source reply (see module docstring)."""
    out: list[RuleIssue] = []
    items = _list(phases)
    seen: dict[str, int] = {}
    previous: tuple[str, tuple[int, int]] | None = None
    motions: list[Any] = []
    for k, item in enumerate(items):
        p = _map(item)
        here = (*path, k)
        raw_name = p.get("name")
        name: str = raw_name if isinstance(raw_name, str) else f"#{k}"
        if isinstance(raw_name, str):
            if name in seen:
                out.append(
                    ((*here, "name"), f"phase name '{name}' already used by phase {seen[name]}")
                )
            seen.setdefault(name, k)
        window = _window(p.get("frames"))
        if window is not None:
            out += _window_rules(window, previous, here)
            if window[1] >= window[0]:
                previous = (name, window)
        motions.append(p.get("motion"))
        out += _motion_key_rules(p, here)
        if p.get("orientation") is not None:
            out.extend(orientation_rules(p["orientation"], geometry, (*here, "orientation")))
    return out + _sequence_rules(items, motions, path)


def target_rules(target: Any, geometry: str | None, path: FieldPath) -> list[RuleIssue]:
    """Gamma_g: exactly the keys of the geometry type."""
    if geometry is None or not isinstance(target, dict):
        return []
    want = _target_keys(geometry)
    out: list[RuleIssue] = []
    for key in want:
        if target.get(key) is None:
            out.append(((*path, key), f"geometry '{geometry}' needs target key '{key}'"))
    for key in geometries.TARGET_KEYS:
        if key not in want and target.get(key) is not None:
            out.append(
                (
                    (*path, key),
                    f"'{key}' is not a key of a '{geometry}' target (keys: {', '.join(want)})",
                )
            )
    return out


def _box_rules(box: Any, path: FieldPath) -> list[RuleIssue]:
    b = _list(box)
    if len(b) == 4 and all(isinstance(v, int) for v in b) and (b[2] < b[0] or b[3] < b[1]):
        return [(path, f"box {b} must be [u0, v0, u1, v1] with u0 <= u1 and v0 <= v1")]
    return []


def grounding_rules(grounding: Any, geometry: str | None, path: FieldPath) -> list[RuleIssue]:
    """G^x: boxes well ordered and the target cues of the geometry type (SPEC section 6)."""
    g = _map(grounding)
    out: list[RuleIssue] = []
    out += _box_rules(_map(g.get("manipulated")).get("box"), (*path, "manipulated", "box"))
    target = _map(g.get("target"))
    out += _box_rules(target.get("box"), (*path, "target", "box"))
    if geometry is None or not target:
        return out
    want = _target_cues(geometry)
    for cue in want:
        if target.get(cue) is None:
            out.append(((*path, "target", cue), f"geometry '{geometry}' needs target cue '{cue}'"))
    for cue in geometries.TARGET_CUES:
        if cue not in want and target.get(cue) is not None:
            allowed = ", ".join(("box", *want))
            out.append(
                (
                    (*path, "target", cue),
                    f"'{cue}' is not a cue of a '{geometry}' target (cues: {allowed})",
                )
            )
    return out


def _files_rules(files: Any, path: FieldPath) -> list[RuleIssue]:
    out: list[RuleIssue] = []
    for rel, digest in _map(files).items():
        here = (*path, rel)
        parts = str(rel).replace("\\", "/").split("/")
        if str(rel).startswith("/") or ".." in parts or str(rel) == "" or ":" in parts[0]:
            out.append((here, "must be a path relative to the skill directory, inside it"))
        if not (
            isinstance(digest, str)
            and len(digest) == 64
            and all(c in "0123456789abcdef" for c in digest)
        ):
            out.append((here, "must be a sha256 hex digest (64 lowercase hex characters)"))
    return out


def skill_rules(data: Any) -> list[RuleIssue]:
    """Every rule of SPEC section 5 that needs no files (hashes and trajectory length are
    checked by the loader)."""
    d = _map(data)
    geometry = _geometry(d.get("geometry"))
    source = _map(d.get("source"))
    out = phase_rules(d.get("phases"), geometry, ("phases",))
    out += target_rules(source.get("target"), geometry, ("source", "target"))
    out += _files_rules(source.get("files"), ("source", "files"))
    return out


def source_reply_rules(data: Any) -> list[RuleIssue]:
    d = _map(data)
    geometry = _geometry(d.get("geometry"))
    return phase_rules(d.get("phases"), geometry, ("phases",)) + grounding_rules(
        d.get("grounding"), geometry, ("grounding",)
    )


def _deploy_phase_rules(phases: Any, geometry: str | None, path: FieldPath) -> list[RuleIssue]:
    out: list[RuleIssue] = []
    seen: set[str] = set()
    for k, item in enumerate(_list(phases)):
        p = _map(item)
        name = p.get("name")
        if isinstance(name, str):
            if name in seen:
                out.append(((*path, k, "name"), f"phase name '{name}' listed twice"))
            seen.add(name)
        if p.get("orientation") is not None:
            out += orientation_rules(p["orientation"], geometry, (*path, k, "orientation"))
    return out


def deploy_reply_rules(data: Any) -> list[RuleIssue]:
    d = _map(data)
    geometry = _geometry(d.get("geometry"))
    return _deploy_phase_rules(d.get("phases"), geometry, ("phases",)) + grounding_rules(
        d.get("grounding"), geometry, ("grounding",)
    )


def grasp_reply_rules(data: Any) -> list[RuleIssue]:
    return []


def binding_rules(data: Any) -> list[RuleIssue]:
    d = _map(data)
    geometry = _geometry(d.get("geometry"))
    out = _deploy_phase_rules(d.get("phases"), geometry, ("phases",))
    out += grounding_rules(d.get("grounding"), geometry, ("grounding",))
    out += target_rules(d.get("target"), geometry, ("target",))
    return out


def near_unit_vectors(data: Any, path: FieldPath = ()) -> Iterator[tuple[FieldPath, float]]:
    """(path, norm) of every unit-vector field that the models normalise (norm off by more
    than 1e-6 but within 1e-2): the loader turns them into warnings."""
    if isinstance(data, dict):
        for key, value in data.items():
            here = (*path, key)
            if (
                key in _UNIT_KEYS
                and isinstance(value, list)
                and value
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            ):
                try:
                    norm = math.sqrt(sum(float(v) ** 2 for v in value))
                except OverflowError:
                    continue
                if norm >= ZERO_NORM and UNIT_EXACT_TOL < abs(norm - 1.0) <= UNIT_NEAR_TOL:
                    yield here, norm
            else:
                yield from near_unit_vectors(value, here)
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield from near_unit_vectors(value, (*path, i))
