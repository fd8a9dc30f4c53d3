"""The compile server's client: ``strep compile`` run by a resident ``strep serve``.

Imported by :mod:`strep.cli` *before* typer, pydantic, numpy or anything heavy, so it
uses the standard library only. :func:`maybe_forward` decides whether this process
compiles itself or hands the command to a server:

* ``strep compile ... --server``: through the server; none answering is an error (exit 2);
* ``strep compile ... --no-server`` or ``STREP_SERVER=0``: in this process;
* otherwise through a server when one answers at :func:`socket_path`, else in this
  process (nothing is printed either way: the outputs are the same).

The request (:func:`_request`) carries argv, the working directory, the whole
environment, the umask, ``sys.path`` and the interpreter, and this process's stdin,
stdout and stderr *file descriptors* (``SCM_RIGHTS``): the server's forked worker writes
to the same terminal, pipe or file this process would have written to, so progress and
summaries stream as they are made and are byte for byte what an in-process compile
prints. The server answers with newline-delimited JSON: ``{"started": pid}``, then
``{"exit": code}`` or ``{"signal": n}`` (the worker was killed by signal n; this process
then ends by the same signal), or ``{"refused": why}`` before starting (code or
interpreter differ from the server's: this process compiles itself). SIGINT, SIGTERM,
SIGHUP and SIGQUIT received here are forwarded to the worker (those this process
ignores, e.g. SIGINT of a background job, the worker ignores too).

Safety: the socket is created 0600 by its owner; the client connects only to a socket
owned by its own user and, once connected, checks the peer's uid (``SO_PEERCRED``); the
server runs ``strep compile`` only.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import stat
import struct
import sys

TYPE_CHECKING = False  # typing is not imported: the names below are for annotations only,
if TYPE_CHECKING:  # and importing it is 5 ms CPU of each served compile's client
    from collections.abc import Sequence
    from typing import Any

#: Protocol version (the server refuses other versions; the client then compiles itself).
PROTOCOL = 1
#: The only command a server runs.
COMMAND = "compile"
#: Signals forwarded from the client to the worker.
FORWARDED_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
#: Exit code when the server ends before the compile did (the CLI's "internal error").
EXIT_SERVER_LOST = 3
#: Seconds the client waits for the server to accept the request.
CONNECT_TIMEOUT_S = 5.0


class Unavailable(Exception):
    """No usable server: nothing at the path, not ours, or it refused the request."""


def socket_path(env: dict[str, str] | os._Environ[str] | None = None) -> str:
    """Where the server listens: ``$STREP_SERVER_SOCKET``, else
    ``$XDG_RUNTIME_DIR/strep/compile.sock`` (a per-user tmpfs), else the cache directory's
    ``compile.sock`` (``$STREP_CACHE_DIR``, ``$XDG_CACHE_HOME/strep``, ``~/.cache/strep``,
    as :func:`strep.cache.cache_dir`)."""
    env = os.environ if env is None else env
    explicit = env.get("STREP_SERVER_SOCKET")
    if explicit:
        return explicit
    runtime = env.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime):
        return os.path.join(runtime, "strep", "compile.sock")
    cache = env.get("STREP_CACHE_DIR")
    if not cache:
        xdg = env.get("XDG_CACHE_HOME")
        cache = os.path.join(xdg if xdg else os.path.expanduser("~/.cache"), "strep")
    return os.path.join(cache, "compile.sock")


def server_mode(argv: Sequence[str]) -> str:
    """``require`` (``--server``), ``off`` (``--no-server``, ``STREP_SERVER=0``) or ``auto``
    for a ``strep compile`` argv; ``off`` for any other command. The last flag wins."""
    if len(argv) < 2 or argv[1] != COMMAND:
        return "off"
    mode = "auto"
    if os.environ.get("STREP_SERVER", "").strip().lower() in ("0", "false", "no", "off"):
        mode = "off"
    for arg in argv[2:]:
        if arg == "--":
            break
        if arg == "--server":
            mode = "require"
        elif arg == "--no-server":
            mode = "off"
    return mode


def forwarded_argv(argv: Sequence[str]) -> list[str]:
    """argv without ``--server`` / ``--no-server`` (the worker compiles in-process)."""
    out: list[str] = []
    rest = False
    for arg in argv:
        rest = rest or arg == "--"
        if rest or arg not in ("--server", "--no-server"):
            out.append(arg)
    return out


def maybe_forward(argv: Sequence[str]) -> None:
    """Run this ``strep compile`` on a server and end the process with its exit status;
    return (to compile in-process) when no server should or can run it. With
    ``--server`` and no server, print the reason and exit 2."""
    mode = server_mode(argv)
    if mode == "off":
        return
    try:
        forward(argv)
    except Unavailable as exc:
        if mode == "require":
            _die(f"error: --server: {exc}", 2)
    except KeyboardInterrupt:  # before the signals are forwarded: ending closes the
        _die(None, 130)  # connection, and the server kills a worker it started for it


def forward(argv: Sequence[str]) -> None:
    """Send the command to the server at :func:`socket_path` and end this process as
    its worker ended; raises :class:`Unavailable` when no server takes it."""
    path = socket_path()
    sock = _connect(path)
    try:
        _send_request(sock, _request(forwarded_argv(argv)))
        reader = _Lines(sock)
        first = reader.next()
        if first is None:
            raise Unavailable(f"the compile server at {path} closed the connection")
        if "refused" in first:
            raise Unavailable(f"the compile server at {path} refused: {first['refused']}")
        if "started" not in first:
            raise Unavailable(f"the compile server at {path} sent {first!r}")
    except OSError as exc:
        sock.close()
        raise Unavailable(f"the compile server at {path} failed: {exc}") from None
    _relay(sock, reader, path)


def _connect(path: str) -> socket.socket:
    """A connection to the server at ``path``, only if socket and peer are this user's."""
    try:
        st = os.stat(path)
    except OSError:
        raise Unavailable(f"no compile server at {path} (start one with `strep serve`)") from None
    if not stat.S_ISSOCK(st.st_mode) or st.st_uid != os.getuid():
        raise Unavailable(f"{path} is not a socket of this user")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(CONNECT_TIMEOUT_S)
    try:
        sock.connect(path)
        cred = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except OSError as exc:
        sock.close()
        raise Unavailable(f"no compile server answers at {path} ({exc.strerror})") from None
    _pid, uid, _gid = struct.unpack("3i", cred)
    if uid != os.getuid():
        sock.close()
        raise Unavailable(f"the process at {path} runs as another user")
    return sock


