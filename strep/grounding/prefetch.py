"""A first compile's deployment grounding computed in a forked child while adapt registers.

A first ``strep compile`` grounds the deployment scene in one process: adapt segments the
manipulated object, grounds the target, then registers the object (SIFT, matching,
RANSAC, the joint refinement, 0.3-0.6 s) and lifts its cloud; the ground stage that
follows computes the scene occupancy (:func:`scene_occupancy`, 0.12-0.25 s CPU). Once
adapt has the target and the segment, three of these depend on nothing else: the
normals of the deployment cloud that the joint refinement uses, the outlier-filtered
deployment cloud, and the occupancy. :func:`start_deployment` forks a child that computes
them in that order (the order the parent needs them) while the parent goes on with the
registration on the other core; each result goes into a pipe under a digest of its
inputs as soon as it is ready, read by a thread of the parent.

Consumers ask :func:`take` with the digest of *their* inputs: the joint refinement's
normals (:func:`strep.grounding.register.refine_normals`) and the object cloud
(:func:`strep.grounding.frames.object_cloud`) take a result only when it has arrived
(else they compute it, as without a prefetch); the ground stage's :func:`occupancy`
waits for the child's. The child runs the same functions on the same inputs (its memory
is the parent's at the fork) and pickle carries arrays bit for bit, so every value is
the in-process one, bit for bit (``tests/grounding/test_prefetch.py``); a job that fails
in the child sends nothing and the parent computes it (raising the same error as without
a prefetch). Only where it can pay: ``fork`` available, more than one core, not inside a
pool's worker process (a batch or bench pool already uses the cores), and by default a
core idle when adapt gets there (:func:`enabled`; ``STREP_PREFETCH=1`` forks whatever the
load, ``0`` never). At most one child runs (a new start ends the old);
it dies with its parent (``PR_SET_PDEATHSIG``) and is killed through its pidfd (never a
reused pid) when its results are not wanted (:func:`cancel`).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from strep.grounding.memo import digest, scene_digest
from strep.grounding.occupancy import SceneOccupancy, scene_occupancy
from strep.grounding.table import TablePlane
from strep.scene import Scene

#: Environment switch: "auto" (default: fork while a core is idle), "1" (always), "0" (never).
ENV = "STREP_PREFETCH"

#: What :func:`take` returns for a key the child has not (yet) sent.
MISSING: Any = object()

#: A job of the child: computes (the digest of its inputs, its value).
Job = Callable[[], tuple[str, Any]]


@dataclass
class _Child:
    """A running prefetch: the child's pid and pidfd (None where the OS has none), the
    thread reading its pipe (so that the child exits as soon as it is done and its pages
    stop being shared with the parent), the keys known to come (``expected``: what
    :func:`take` may wait for), what arrived so far and whether the pipe ended."""

    pid: int
    pidfd: int | None
    expected: frozenset[str] = frozenset()
    results: dict[str, Any] = field(default_factory=dict)
    done: bool = False
    cond: threading.Condition = field(default_factory=threading.Condition)
    reader: threading.Thread | None = None


_CHILD: list[_Child] = []  # the running child, if any (at most one)


def available() -> bool:
    """Whether a prefetch child can pay at all: fork available, more than one core, not
    inside a pool's worker process (a batch or bench pool already uses the cores)."""
    import multiprocessing

    if "fork" not in multiprocessing.get_all_start_methods():
        return False
    if multiprocessing.parent_process() is not None:
        return False
    return _cores() > 1


def enabled() -> bool:
    """Whether :func:`start` forks now: :func:`available`, and ``STREP_PREFETCH`` is "1"
    (always) or unset / "auto" (only while a core is idle: fewer runnable tasks than
    cores, this process included, in ``/proc/loadavg``; on a busy machine the child
    would only take the cores' time from this process and others); "0" never."""
    mode = os.environ.get(ENV, "auto").strip().lower()
    if mode in ("0", "false", "no", "off") or not available():
        return False
    return mode in ("1", "true", "yes", "on", "always") or _idle_core()


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1


def _idle_core() -> bool:
    """Fewer runnable tasks (threads) now than cores, this process included (Linux's
    ``/proc/loadavg`` 4th field); True where it cannot be read."""
    try:
        with open("/proc/loadavg", encoding="ascii") as fh:
            running = int(fh.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return True
    return running < _cores()


def start(jobs: Sequence[Job], *, expected: Sequence[str] = ()) -> bool:
    """Fork a child that runs ``jobs`` in order and sends each result; ``expected`` the
    keys known now of what it will send (only those are waited for). False when not
    :func:`enabled` or the fork failed (nothing started). Ends a child started before."""
    cancel()
    if not enabled():
        return False
    from strep.optimize.parallel import _die_with_parent  # imported before the fork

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
        _run_child(write, _die_with_parent, parent, jobs)
    os.close(write)
    pidfd = os.pidfd_open(pid) if hasattr(os, "pidfd_open") else None
    child = _Child(pid, pidfd, frozenset(expected))
    child.reader = threading.Thread(target=_read, args=(child, read), daemon=True)
    child.reader.start()
    _CHILD.append(child)
    return True


def _run_child(
    write: int, die_with_parent: Callable[[int], None], parent: int, jobs: Sequence[Job]
) -> None:
    """In the forked child: each job's ``(key, value)`` pickled into ``write`` as soon as
    it is computed (a job that raises sends nothing); then exit."""
    code = 1
    try:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_DFL)  # an interrupt ends the child quietly
        die_with_parent(parent)
        with os.fdopen(write, "wb") as fh:
            for job in jobs:
                try:
                    key, value = job()
                except Exception:  # the parent computes it, and raises it, itself
                    continue
                pickle.dump((key, value), fh, protocol=pickle.HIGHEST_PROTOCOL)
                fh.flush()
        code = 0
    finally:
        os._exit(code)


