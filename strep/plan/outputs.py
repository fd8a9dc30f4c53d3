"""Writing the compile output directory (SPEC section 7), atomically (plan stage, last step).

Files: ``plan.json`` (everything a person or program needs to judge the plan),
``trajectory.npz`` (the sampled plan), ``trajectory.csv`` (``t,q1..q7,gripper``),
``joint_trajectory.json`` (a ROS ``trajectory_msgs/JointTrajectory``-shaped message)
and ``plots/``. Everything is written into a temporary directory beside ``OUT_DIR``
and renamed into place only when complete, so a half-written directory is never
presented as a result, and an existing good output survives a failed compile.

Determinism: the npz is written with fixed zip timestamps and the JSON with a fixed key
order, so the same inputs give the same bytes (wall-clock timings are confined to
``plan.json``'s ``timings`` field, which ``timings=False`` writes as null).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import uuid
import zipfile
from collections.abc import Callable
from json.encoder import encode_basestring_ascii  # type: ignore[attr-defined]
from pathlib import Path
from typing import Any

import numpy as np

from strep.errors import StrepInputError
from strep.interrupts import raise_if_interrupted
from strep.plan.assemble import Plan

PLAN_FORMAT = 1


# --------------------------------------------------------------------------- arrays


def trajectory_arrays(plan: Plan) -> dict[str, np.ndarray]:
    """The arrays of ``trajectory.npz`` (SPEC section 7, plus ``qd``/``qdd`` rad/s, rad/s^2)."""
    return {
        "t": plan.t.astype(np.float64),
        "q": plan.q.astype(np.float64),
        "qd": plan.qd.astype(np.float64),
        "qdd": plan.qdd.astype(np.float64),
        "gripper": plan.gripper.astype(np.float64),
        "tcp": plan.tcp.astype(np.float64),
        "object_reference": plan.object_reference.astype(np.float64),
        "object_achieved": plan.object_achieved.astype(np.float64),
        "phase": plan.phase.astype(np.int64),
        "grasp": plan.grasp.astype(np.float64),
        "grasp_index": np.array(plan.grasp_index, dtype=np.int64),
        "release_index": np.array(plan.release_index, dtype=np.int64),
    }


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez``-compatible archive with fixed timestamps (byte-for-byte reproducible)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.array(arr, order="C"), allow_pickle=False)


def write_csv(path: Path, plan: Plan) -> None:
    """``t,q1..q7,gripper`` with a header row; seconds, radians, metres."""
    header = "t," + ",".join(f"q{i}" for i in range(1, 8)) + ",gripper"
    table = np.column_stack([plan.t, plan.q, plan.gripper])
    np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.10g")


def joint_trajectory_message(plan: Plan, joint_names: tuple[str, ...]) -> dict[str, Any]:
    """A ``trajectory_msgs/JointTrajectory`` as JSON: joint_names and timed points."""
    points = []
    for k in range(plan.t.shape[0]):
        ns_total = round(float(plan.t[k]) * 1e9)
        points.append(
            {
                "positions": [float(x) for x in plan.q[k]],
                "velocities": [float(x) for x in plan.qd[k]],
                "accelerations": [float(x) for x in plan.qdd[k]],
                "time_from_start": {"sec": ns_total // 10**9, "nanosec": ns_total % 10**9},
            }
        )
    return {**_message_head(joint_names), "points": points}


def _message_head(joint_names: tuple[str, ...]) -> dict[str, Any]:
    """The fields of a ``JointTrajectory`` message before its points."""
    return {"header": {"frame_id": "panda_link0"}, "joint_names": list(joint_names)}


def joint_trajectory_text(plan: Plan, joint_names: tuple[str, ...]) -> str:
    """``joint_trajectory.json``'s text: the same characters as
    ``dumps_indented(to_jsonable(joint_trajectory_message(plan, joint_names)))``, built
    row by row from the arrays (``ndarray.tolist`` and ``float.__repr__``, what the
    message's ``float(x)`` and json write) instead of through a dict per sample and the
    recursive encoder (0.05 s CPU for a 1400-sample plan). A plan with a non-finite value
    (written as null) or no joints takes the general path."""
    q, qd, qdd = plan.q, plan.qd, plan.qdd
    rows = (q, qd, qdd)
    if q.shape[0] == 0 or q.shape[1] == 0 or not all(np.isfinite(a).all() for a in rows):
        return dumps_indented(to_jsonable(joint_trajectory_message(plan, joint_names)))
    text = dumps_indented(
        to_jsonable(_message_head(joint_names))
    )  # "{\n  ...\n}": the points go before "}"
    item, key, close = "\n" + " " * 8, "\n" + " " * 6, "\n" + " " * 6 + "]"
    points = []
    lists = [[("," + item).join(map(float.__repr__, r)) for r in a.tolist()] for a in rows]
    for k, t in enumerate(plan.t.tolist()):
        ns_total = round(float(t) * 1e9)
        points.append(
            "    {"
            f'{key}"positions": [{item}{lists[0][k]}{close},'
            f'{key}"velocities": [{item}{lists[1][k]}{close},'
            f'{key}"accelerations": [{item}{lists[2][k]}{close},'
            f'{key}"time_from_start": {{{item}"sec": {ns_total // 10**9},'
            f'{item}"nanosec": {ns_total % 10**9}{key}}}'
            "\n    }"
        )
    return text[:-2] + ',\n  "points": [\n' + ",\n".join(points) + "\n  ]\n}"


# --------------------------------------------------------------------------- json


def to_jsonable(obj: Any) -> Any:
    """numpy scalars/arrays, paths and non-finite floats made JSON-safe (NaN/inf -> null)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        if _finite_floats(obj):  # the common leaf (a joint vector): nothing to convert
            return list(obj)
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "value") and isinstance(obj.value, str):  # enums
        return obj.value
    return obj


