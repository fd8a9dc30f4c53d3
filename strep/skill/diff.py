"""Semantic diff of two skills (``strep diff``): what changed for the robot, not the text.

Phases are matched by name (a phase whose name changed but which sits at the same index
with the same motion is reported as renamed); windows report how many frames they moved;
target points and positions report millimetres, directions and rotations degrees.
Everything is in the world frame, except ``object_axis`` (object frame). Pure Python
(``math``), no numpy: it runs inside the fast CLI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from strep.skill.models import (
    AxisConstraint,
    OrientationPolicy,
    Phase,
    Pose,
    Skill,
    TargetGeometry,
)

#: Lengths below this (metres) and angles below this (degrees) count as equal.
LENGTH_TOL = 1e-9
ANGLE_TOL_DEG = 1e-6


@dataclass(frozen=True)
class Change:
    """One semantic difference: ``kind`` (a stable machine word), the field ``path``, a
    sentence for people, and the two values (JSON-able)."""

    kind: str
    path: str
    message: str
    a: Any = None
    b: Any = None

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "path": self.path,
            "message": self.message,
            "a": self.a,
            "b": self.b,
        }


def _distance(p: list[float], q: list[float]) -> float:
    return math.dist(p, q)


def _angle_deg(u: list[float], v: list[float]) -> float:
    nu = math.sqrt(sum(x * x for x in u))
    nv = math.sqrt(sum(x * x for x in v))
    if nu == 0 or nv == 0:
        return 0.0
    c = sum(x * y for x, y in zip(u, v, strict=True)) / (nu * nv)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _quat_angle_deg(q1: list[float], q2: list[float]) -> float:
    """Angle of the relative rotation between two unit quaternions (sign-invariant)."""
    dot = abs(sum(x * y for x, y in zip(q1, q2, strict=True)))
    n = math.sqrt(sum(x * x for x in q1) * sum(x * x for x in q2))
    return math.degrees(2.0 * math.acos(max(-1.0, min(1.0, dot / n)))) if n else 0.0


def _value(v: Any) -> Any:
    return v.value if hasattr(v, "value") else v


def _pose_changes(a: Pose, b: Pose, path: str, what: str) -> list[Change]:
    out = []
    moved = _distance(a.position, b.position)
    if moved > LENGTH_TOL:
        out.append(
            Change(
                "moved",
                f"{path}.position",
                f"{what} moved by {moved * 1000:.1f} mm",
                a.position,
                b.position,
            )
        )
    turned = _quat_angle_deg(a.quaternion, b.quaternion)
    if turned > ANGLE_TOL_DEG:
        out.append(
            Change(
                "rotated",
                f"{path}.quaternion",
                f"{what} rotated by {turned:.2f} deg",
                a.quaternion,
                b.quaternion,
            )
        )
    return out


def _target_changes(a: TargetGeometry, b: TargetGeometry, path: str) -> list[Change]:
    out: list[Change] = []
    for key, what in (("point", "target point"), ("origin", "axis origin")):
        pa, pb = getattr(a, key), getattr(b, key)
        if pa is not None and pb is not None:
            moved = _distance(pa, pb)
            if moved > LENGTH_TOL:
                out.append(
                    Change(
                        "moved", f"{path}.{key}", f"{what} moved by {moved * 1000:.1f} mm", pa, pb
                    )
                )
    for key, what in (("normal", "target normal"), ("direction", "axis direction")):
        va, vb = getattr(a, key), getattr(b, key)
        if va is not None and vb is not None:
            turned = _angle_deg(va, vb)
            if turned > ANGLE_TOL_DEG:
                out.append(
                    Change(
                        "rotated", f"{path}.{key}", f"{what} rotated by {turned:.2f} deg", va, vb
                    )
                )
    if a.pose is not None and b.pose is not None:
        out += _pose_changes(a.pose, b.pose, f"{path}.pose", "target pose")
    for key in ("point", "normal", "origin", "direction", "pose"):
        va, vb = getattr(a, key), getattr(b, key)
        if (va is None) != (vb is None):
            dump = lambda v: v.model_dump(mode="json") if hasattr(v, "model_dump") else v  # noqa: E731
            kind = "added" if va is None else "removed"
            out.append(
                Change(kind, f"{path}.{key}", f"target key '{key}' {kind}", dump(va), dump(vb))
            )
    return out


def _orientation_changes(
    a: OrientationPolicy | None, b: OrientationPolicy | None, path: str
) -> list[Change]:
    if a is None and b is None:
        return []
    if a is None or b is None:
        return [
            Change(
                "orientation",
                path,
                "orientation policy added" if a is None else "orientation policy removed",
                None if a is None else a.model_dump(mode="json"),
                None if b is None else b.model_dump(mode="json"),
            )
        ]
    out = []
    if a.mode != b.mode:
        out.append(
            Change(
                "orientation",
                f"{path}.mode",
                f"orientation mode {a.mode.value} -> {b.mode.value}",
                a.mode.value,
                b.mode.value,
            )
        )
    if a.residual != b.residual:
        out.append(
            Change(
                "orientation",
                f"{path}.residual",
                f"residual {_value(a.residual)} -> {_value(b.residual)}",
                _value(a.residual),
                _value(b.residual),
            )
        )
    out += _axis_changes(a.axis, b.axis, f"{path}.axis")
    return out


def _axis_changes(xa: AxisConstraint | None, xb: AxisConstraint | None, path: str) -> list[Change]:
    """The axis constraint of an orientation policy: added or removed, its object axis
    (degrees), reference, relation and world direction."""
    if (xa is None) != (xb is None):
        return [
            Change(
                "orientation",
                path,
                "axis constraint added" if xa is None else "axis constraint removed",
                None if xa is None else xa.model_dump(mode="json"),
                None if xb is None else xb.model_dump(mode="json"),
            )
        ]
    if xa is None or xb is None:
        return []
    out = []
    turned = _angle_deg(xa.object_axis, xb.object_axis)
    if turned > ANGLE_TOL_DEG:
        out.append(
            Change(
                "rotated",
                f"{path}.object_axis",
                f"object axis rotated by {turned:.2f} deg",
                xa.object_axis,
                xb.object_axis,
            )
        )
    if xa.reference != xb.reference:
        out.append(
            Change(
                "orientation",
                f"{path}.reference",
                f"axis reference {xa.reference.value} -> {xb.reference.value}",
                xa.reference.value,
                xb.reference.value,
            )
        )
    if xa.relation != xb.relation:
        out.append(
            Change(
                "orientation",
                f"{path}.relation",
                f"axis relation {xa.relation.value} -> {xb.relation.value}",
                xa.relation.value,
                xb.relation.value,
            )
        )
    out += _direction_changes(xa.direction, xb.direction, f"{path}.direction")
    return out


def _direction_changes(da: list[float] | None, db: list[float] | None, path: str) -> list[Change]:
    """The world direction of an axis constraint: rotated (degrees), added or removed."""
    if da is not None and db is not None:
        turned = _angle_deg(da, db)
        if turned > ANGLE_TOL_DEG:
            return [Change("rotated", path, f"world direction rotated by {turned:.2f} deg", da, db)]
    elif (da is None) != (db is None):
        return [
            Change(
                "orientation",
                path,
                "world direction added" if da is None else "world direction removed",
                da,
                db,
            )
        ]
    return []


def _phase_changes(a: Phase, b: Phase, path: str) -> list[Change]:
    out = []
    if a.frames != b.frames:
        d0, d1 = b.frames[0] - a.frames[0], b.frames[1] - a.frames[1]
        if d0 == d1:
            msg = f"window moved by {d0:+d} frames ({a.frames} -> {b.frames})"
        else:
            msg = f"window {a.frames} -> {b.frames} (start {d0:+d}, end {d1:+d} frames)"
        out.append(Change("window", f"{path}.frames", msg, a.frames, b.frames))
    if a.motion != b.motion:
        out.append(
            Change(
                "motion",
                f"{path}.motion",
                f"motion {a.motion.value} -> {b.motion.value}",
                a.motion.value,
                b.motion.value,
            )
        )
    if a.reference != b.reference:
        out.append(
            Change(
                "reference",
                f"{path}.reference",
                f"reference {_value(a.reference)} -> {_value(b.reference)}",
                _value(a.reference),
                _value(b.reference),
            )
        )
    out += _orientation_changes(a.orientation, b.orientation, f"{path}.orientation")
    return out


def _match_phases(
    a: list[Phase], b: list[Phase]
) -> tuple[list[tuple[int, int]], list[int], list[int]]:
    """(matched index pairs, removed indices of a, added indices of b)."""
    b_index = {p.name: j for j, p in enumerate(b)}
    pairs = [(i, b_index[p.name]) for i, p in enumerate(a) if p.name in b_index]
    matched_a = {i for i, _ in pairs}
    matched_b = {j for _, j in pairs}
    removed = [i for i in range(len(a)) if i not in matched_a]
    added = [j for j in range(len(b)) if j not in matched_b]
    # an unmatched phase at the same index with the same motion is a rename
    for i in list(removed):
        if i in added and a[i].motion == b[i].motion:
            pairs.append((i, i))
            removed.remove(i)
            added.remove(i)
    return sorted(pairs), removed, added


def diff_skills(a: Skill, b: Skill) -> list[Change]:
    """Every semantic difference from skill ``a`` to skill ``b`` (empty when equivalent)."""
    return (
        _header_changes(a, b)
        + _phase_list_changes(a.phases, b.phases)
        + _source_changes(a, b)
        + _provenance_changes(a, b)
    )


def _header_changes(a: Skill, b: Skill) -> list[Change]:
    """Format, name, version, instruction, the two object names and the geometry."""
    out: list[Change] = []
    for key in ("strep", "name", "version", "instruction"):
        va, vb = getattr(a, key), getattr(b, key)
        if va != vb:
            kind = "format" if key == "strep" else key
            out.append(Change(kind, key, f"{key} {va!r} -> {vb!r}", va, vb))
    for key in ("manipulated", "target"):
        va, vb = getattr(a.objects, key), getattr(b.objects, key)
        if va != vb:
            out.append(
                Change("objects", f"objects.{key}", f"{key} object {va!r} -> {vb!r}", va, vb)
            )
    if a.geometry != b.geometry:
        out.append(
            Change(
                "geometry",
                "geometry",
                f"geometry {a.geometry} -> {b.geometry}",
                a.geometry,
                b.geometry,
            )
        )
    return out


def _phase_list_changes(a: list[Phase], b: list[Phase]) -> list[Change]:
    """Phases removed, added, reordered and renamed, then each matched phase's changes."""
    out: list[Change] = []
    pairs, removed, added = _match_phases(a, b)
    for i in removed:
        out.append(
            Change(
                "phase_removed",
                f"phases[{i}]",
                f"phase '{a[i].name}' removed",
                a[i].model_dump(mode="json"),
                None,
            )
        )
    for j in added:
        out.append(
            Change(
                "phase_added",
                f"phases[{j}]",
                f"phase '{b[j].name}' added",
                None,
                b[j].model_dump(mode="json"),
            )
        )
    order_a = [a[i].name for i, _ in sorted(pairs, key=lambda p: p[0])]
    order_b = [a[i].name for i, _ in sorted(pairs, key=lambda p: p[1])]
    if order_a != order_b:
        out.append(
            Change("phase_order", "phases", f"phase order {order_a} -> {order_b}", order_a, order_b)
        )
    for i, j in pairs:
        pa, pb = a[i], b[j]
        label = f"phases[{pb.name}]"
        if pa.name != pb.name:
            out.append(
                Change(
                    "phase_renamed",
                    f"phases[{j}].name",
                    f"phase '{pa.name}' renamed to '{pb.name}'",
                    pa.name,
                    pb.name,
                )
            )
        out += _phase_changes(pa, pb, label)
    return out


def _source_changes(a: Skill, b: Skill) -> list[Change]:
    """The source's target geometry, object pose and recorded files."""
    out = _target_changes(a.source.target, b.source.target, "source.target")
    out += _pose_changes(
        a.source.object_pose, b.source.object_pose, "source.object_pose", "source object pose"
    )
    fa, fb = a.source.files, b.source.files
    for rel in sorted(set(fa) | set(fb)):
        if fa.get(rel) != fb.get(rel):
            kind = "added" if rel not in fa else "removed" if rel not in fb else "changed"
            out.append(
                Change(
                    "file",
                    f"source.files[{rel!r}]",
                    f"source file {rel} {kind}",
                    fa.get(rel),
                    fb.get(rel),
                )
            )
    return out


def _provenance_changes(a: Skill, b: Skill) -> list[Change]:
    """Every provenance field that differs."""
    out: list[Change] = []
    pa_, pb_ = a.provenance.model_dump(mode="json"), b.provenance.model_dump(mode="json")
    for key in pa_:
        if pa_[key] != pb_[key]:
            out.append(
                Change(
                    "provenance",
                    f"provenance.{key}",
                    f"provenance {key} changed",
                    pa_[key],
                    pb_[key],
                )
            )
    return out