def _stream_mode(stream: Any) -> list[Any] | None:
    """(encoding, errors, line_buffering) of a text stream, for the worker to re-create."""
    try:
        return [stream.encoding, stream.errors, bool(stream.line_buffering)]
    except AttributeError:
        return None


def _request(argv: list[str]) -> dict[str, Any]:
    umask = os.umask(0)
    os.umask(umask)
    return {
        "protocol": PROTOCOL,
        "argv": argv,
        "cwd": os.getcwd(),
        "env": dict(os.environ),
        "umask": umask,
        "sys_path": list(sys.path),
        "executable": sys.executable,
        "flags": list(sys.flags),
        "xoptions": [sorted(f"{k}={v}" for k, v in sys._xoptions.items()), list(sys.warnoptions)],
        "ignored_signals": [
            int(sig) for sig in FORWARDED_SIGNALS if signal.getsignal(sig) == signal.SIG_IGN
        ],
        "streams": {
            name: _stream_mode(getattr(sys, name)) for name in ("stdin", "stdout", "stderr")
        },
    }


def _send_request(sock: socket.socket, request: dict[str, Any]) -> None:
    """The request as a 4-byte big-endian length plus JSON, with fds 0, 1, 2 attached."""
    body = json.dumps(request).encode("utf-8")
    data = struct.pack(">I", len(body)) + body
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            raise Unavailable(f"file descriptor {fd} is closed") from None
    sent = socket.send_fds(sock, [data], [0, 1, 2])
    if sent < len(data):
        sock.sendall(data[sent:])


class _Lines:
    """Newline-delimited JSON messages from the server (None at end of stream)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buf = b""

    def next(self) -> dict[str, Any] | None:
        while b"\n" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                return None
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        message: dict[str, Any] = json.loads(line)
        return message


def _relay(sock: socket.socket, reader: _Lines, path: str) -> None:
    """Forward signals to the worker until it ends; end this process the same way."""
    sock.settimeout(None)

    def forward_signal(signum: int, _frame: Any) -> None:
        with contextlib.suppress(OSError):
            sock.sendall(json.dumps({"signal": signum}).encode() + b"\n")

    for sig in FORWARDED_SIGNALS:
        if signal.getsignal(sig) != signal.SIG_IGN:  # ignored here: ignored there (nohup, &)
            signal.signal(sig, forward_signal)
    try:
        message = reader.next()
    except (OSError, ValueError):
        message = None
    if message is not None and "exit" in message:
        _die(None, int(message["exit"]))
    if message is not None and "signal" in message:
        signum = int(message["signal"])
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)
        _die(None, 128 + signum)
    _die(
        f"error: the compile server at {path} stopped before the compile ended (output above "
        "may be incomplete); run the command again (--no-server compiles in this process)",
        EXIT_SERVER_LOST,
    )


def _die(message: str | None, code: int) -> None:
    """End this process now (it imported nothing that needs tearing down)."""
    if message:
        sys.stderr.write(message + "\n")
    sys.stderr.flush()
    os._exit(code)
