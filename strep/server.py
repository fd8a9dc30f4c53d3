"""The resident compile server behind ``strep serve`` (client: :mod:`strep.cli.client`).

A ``strep compile`` process spends about 1 s CPU importing numpy, scipy, Pinocchio,
pydantic and typer and building the robot model before its first stage
(``docs/compile.md``, "Sixth round"). The server pays that once: at start it imports
the modules a compile imports (:data:`PRELOAD`, in a compile's own import order), and
builds each robot's model, self-collision spheres, surface points and open-gripper
hulls (the per-process caches of :mod:`strep.optimize`). Each request is run by a
worker *forked* from this warm, never-used state: the worker takes the client's stdin,
stdout and stderr descriptors, environment, working directory, umask and argv, and runs
``strep.cli``'s command path exactly as the console script does; the server waits for
it and sends its exit status back. A compile never runs in the server process itself,
so nothing a compile does (module caches, random state, open files) carries over to
the next one, and concurrent clients get concurrent workers.

Refused (the client then compiles in its own process, with the same result): another
protocol version, another interpreter, ``sys.path`` or interpreter flags, other values
of the environment variables read at import time (:data:`IMPORT_TIME_ENV`), and any
command but ``compile``. When strep's sources change under a running server it refuses
and re-executes itself once idle, so it never runs stale code.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import io
import json
import os
import selectors
import signal
import socket
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from strep.cli.client import COMMAND, FORWARDED_SIGNALS, PROTOCOL
from strep.errors import StrepInputError
from strep.optimize.parallel import _die_with_parent

#: strep's modules a first compile (adapt, optimization, plots) imports, in the order a
#: compile imports them (``sys.modules`` of a fresh ``strep compile`` of the bundled
#: example); the third-party libraries come with them. A module missing here is
#: imported by the worker on use, as in a process of its own (slower, same result).
PRELOAD = (
    "strep.cli.startup",
    "strep.plan.assemble",
    "strep.stages.compile",
    "strep.plan.outputs",
    "strep.skill.trajectory",
    "strep.optimize.settings",
    "strep.batch.plan",
    "strep.stages.adapt",
    "strep.grounding.lift",
    "strep.grounding.match",
    "strep.grounding.fitting",
    "strep.grounding.table",
    "strep.grounding.segment",
    "strep.grounding.register",
    "strep.grounding.frames",
    "strep.grounding.grasps",
    "strep.grounding.targets",
    "strep.robots.reachability",
    "strep.cache",
    "strep.grounding.occupancy",
    "strep.transfer.build",
    "strep.optimize.gripper_fit",
    "strep.optimize.parallel",
    "strep.optimize.collision",
    "strep.optimize.scene_collision",
    "strep.optimize.qp",
    "strep.optimize.sqp",
    "strep.optimize.variants",
    "strep.optimize.scene_variants",
    "strep.optimize.select",
    "strep.robots.explain",
    "strep.plan.release_clearance",
    "strep.optimize.scene_distance",
    "strep.motion.diagnosis",
    "strep.plan.tracking",
    "strep.plan.plots",
    "strep.grounding.overlay",
    "PIL.Image",
    # what the worker's command path imports besides: the rich status line and summary
    # (0.05 s), the process pool of the parallel candidates, a pydantic TypeAdapter
    "rich.console",
    "rich.status",
    "rich.table",
    "concurrent.futures.process",
    "multiprocessing.connection",
    "multiprocessing.popen_fork",
    "multiprocessing.queues",
    "multiprocessing.synchronize",
    "pydantic.type_adapter",
)

#: Environment variables read when modules are imported (by the interpreter, numpy's
#: BLAS, matplotlib, pydantic, the locale): a worker inherits the server's imports, so a
#: client whose values differ compiles in its own process instead.
IMPORT_TIME_ENV = (
    "PYTHONPATH",
    "PYTHONHOME",
    "PYTHONHASHSEED",
    "PYTHONIOENCODING",
    "PYTHONUTF8",
    "PYTHONWARNINGS",
    "LANG",
    "LC_ALL",
    "LC_CTYPE",
    "LC_NUMERIC",
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "MPLBACKEND",
    "MPLCONFIGDIR",
    "MATPLOTLIBRC",
    "HOME",
    "XDG_CONFIG_HOME",
    "PYDANTIC_DISABLE_PLUGINS",
    "OPENCV_IO_ENABLE_OPENEXR",
)

#: Seconds a client may take to send its request once connected.
REQUEST_TIMEOUT_S = 10.0
#: Largest request accepted (argv + environment as JSON), bytes.
MAX_REQUEST_BYTES = 4 << 20
_STREP = Path(__file__).resolve().parent
#: The server's own text streams, replaced in a worker (never finalised there).
_REPLACED: list[Any] = []


def preload(robots: Sequence[str] = ("panda",), log: Callable[[str], None] | None = None) -> None:
    """Import :data:`PRELOAD` (the scipy docstring trim first, as ``strep compile``
    does), build the CLI's click command (:func:`strep.cli.build_command`), the
    deferred pydantic validators (:func:`build_deferred_models`), the prompt templates
    (:func:`strep.vlm.prompts.warm`) and each robot's model
    and per-process caches; then freeze the collector's view of it all
    (``gc.freeze``)."""
    from strep.cli.startup import skip_scipy_doc_notes

    skip_scipy_doc_notes()
    for name in PRELOAD:
        importlib.import_module(name)
    from strep.optimize.qp import import_osqp
    from strep.plan.plots import _plt

    import_osqp()
    _plt()
    from strep.cli import build_command

    build_command()
    build_deferred_models()
    from strep.vlm.prompts import warm as warm_prompts

    warm_prompts()
    for robot in robots:
        warm_robot(robot)
        if log is not None:
            log(f"robot {robot}: model, spheres, surface points and gripper hulls built")
    # what is loaded now lives as long as the server: out of the collector's way, so a
    # worker's collections neither traverse it (15 -> 2 ms of a recompile's CPU) nor
    # write its pages shared with the server (the gc module's advice for fork)
    gc.collect()
    gc.freeze()


def build_deferred_models() -> None:
    """Build the validators of strep's imported pydantic models that defer them to first
    use (``defer_build``, so that ``strep validate`` builds only what it uses): a worker
    would build each again, about 10 ms CPU each for the skill's and the binding's of
    every compile. The same build as on first use (pydantic's ``model_rebuild``); a model
    that cannot be built yet is left to its first use."""
    from pydantic import BaseModel
    from pydantic.errors import PydanticUndefinedAnnotation

    for name, module in list(sys.modules.items()):
        if name != "strep" and not name.startswith("strep."):
            continue
        for value in list(vars(module).values()):
            if (
                isinstance(value, type)
                and issubclass(value, BaseModel)
                and value.__module__ == name
                and not value.__pydantic_complete__
            ):
                with contextlib.suppress(PydanticUndefinedAnnotation):
                    value.model_rebuild()


def warm_robot(robot: str) -> None:
    """Build ``robot``'s Pinocchio model, collision geometry, sphere model, surface
    points and open-gripper hulls into their per-process caches."""
    from strep.optimize.collision import load_sphere_model
    from strep.optimize.gripper_fit import gripper_hulls
    from strep.optimize.robot import load_robot
    from strep.optimize.scene_collision import surface_points
    from strep.robots.description import load_description

    model = load_robot(load_description(robot))
    load_sphere_model(model)
    surface_points(model)
    gripper_hulls(model)


def code_state() -> tuple[tuple[str, int, int], ...]:
    """(path, mtime_ns, size) of every strep source file: changes when the code does."""
    out = []
    for root, dirs, files in os.walk(_STREP):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for f in sorted(files):
            if f.endswith(".py"):
                st = os.stat(os.path.join(root, f))
                out.append((os.path.join(root, f), st.st_mtime_ns, st.st_size))
    return tuple(out)


def refusal(request: dict[str, Any], code_at_start: tuple[tuple[str, int, int], ...]) -> str | None:
    """Why this server must not run ``request`` (None: it may)."""
    if request.get("protocol") != PROTOCOL:
        return f"protocol {request.get('protocol')!r}, the server speaks {PROTOCOL}"
    argv = request.get("argv")
    if not isinstance(argv, list) or len(argv) < 2 or argv[1] != COMMAND:
        return f"the server runs `strep {COMMAND}` only"
    if request.get("executable") != sys.executable:
        return f"another interpreter ({request.get('executable')}, server: {sys.executable})"
    if request.get("sys_path") != sys.path:
        return "another sys.path"
    if request.get("flags") != list(sys.flags) or request.get("xoptions") != _xoptions():
        return "other interpreter flags or -X / -W options"
    env = request.get("env")
    if not isinstance(env, dict):
        return "no environment"
    for var in IMPORT_TIME_ENV:
        if env.get(var) != os.environ.get(var):
            return f"another {var} ({env.get(var)!r}, server: {os.environ.get(var)!r})"
    if code_state() != code_at_start:
        return "strep's sources changed since the server started (it restarts)"
    return None


def _xoptions() -> list[Any]:
    """The interpreter's ``-X`` and ``-W`` options, as the client reports them."""
    return [sorted(f"{k}={v}" for k, v in sys._xoptions.items()), list(sys.warnoptions)]


def recv_request(conn: socket.socket) -> tuple[dict[str, Any], list[int]]:
    """One request (4-byte big-endian length + JSON) and the descriptors sent with it."""
    data, fds, _flags, _addr = socket.recv_fds(conn, 65536, 3)
    try:
        if len(data) < 4:
            data += _recv_exactly(conn, 4 - len(data))
        (size,) = struct.unpack(">I", data[:4])
        if size > MAX_REQUEST_BYTES:
            raise ValueError(f"request of {size} bytes")
        body = data[4:]
        if len(body) < size:
            body += _recv_exactly(conn, size - len(body))
        request = json.loads(body.decode("utf-8"))
        if not isinstance(request, dict) or len(fds) != 3:
            raise ValueError("malformed request")
    except BaseException:
        for fd in fds:
            os.close(fd)
        raise
    return request, fds


def _recv_exactly(conn: socket.socket, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = conn.recv(n - len(out))
        if not chunk:
            raise ValueError("request cut short")
        out += chunk
    return out


def _send(conn: socket.socket, message: dict[str, Any]) -> None:
    with contextlib.suppress(OSError):
        conn.sendall(json.dumps(message).encode() + b"\n")


@dataclass
class _Session:
    """A running worker and its client's connection."""

    conn: socket.socket
    pid: int
    pidfd: int
    argv: list[str]
    started: float = field(default_factory=time.perf_counter)
    buf: bytes = b""


class CompileServer:
    """Listens on a unix socket (mode 0600) and forks one worker per request."""

    def __init__(self, path: str, log: Callable[[str], None]) -> None:
        self.path = path
        self.log = log
        self.code_at_start = code_state()
        self.sessions: dict[int, _Session] = {}  # by pid
        self.stopping = False
        self.stale = False
        self.selector = selectors.DefaultSelector()
        self.listener = _listen(path)
        self.inode = os.stat(path).st_ino
        self.selector.register(self.listener, selectors.EVENT_READ, ("accept", None))

    def serve(self) -> bool:
        """Run until SIGINT/SIGTERM (running workers are waited for; a second signal
        ends at once) or until stale and idle; True when it should re-execute itself."""
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            while not (self.stopping or self.stale) or self.sessions:
                for key, _ in self.selector.select(timeout=0.25):
                    kind, session = key.data
                    if kind == "accept":
                        self._accept()
                    elif kind == "client":
                        self._client_readable(session)
                    else:
                        self._worker_ended(session)
                if (self.stopping or self.stale) and self.listener.fileno() >= 0:
                    self._close_listener()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
            self._close_listener()
        return self.stale and not self.stopping

    def _on_signal(self, signum: int, _frame: Any) -> None:
        if self.stopping:  # a second one: end now (workers die with the server)
            self._close_listener()
            os._exit(128 + signum)
        self.stopping = True
        self.log(f"stopping ({len(self.sessions)} compile(s) running; again to end now)")

    def _close_listener(self) -> None:
        if self.listener.fileno() < 0:
            return
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(self.listener)
        self.listener.close()
        with contextlib.suppress(OSError):
            if os.stat(self.path).st_ino == self.inode:
                os.unlink(self.path)

    def _accept(self) -> None:
        try:
            conn, _ = self.listener.accept()
        except OSError:
            return
        cred = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        if struct.unpack("3i", cred)[1] != os.getuid():
            conn.close()
            return
        conn.settimeout(REQUEST_TIMEOUT_S)
        try:
            request, fds = recv_request(conn)
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            self.log(f"bad request: {exc}")
            conn.close()
            return
        why = "the server is stopping" if self.stopping else refusal(request, self.code_at_start)
        if why is not None:
            for fd in fds:
                os.close(fd)
            _send(conn, {"refused": why})
            conn.close()
            self.log(f"refused: {why}")
            self.stale = self.stale or why.startswith("strep's sources changed")
            return
        self._start(conn, request, fds)

    def _start(self, conn: socket.socket, request: dict[str, Any], fds: list[int]) -> None:
        keep_out = [self.listener.fileno(), self.selector.fileno()]
        for s in self.sessions.values():
            keep_out += [s.conn.fileno(), s.pidfd]
        server_pid = os.getpid()
        # the client's forwarded signals are held back across the fork: until the worker
        # has installed its own handlers it runs the server's, which would swallow a
        # Ctrl-C sent right after the start (pending, it reaches the worker's handler)
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, FORWARDED_SIGNALS)
        pid = os.fork()
        if pid == 0:
            conn.close()
            run_worker(request, fds, keep_out, server_pid, mask)  # never returns
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for fd in fds:
            os.close(fd)
        pidfd = os.pidfd_open(pid)
        session = _Session(conn=conn, pid=pid, pidfd=pidfd, argv=request["argv"])
        self.sessions[pid] = session
        conn.setblocking(False)
        _send(conn, {"started": pid})
        self.selector.register(conn, selectors.EVENT_READ, ("client", session))
        self.selector.register(pidfd, selectors.EVENT_READ, ("worker", session))
        self.log(f"[{pid}] {' '.join(request['argv'][1:])} (in {request.get('cwd')})")

    def _client_readable(self, session: _Session) -> None:
        try:
            data = session.conn.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:  # the client is gone: so is its compile, as in-process
            self.selector.unregister(session.conn)
            with contextlib.suppress(ProcessLookupError):
                os.kill(session.pid, signal.SIGKILL)
            return
        session.buf += data
        while b"\n" in session.buf:
            line, session.buf = session.buf.split(b"\n", 1)
            with contextlib.suppress(ValueError, TypeError, ProcessLookupError, KeyError):
                signum = int(json.loads(line)["signal"])
                if signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
                    os.kill(session.pid, signum)

    def _worker_ended(self, session: _Session) -> None:
        _, status, usage = os.wait4(session.pid, 0)
        code = os.waitstatus_to_exitcode(status)
        self.selector.unregister(session.pidfd)
        os.close(session.pidfd)
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(session.conn)
        took = time.perf_counter() - session.started
        cpu = usage.ru_utime + usage.ru_stime  # the worker's and its reaped children's
        self.log(f"[{session.pid}] exit {code} in {took:.2f} s (cpu {cpu:.2f} s)")
        session.conn.setblocking(True)  # logged first: the client may be gone right after
        _send(session.conn, {"signal": -code} if code < 0 else {"exit": code})
        session.conn.close()
        del self.sessions[session.pid]


def _listen(path: str) -> socket.socket:
    """A listening socket at ``path``, 0600, in a 0700 directory made if missing; a
    stale socket (nobody answers) is replaced, a live one is an error."""
    directory = os.path.dirname(path) or "."
    os.makedirs(directory, mode=0o700, exist_ok=True)
    if os.path.lexists(path):
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(path)
        except OSError:
            os.unlink(path)  # nobody listens: left by a server that was killed
        else:
            raise StrepInputError(f"a compile server already listens at {path}")
        finally:
            probe.close()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    old = os.umask(0o177)
    try:
        sock.bind(path)
    except OSError as exc:
        sock.close()
        raise StrepInputError(f"cannot listen at {path}: {exc.strerror}") from None
    finally:
        os.umask(old)
    os.chmod(path, 0o600)
    sock.listen(64)
    return sock


def run_worker(
    request: dict[str, Any],
    fds: list[int],
    close: Sequence[int],
    server_pid: int,
    mask: set[int | signal.Signals] | None = None,
) -> None:
    """In the forked worker: become the client's process (descriptors, environment,
    cwd, umask, argv, signals), run the CLI as the console script does and exit with its
    status. ``mask``: the signal mask to restore once the client's signal handlers are
    in place (the server forks with the client's signals blocked). Never returns."""
    status = 3
    try:
        _die_with_parent(server_pid)
        for fd in close:
            with contextlib.suppress(OSError):
                os.close(fd)
        os.setpgid(0, 0)  # a Ctrl-C in the server's terminal is not this compile's
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        for sig in request.get("ignored_signals") or []:
            signal.signal(int(sig), signal.SIG_IGN)
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        _reopen_streams(request.get("streams") or {})
        os.environ.clear()
        os.environ.update(request["env"])
        time.tzset()  # the client's TZ for local times
        tempfile.tempdir = None  # the client's TMPDIR, on first use
        os.chdir(request["cwd"])
        os.umask(int(request["umask"]))
        sys.argv = list(request["argv"])
        from strep.cli import run_and_exit

        run_and_exit()
    except KeyboardInterrupt:  # a Ctrl-C pending since the fork: as typer ends on one
        status = 130
    except BaseException as exc:  # the worker must end here, whatever happens
        with contextlib.suppress(Exception):
            sys.stderr.write(f"internal error: compile server worker: {exc!r}\n")
            sys.stderr.flush()
    os._exit(status)


def _reopen_streams(modes: dict[str, Any]) -> None:
    """sys.stdin/stdout/stderr on fds 0/1/2 with the client's encoding, error handler and
    line buffering (a terminal's stdout is line-buffered, a pipe's is not)."""
    for fd, name in enumerate(("stdin", "stdout", "stderr")):
        mode = modes.get(name)
        old = getattr(sys, name)
        encoding, errors, line = (
            mode if mode else (old.encoding, old.errors, bool(old.line_buffering))
        )
        raw = io.FileIO(fd, "rb" if fd == 0 else "wb", closefd=False)
        buffered: Any = io.BufferedReader(raw) if fd == 0 else io.BufferedWriter(raw)
        stream = io.TextIOWrapper(buffered, encoding=encoding, errors=errors, line_buffering=line)
        _REPLACED.append(old)  # kept: its finaliser would close the fd it shared
        setattr(sys, name, stream)
        setattr(sys, f"__{name}__", stream)


def serve(path: str, robots: Sequence[str], log: Callable[[str], None]) -> None:
    """Preload, listen at ``path`` and serve until stopped; re-execute this command
    when strep's sources changed (so the next request runs the new code)."""
    t0 = time.perf_counter()
    preload(robots, log)
    server = CompileServer(path, log)
    log(f"listening at {path} (pid {os.getpid()}, ready in {time.perf_counter() - t0:.2f} s)")
    if server.serve():
        log("strep's sources changed: restarting")
        sys.stdout.flush()
        sys.stderr.flush()
        os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])
    log("stopped")