def _finite_floats(seq: list[Any] | tuple[Any, ...]) -> bool:
    """True when every item is a plain finite ``float`` (a sum that overflows only means
    "not sure": the caller then takes the item-by-item path)."""
    return all(type(v) is float for v in seq) and math.isfinite(sum(seq))


def _scalar_json(v: Any) -> str:
    """json's text of one JSON-safe scalar (its C string encoder, ``float.__repr__``)."""
    t = type(v)
    if t is str:
        return encode_basestring_ascii(v)
    if t is float and math.isfinite(v):
        return float.__repr__(v)
    if t is int:
        return int.__repr__(v)
    if v is None:
        return "null"
    if t is bool:
        return "true" if v else "false"
    return json.dumps(v, allow_nan=False)  # anything else: json's own text or its error


def dumps_indented(obj: Any, level: int = 0) -> str:
    """``json.dumps(obj, indent=2, allow_nan=False)``, the same text, for a JSON-safe
    ``obj`` (the output of :func:`to_jsonable`: dicts with str keys, lists, str, int,
    finite float, bool, None). Lists of floats are joined in one pass instead of through
    json's pure-Python indenting encoder, which took most of the time of a 1 MB
    ``joint_trajectory.json``."""
    t = type(obj)
    if t is not dict and t is not list:
        return _scalar_json(obj)
    if not obj:
        return "{}" if t is dict else "[]"
    inner = "\n" + "  " * (level + 1)
    if t is dict:
        if not all(type(k) is str for k in obj):
            raise TypeError("dumps_indented: dict keys must be str")
        parts = [
            encode_basestring_ascii(k) + ": " + dumps_indented(v, level + 1) for k, v in obj.items()
        ]
        opening, closing = "{", "}"
    else:
        if _finite_floats(obj):
            parts = list(map(float.__repr__, obj))
        else:
            parts = [dumps_indented(v, level + 1) for v in obj]
        opening, closing = "[", "]"
    return opening + inner + ("," + inner).join(parts) + "\n" + "  " * level + closing


def write_json(path: Path, obj: Any) -> None:
    """``obj`` as indented JSON (2 spaces, key order kept, NaN/inf written as null)."""
    path.write_text(dumps_indented(to_jsonable(obj)) + "\n", "utf-8")


