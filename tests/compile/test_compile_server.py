"""The compile server (``strep serve``) and its client: same outputs as in-process.

A real server runs in a subprocess on a socket in the test's directory; ``strep
compile`` runs as the installed console script would (a file named ``strep`` with
pip's template), so the client in ``strep.cli`` decides whether to forward. Every
comparison is against the same command with ``--no-server`` (in-process).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from strep.cli.client import forwarded_argv, server_mode

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "bottle_placement"
SCRIPT = (
    f"#!{sys.executable}\nimport sys\nfrom strep.cli import main\n"
    "if __name__ == '__main__':\n    sys.exit(main())\n"
)


class Server:
    """A ``strep serve`` subprocess and the lines it logged."""

    def __init__(self, script: Path, sock: Path, env: dict[str, str]) -> None:
        self.sock = sock
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, str(script), "serve", "--socket", str(sock)],
            env=env,
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            text=True,
        )
        threading.Thread(target=self._read, daemon=True).start()
        self.wait_for("listening at", timeout=600)

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)

    def wait_for(self, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not any(text in line for line in self.lines):
            assert self.proc.poll() is None, "".join(self.lines)
            assert time.monotonic() < end, f"no {text!r} in: {''.join(self.lines)}"
            time.sleep(0.05)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout=60)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path, dict[str, str]]]:
    """(console script, acquired bottle skill, environment of the clients)."""
    from strep.stages.acquire import acquire

    root = tmp_path_factory.mktemp("server")
    script = root / "bin" / "strep"
    script.parent.mkdir()
    script.write_text(SCRIPT)
    script.chmod(0o755)
    skill = root / "skill"
    acquire(EXAMPLE / "source", skill, name="bottle_placement")
    env = {k: v for k, v in os.environ.items() if not k.startswith("STREP_")}
    env["PYTHONPATH"] = str(REPO)
    env["STREP_CACHE_DIR"] = str(root / "cache")
    env["STREP_SERVER_SOCKET"] = str(root / "s.sock")
    yield script, skill, env


@pytest.fixture(scope="module")
def server(setup: tuple[Path, Path, dict[str, str]]) -> Iterator[Server]:
    script, _, env = setup
    srv = Server(script, Path(env["STREP_SERVER_SOCKET"]), env)
    yield srv
    srv.stop()


def _strep(
    script: Path, args: list[str], env: dict[str, str], cwd: Path
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(script), *args],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
    )


def _workdir(base: Path, name: str) -> Path:
    """A directory with a fresh copy of the deployment scene at ``scene``."""
    d = base / name
    d.mkdir()
    shutil.copytree(EXAMPLE / "deploy", d / "scene")
    (d / "scene" / "deployment.yaml").unlink(missing_ok=True)
    return d


def _report(stdout: str, workdir: Path) -> dict[str, object]:
    """The --json report without its wall/CPU stage timings, paths relative to workdir."""
    report: dict[str, object] = json.loads(stdout.replace(str(workdir), "D"))
    report.pop("timings", None)
    report.pop("cpu_timings", None)
    return report


def test_server_mode_and_forwarded_argv() -> None:
    assert server_mode(["strep", "compile", "a", "b"]) == "auto"
    assert server_mode(["strep", "compile", "a", "--server"]) == "require"
    assert server_mode(["strep", "compile", "--server", "--no-server"]) == "off"
    assert server_mode(["strep", "validate", "--server"]) == "off"
    assert server_mode(["strep", "compile", "--", "--server"]) == "auto"
    assert forwarded_argv(["strep", "compile", "--server", "x", "--", "--no-server"]) == [
        "strep",
        "compile",
        "x",
        "--",
        "--no-server",
    ]


def test_socket_is_private(server: Server) -> None:
    st = os.stat(server.sock)
    assert stat.S_ISSOCK(st.st_mode)
    assert stat.S_IMODE(st.st_mode) == 0o600
    assert st.st_uid == os.getuid()


def test_first_compile_through_the_server_is_byte_identical(
    setup: tuple[Path, Path, dict[str, str]], server: Server, tmp_path: Path
) -> None:
    script, skill, env = setup
    args = ["compile", str(skill), "scene", "-o", "out", "--json", "--no-timings"]
    runs = {}
    for name, flag in (("served", "--server"), ("local", "--no-server")):
        d = _workdir(tmp_path, name)
        runs[name] = (d, _strep(script, [*args, flag], env, d))
    (d_srv, srv), (d_loc, loc) = runs["served"], runs["local"]
    assert srv.returncode == loc.returncode == 0, srv.stderr[-2000:] + loc.stderr[-2000:]
    assert _report(srv.stdout, d_srv) == _report(loc.stdout, d_loc)
    assert json.loads(srv.stdout)["status"] == "ok"
    for f in ("trajectory.npz", "trajectory.csv", "joint_trajectory.json"):
        assert (d_srv / "out" / f).read_bytes() == (d_loc / "out" / f).read_bytes(), f
    assert sorted(p.name for p in (d_srv / "out" / "plots").iterdir()) == sorted(
        p.name for p in (d_loc / "out" / "plots").iterdir()
    )
    assert any("exit 0" in line for line in server.lines)  # the server ran it


@pytest.mark.parametrize(
    "args",
    [
        ["compile", "no_such_skill", "scene", "-o", "out"],
        ["compile", "SKILL", "scene", "-o", "out", "--rate", "0"],
        ["compile", "SKILL", "scene", "-o", "out", "--robot", "no_such_robot"],
        ["compile", "SKILL"],
    ],
)
def test_bad_input_gives_the_same_exit_code_and_message(
    setup: tuple[Path, Path, dict[str, str]], server: Server, tmp_path: Path, args: list[str]
) -> None:
    script, skill, env = setup
    d = _workdir(tmp_path, "w")
    args = [str(skill) if a == "SKILL" else a for a in args]
    n_before = sum("exit" in line for line in server.lines)
    srv = _strep(script, [*args, "--server"], env, d)
    loc = _strep(script, [*args, "--no-server"], env, d)
    assert srv.returncode == loc.returncode == 2
    assert (srv.stdout, srv.stderr) == (loc.stdout, loc.stderr)
    assert "Traceback" not in srv.stderr
    assert sum("exit" in line for line in server.lines) == n_before + 1


def test_concurrent_clients(
    setup: tuple[Path, Path, dict[str, str]], server: Server, tmp_path: Path
) -> None:
    script, skill, env = setup
    args = ["compile", str(skill), "scene", "-o", "out", "--json", "--no-plots", "--no-timings"]
    dirs = [_workdir(tmp_path, f"c{i}") for i in range(3)]
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), *args, "--server"],
            env=env,
            cwd=d,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for d in dirs[:2]
    ]
    outs = [p.communicate(timeout=900) for p in procs]
    local = _strep(script, [*args, "--no-server"], env, dirs[2])
    for d, p, (out, err) in zip(dirs, procs, outs, strict=False):
        assert p.returncode == 0, err[-2000:]
        assert _report(out, d) == _report(local.stdout, dirs[2])
    want = (dirs[2] / "out" / "trajectory.npz").read_bytes()
    for d in dirs[:2]:
        assert (d / "out" / "trajectory.npz").read_bytes() == want


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a running process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start_compile(
    script: Path, skill: Path, env: dict[str, str], cwd: Path, flag: str
) -> subprocess.Popen[str]:
    """``strep compile SKILL scene -o out FLAG`` started in ``cwd``, its output piped."""
    return subprocess.Popen(
        [sys.executable, str(script), "compile", str(skill), "scene", "-o", "out", flag],
        env=env,
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_a_start(
    server: Server, n_started: int, proc: subprocess.Popen[str], *, poll_s: float
) -> None:
    """Until the server logged more than ``n_started`` compile starts (``proc`` running)."""
    end = time.monotonic() + 120
    while sum("] compile" in x for x in server.lines) == n_started:
        assert time.monotonic() < end and proc.poll() is None
        time.sleep(poll_s)


def test_an_interrupted_client_interrupts_its_compile(
    setup: tuple[Path, Path, dict[str, str]], server: Server, tmp_path: Path
) -> None:
    script, skill, env = setup
    got = {}
    for flag in ("--server", "--no-server"):
        d = _workdir(tmp_path, flag.strip("-"))
        n_started = sum("] compile" in line for line in server.lines)
        proc = _start_compile(script, skill, env, d, flag)
        end = time.monotonic() + 120
        if flag == "--server":
            _wait_for_a_start(server, n_started, proc, poll_s=0.05)
        # a warm server finishes a compile in about 2 s on a quiet machine: interrupt it
        # soon after it starts; the in-process compile first pays its imports (about 1 s
        # of CPU), so interrupt it once it has spent 1.6 s of CPU (in adapt), whatever the
        # machine's load: a warm first compile can end within 3 s of wall
        if flag == "--server":
            time.sleep(0.5)
        else:
            while _cpu_seconds(proc.pid) < 1.6:
                assert time.monotonic() < end and proc.poll() is None
                time.sleep(0.02)
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        # Python prints a KeyboardInterrupt it had to ignore (raised in a finaliser); the
        # compile raises it again at its next stage (strep.interrupts): still exit 130
        assert err == "" or err.startswith("Exception ignored"), err[-2000:]
        got[flag] = (proc.returncode, out)
        assert not (d / "out" / "trajectory.npz").exists()
    assert got["--server"] == got["--no-server"]
    assert got["--server"][0] == 130


def test_a_ctrl_c_right_at_the_start_of_a_served_compile_ends_it_with_130(
    setup: tuple[Path, Path, dict[str, str]], server: Server, tmp_path: Path
) -> None:
    """SIGINT the moment the server reports the start: it may reach the client before
    it forwards signals, or the worker before its own handlers are in place (the server
    forks with them blocked). Before, 4 of 30 such runs ended with exit 3 ("internal
    error: compile server worker: KeyboardInterrupt()"), 2 of 200 with a traceback, and
    4 of 400 ran to the end: the KeyboardInterrupt was raised where Python ignores
    exceptions (printed as "Exception ignored in", e.g. inside pydantic building a
    validator); now it is raised again at the next stage (strep.interrupts)."""
    script, skill, env = setup
    for k in range(4):
        d = _workdir(tmp_path, f"early{k}")
        n_started = sum("] compile" in line for line in server.lines)
        proc = _start_compile(script, skill, env, d, "--server")
        _wait_for_a_start(server, n_started, proc, poll_s=0.005)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 130, err[-2000:]
        # silent (the signal came before the command ran), "interrupted" (the CLI's own
        # message: it came inside the command), or Python's note of a KeyboardInterrupt it
        # ignored (raised again at the next stage); never exit 3's "internal error"
        assert err in ("", "interrupted\n") or err.startswith("Exception ignored"), err[-2000:]
        assert not (d / "out" / "trajectory.npz").exists()


def test_a_refused_client_compiles_in_process(
    setup: tuple[Path, Path, dict[str, str]], server: Server, tmp_path: Path
) -> None:
    script, _, env = setup
    other = dict(env, PYTHONHASHSEED="123")  # read at start-up: the server must refuse
    args = ["compile", "no_such_skill", "scene", "-o", "out"]
    required = _strep(script, [*args, "--server"], other, tmp_path)
    assert required.returncode == 2
    assert "--server: the compile server at" in required.stderr
    assert "another PYTHONHASHSEED" in required.stderr
    auto = _strep(script, args, other, tmp_path)
    local = _strep(script, [*args, "--no-server"], other, tmp_path)
    assert (auto.returncode, auto.stderr) == (local.returncode, local.stderr)


def test_a_server_killed_mid_compile(
    setup: tuple[Path, Path, dict[str, str]], tmp_path: Path
) -> None:
    script, skill, env = setup
    env = dict(env, STREP_SERVER_SOCKET=str(tmp_path / "k.sock"))
    srv = Server(script, tmp_path / "k.sock", env)
    d = _workdir(tmp_path, "k")
    proc = subprocess.Popen(
        [sys.executable, str(script), "compile", str(skill), "scene", "-o", "out"],
        env=env,
        cwd=d,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    srv.wait_for("] compile", timeout=120)
    worker = int(next(x for x in srv.lines if "] compile" in x).split("[")[1].split("]")[0])
    time.sleep(1.0)
    srv.proc.kill()
    srv.proc.wait()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 3
    assert "the compile server at" in err and "stopped before the compile ended" in err
    end = time.monotonic() + 30
    while _alive(worker):  # the worker dies with its server
        assert time.monotonic() < end, "the worker outlived its server"
        time.sleep(0.1)
    # the socket file is left behind, nobody answers: auto compiles in-process,
    # --server is an error
    args = ["compile", "no_such_skill", "scene", "-o", "out"]
    auto = _strep(script, args, env, d)
    local = _strep(script, [*args, "--no-server"], env, d)
    assert (auto.returncode, auto.stderr) == (local.returncode, local.stderr) == (2, local.stderr)
    required = _strep(script, [*args, "--server"], env, d)
    assert required.returncode == 2
    assert "--server: no compile server answers at" in required.stderr


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1][:1] != "Z"
    except FileNotFoundError:
        return False


def test_refusals() -> None:
    """What the server refuses (the client then compiles in its own process)."""
    from strep.server import IMPORT_TIME_ENV, code_state, refusal

    code = code_state()
    ok = {
        "protocol": 1,
        "argv": ["strep", "compile", "a", "b", "-o", "c"],
        "executable": sys.executable,
        "sys_path": list(sys.path),
        "flags": list(sys.flags),
        "xoptions": [sorted(f"{k}={v}" for k, v in sys._xoptions.items()), list(sys.warnoptions)],
        "env": dict(os.environ),
    }
    assert refusal(ok, code) is None
    assert "protocol" in str(refusal(dict(ok, protocol=2), code))
    assert "compile` only" in str(refusal(dict(ok, argv=["strep", "bench"]), code))
    assert "interpreter" in str(refusal(dict(ok, executable="/usr/bin/python0"), code))
    assert "sys.path" in str(refusal(dict(ok, sys_path=["/elsewhere"]), code))
    assert "-X" in str(refusal(dict(ok, xoptions=[["importtime=True"], []]), code))
    assert "sources changed" in str(refusal(ok, code[1:]))
    assert "OMP_NUM_THREADS" in IMPORT_TIME_ENV
    env = dict(os.environ, OMP_NUM_THREADS=str(int(os.environ.get("OMP_NUM_THREADS", "1")) + 1))
    assert "another OMP_NUM_THREADS" in str(refusal(dict(ok, env=env), code))
