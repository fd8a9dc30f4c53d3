"""The deployment scene's occupancy computed in a forked process while adapt registers.

A first ``strep compile`` grounds the deployment scene in two stages of one process:
adapt (segmentation, table plane, target, then the object's registration, 0.3-0.6 s)
and ground, whose own cost is the scene occupancy (:func:`scene_occupancy`, 0.12-0.25 s
CPU). Everything the occupancy reads is known once adapt has grounded the target and
segmented the manipulated object: the deployment scene, that segment, the table plane
and the target's contact plane. :func:`start` forks a child that computes it from
them while the parent goes on with the registration on the other core, and pickles it
into a pipe; :func:`occupancy` (the ground stage) takes that result when its own
inputs are the same (:func:`inputs_key`, a digest of them), else computes it in process.

The child runs the same function on the same inputs (its memory is the parent's at the
fork), and pickle carries arrays bit for bit, so the occupancy is the in-process one,
bit for bit (``tests/grounding/test_occupancy_prefetch.py``); a child that fails or is
killed leaves an empty pipe, and the ground stage computes in process (raising the same
error as without a prefetch). Only where it can pay: ``fork`` available, more than one
core, not inside a pool's worker process (a batch or bench pool already uses the
cores); ``STREP_OCCUPANCY_PREFETCH=0`` turns it off. At most one child runs: a new
start, a consumed or a mismatched result ends the others (:func:`cancel`). The child
dies with its parent (``PR_SET_PDEATHSIG``), so an interrupted compile leaves none.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from strep.grounding.memo import digest, scene_digest
from strep.grounding.occupancy import SceneOccupancy, scene_occupancy
from strep.grounding.table import TablePlane
from strep.scene import Scene

#: Environment switch: "0" (or false/no/off) computes the occupancy in process only.
ENV = "STREP_OCCUPANCY_PREFETCH"


@dataclass
class _Child:
    """A running prefetch: the child's pid and pidfd (None where the OS has none), the
    thread reading its pipe (so that the child exits as soon as it is done and its pages
    stop being shared with the parent) and what it read (the fields, or None)."""

    pid: int
    pidfd: int | None
    reader: threading.Thread | None = None
    values: dict[str, Any] | None = None


#: inputs key -> the child computing the occupancy of those inputs
_PENDING: dict[str, _Child] = {}


def enabled() -> bool:
    """Whether :func:`start` forks: fork available, > 1 core, not a pool worker, not off."""
    import multiprocessing

    if os.environ.get(ENV, "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    if "fork" not in multiprocessing.get_all_start_methods():
        return False
    if multiprocessing.parent_process() is not None:
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    return cores > 1


def inputs_key(
    scene: Scene,
    exclude: np.ndarray | None,
    table: TablePlane | None,
    contact_planes: Sequence[TablePlane] = (),
) -> str:
    """A digest of everything :func:`scene_occupancy` (default settings) reads: the
    scene's pixels, depth and camera, the exclusion mask, the table and contact planes
    (arrays by bytes, floats by their exact ``repr``)."""
    parts: list[object] = [scene_digest(scene)]
    parts.append(None if exclude is None else np.asarray(exclude, dtype=bool))
    for plane in (table, *contact_planes):
        if plane is None:
            parts.append(None)
            continue
        parts += [np.asarray(plane.point, float), np.asarray(plane.normal, float)]
        parts.append(float(plane.noise_m))
    return digest(*parts)


def start(
    scene: Scene,
    *,
    exclude: np.ndarray | None,
    table: TablePlane | None,
    contact_planes: Sequence[TablePlane] = (),
) -> bool:
    """Fork a child computing ``scene_occupancy(scene, exclude=..., table=...,
    contact_planes=...)`` (default settings); False when not :func:`enabled` or the fork
    failed (nothing started)."""
    cancel()
    if not enabled():
        return False
    from strep.optimize.parallel import _die_with_parent  # imported before the fork

    key = inputs_key(scene, exclude, table, contact_planes)
    read, write = os.pipe()
    parent = os.getpid()
    try:
        pid = os.fork()
    except OSError:
        os.close(read)
        os.close(write)
        return False
    if pid == 0:  # the child: never returns
        os.close(read)
        _child(write, _die_with_parent, parent, scene, exclude, table, tuple(contact_planes))
    os.close(write)
    child = _Child(pid, os.pidfd_open(pid) if hasattr(os, "pidfd_open") else None)
    child.reader = threading.Thread(target=_read, args=(child, read), daemon=True)
    child.reader.start()
    _PENDING[key] = child
    return True


def _child(
    write: int,
    die_with_parent: Callable[[int], None],
    parent: int,
    scene: Scene,
    exclude: np.ndarray | None,
    table: TablePlane | None,
    contact_planes: tuple[TablePlane, ...],
) -> None:
    """In the forked child: compute, write the fields' pickle into ``write``, exit (1 on
    any failure, the pipe then empty)."""
    code = 1
    try:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_DFL)  # an interrupt ends the child quietly
        die_with_parent(parent)
        occ = scene_occupancy(scene, exclude=exclude, table=table, contact_planes=contact_planes)
        values = {f.name: getattr(occ, f.name) for f in fields(occ)}
        with os.fdopen(write, "wb") as fh:
            pickle.dump(values, fh, protocol=pickle.HIGHEST_PROTOCOL)
        code = 0
    finally:
        os._exit(code)


def occupancy(
    scene: Scene,
    *,
    exclude: np.ndarray | None,
    table: TablePlane | None,
    contact_planes: Sequence[TablePlane] = (),
) -> SceneOccupancy:
    """``scene_occupancy`` of these inputs (default settings): the prefetched result of
    the same inputs when a child computed it, else computed now."""
    pending = _PENDING.pop(inputs_key(scene, exclude, table, contact_planes), None)
    cancel()
    if pending is not None:
        got = _collect(pending)
        if got is not None:
            return got
    return scene_occupancy(
        scene, exclude=exclude, table=table, contact_planes=tuple(contact_planes)
    )


def _read(child: _Child, read: int) -> None:
    """The reader thread: the child's pickle from the pipe ``read`` (None when it wrote
    none), then reap the child."""
    try:
        with os.fdopen(read, "rb") as fh:
            child.values = pickle.load(fh)
    except (EOFError, OSError, pickle.UnpicklingError):
        child.values = None
    finally:
        with contextlib.suppress(ChildProcessError):  # reaped elsewhere
            os.waitpid(child.pid, 0)


def _collect(child: _Child) -> SceneOccupancy | None:
    """The child's occupancy (waiting for it), or None when it wrote none."""
    _join(child)
    values = child.values
    names = {f.name for f in fields(SceneOccupancy)}
    if not isinstance(values, dict) or set(values) != names:
        return None
    return SceneOccupancy(**values)


def cancel() -> None:
    """End every running child (its result is not wanted): killed through its pidfd
    (never a reused pid), its reader thread joined."""
    import signal

    while _PENDING:
        _, child = _PENDING.popitem()
        if child.pidfd is not None:
            with contextlib.suppress(OSError):  # exited already
                signal.pidfd_send_signal(child.pidfd, signal.SIGKILL)
        _join(child)


def _join(child: _Child) -> None:
    """Wait for the reader (the child then reaped) and close the pidfd."""
    if child.reader is not None:
        child.reader.join()
    if child.pidfd is not None:
        os.close(child.pidfd)
        child.pidfd = None