def read_plan_status(out_dir: Path) -> str | None:
    """``status`` of an existing output's plan.json, or None when there is none / unreadable."""
    try:
        data = json.loads((out_dir / "plan.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    status = data.get("status") if isinstance(data, dict) else None
    return status if isinstance(status, str) else None


# --------------------------------------------------------------------------- directory


def check_out_dir(out_dir: Path, *, force: bool) -> None:
    """Refuse to replace a directory that is not a strep compile output (unless forced),
    and an ``out_dir`` that cannot be written (under a file, read-only), before any work."""
    from strep.fileio import check_output_location, clean_stale_siblings

    if out_dir.exists() and not out_dir.is_dir():
        raise StrepInputError(f"{out_dir}: exists and is not a directory")
    check_output_location(out_dir)
    for stale_of in (out_dir, out_dir.with_name(out_dir.name + ".infeasible")):
        clean_stale_siblings(stale_of)  # what killed compiles left beside OUT
    if (
        out_dir.is_dir()
        and not force
        and any(out_dir.iterdir())
        and read_plan_status(out_dir) is None
    ):
        raise StrepInputError(
            f"{out_dir}: exists, is not empty and holds no strep plan.json; "
            "choose another -o or pass --force to replace it"
        )


def publish_dir(
    out_dir: Path,
    fill: Callable[[Path], None],
    *,
    good: bool,
    force: bool = False,
) -> Path:
    """Fill a fresh temporary directory beside ``out_dir`` with ``fill(tmp)``, then rename it.

    ``good`` says whether the content is a successful plan. A failed result never
    replaces an existing good output (status ``ok``) unless ``force``: it is published
    beside it as ``<OUT_DIR>.infeasible`` instead (removed again by the next good plan).
    Returns the directory written. If
    ``fill`` raises, the temporary directory is removed and nothing is replaced.
    """
    from strep.fileio import dir_lock, replace_dir

    out_dir = Path(out_dir).absolute()
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StrepInputError(f"{out_dir}: cannot create the output directory: {exc}") from None
    infeasible_dir = out_dir.with_name(out_dir.name + ".infeasible")
    tmp = out_dir.with_name(f".{out_dir.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        tmp.mkdir()
        fill(tmp)
        raise_if_interrupted()  # never publish what a Ctrl-C interrupted
        # decide and publish under the output's lock: concurrent compiles into one OUT
        # end with one complete output, and a failed one never replaces a good one
        with dir_lock(out_dir):
            target = out_dir
            if not good and not force and read_plan_status(out_dir) == "ok":
                target = infeasible_dir
            replace_dir(tmp, target)
            if good and read_plan_status(infeasible_dir) == "infeasible":  # superseded
                shutil.rmtree(infeasible_dir, ignore_errors=True)
    except OSError as exc:
        raise StrepInputError(f"{out_dir}: cannot write the output: {exc}") from None
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target


# --------------------------------------------------------------------------- plan files


def sha256_bytes(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def plan_section(plan: Plan) -> dict[str, Any]:
    """The ``plan`` part of plan.json: clock, events, segments, timing method, limit usage."""
    from strep.geometry.target import matrix_to_pose

    return {
        "rate_hz": plan.rate_hz,
        "samples": int(plan.t.shape[0]),
        "duration_s": round(plan.duration, 9),
        "grasp_index": plan.grasp_index,
        "release_index": plan.release_index,
        "grasp_tcp_pose": matrix_to_pose(plan.grasp).model_dump(),
        "events": [e.as_dict() for e in plan.events],
        "segments": plan.segments,
        "task_timing": plan.retiming.as_dict(),
        "limits": plan.limits.as_dict(),
        "lines": plan.lines,
    }


def write_trajectory_files(
    out: Path,
    plan: Plan,
    joint_names: tuple[str, ...],
    *,
    extra: dict[str, np.ndarray] | None = None,
) -> dict[str, str]:
    """trajectory.npz (plus ``extra`` arrays), trajectory.csv and joint_trajectory.json.

    Returns file name -> sha256.
    """
    arrays = trajectory_arrays(plan)
    if extra is not None:
        arrays.update(extra)
    write_npz(out / "trajectory.npz", arrays)
    write_csv(out / "trajectory.csv", plan)
    (out / "joint_trajectory.json").write_text(
        joint_trajectory_text(plan, joint_names) + "\n", "utf-8"
    )
    return {
        name: sha256_bytes(out / name)
        for name in ("trajectory.npz", "trajectory.csv", "joint_trajectory.json")
    }