def _read(child: _Child, read: int) -> None:
    """The reader thread: every ``(key, value)`` from the pipe ``read`` into the child's
    results until the pipe ends; then reap the child."""
    try:
        with os.fdopen(read, "rb") as fh:
            while True:
                key, value = pickle.load(fh)
                with child.cond:
                    child.results[key] = value
                    child.cond.notify_all()
    except (EOFError, OSError, pickle.UnpicklingError, ValueError, TypeError):
        pass
    finally:
        with contextlib.suppress(ChildProcessError):  # reaped elsewhere
            os.waitpid(child.pid, 0)
        with child.cond:
            child.done = True
            child.cond.notify_all()


def take(key: str, *, wait: bool = False) -> Any:
    """The child's value for ``key`` (handed over once), or :data:`MISSING`: no child, or
    it has not sent it (with ``wait``, for a key the child was started to send: until it
    sends it or ends)."""
    if not _CHILD:
        return MISSING
    child = _CHILD[0]
    with child.cond:
        if wait and key in child.expected:
            child.cond.wait_for(lambda: key in child.results or child.done)
        return child.results.pop(key, MISSING)


def cancel() -> None:
    """End the running child (its results are not wanted): killed through its pidfd,
    its reader thread joined."""
    import signal

    while _CHILD:
        child = _CHILD.pop()
        if child.pidfd is not None:
            with contextlib.suppress(OSError):  # exited already
                signal.pidfd_send_signal(child.pidfd, signal.SIGKILL)
        if child.reader is not None:
            child.reader.join()
        if child.pidfd is not None:
            os.close(child.pidfd)


# --------------------------------------------------------------------------- deployment


def occupancy_key(
    scene: Scene,
    exclude: np.ndarray | None,
    table: TablePlane | None,
    contact_planes: Sequence[TablePlane] = (),
) -> str:
    """A digest of everything :func:`scene_occupancy` (default settings) reads: the
    scene's pixels, depth and camera, the exclusion mask, the table and contact planes
    (arrays by bytes, floats by their exact ``repr``)."""
    parts: list[object] = ["occupancy", scene_digest(scene)]
    parts.append(None if exclude is None else np.asarray(exclude, dtype=bool))
    for plane in (table, *contact_planes):
        if plane is None:
            parts.append(None)
            continue
        parts += [np.asarray(plane.point, float), np.asarray(plane.normal, float)]
        parts.append(float(plane.noise_m))
    return digest(*parts)


def start_deployment(
    scene: Scene,
    *,
    mask: np.ndarray,
    table: TablePlane,
    contact_planes: Sequence[TablePlane] = (),
    grasps: Any = None,
) -> bool:
    """Start the child for a compile's deployment scene: the joint refinement's normals
    of the ``mask``'s cloud, the outlier-filtered cloud of ``mask``, the grasp candidates
    of the ``grasps`` reply (a ``GraspReply``; None: not those), then the occupancy
    without ``mask`` (the manipulated object's segment), ``table`` and ``contact_planes``."""
    from strep.grounding.frames import cloud_job
    from strep.grounding.grasps import grasps_job
    from strep.grounding.register import refine_normals_job

    planes = tuple(contact_planes)
    key = occupancy_key(scene, mask, table, planes)

    def occupancy_job() -> tuple[str, Any]:
        occ = scene_occupancy(scene, exclude=mask, table=table, contact_planes=planes)
        return key, {name: getattr(occ, name) for name in _OCCUPANCY_FIELDS}

    jobs: list[Job] = [lambda: refine_normals_job(scene, mask), lambda: cloud_job(scene, mask)]
    if grasps is not None:
        jobs.append(lambda: grasps_job(scene, grasps, mask))
    return start([*jobs, occupancy_job], expected=[key])


_OCCUPANCY_FIELDS = tuple(f for f in SceneOccupancy.__dataclass_fields__)


def occupancy(
    scene: Scene,
    *,
    exclude: np.ndarray | None,
    table: TablePlane | None,
    contact_planes: Sequence[TablePlane] = (),
) -> SceneOccupancy:
    """``scene_occupancy`` of these inputs (default settings): the child's when it
    computes the same inputs (waiting for it), else computed now. Ends the child."""
    got = take(occupancy_key(scene, exclude, table, contact_planes), wait=True)
    cancel()
    if isinstance(got, dict) and set(got) == set(_OCCUPANCY_FIELDS):
        return SceneOccupancy(**got)
    return scene_occupancy(
        scene, exclude=exclude, table=table, contact_planes=tuple(contact_planes)
    )
