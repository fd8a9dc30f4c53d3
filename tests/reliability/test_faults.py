"""Fault tests of the outputs: ``kill -9`` at random points of compile, acquire and batch
leaves the old or the new *complete* output, never loses a good one, and the next run
cleans up after it; two concurrent compiles into one OUT end with one complete plan.

The kill times are drawn from a seeded generator (``STREP_FAULT_SEED``, default 15) so a
failure can be replayed; ``STREP_FAULT_RUNS`` (default 2) sets the runs per command. A
publish loop (many tiny publishes killed at random) hammers the rename window itself,
which a whole compile reaches only once.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from reliability_support import Good, run_cli, strep_cmd

RUNS = int(os.environ.get("STREP_FAULT_RUNS", "2"))
SEED = int(os.environ.get("STREP_FAULT_SEED", "15"))


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def plan_complete(out: Path) -> dict:
    """The plan.json of a complete, good compile output (every listed file hash-checks)."""
    record = json.loads((out / "plan.json").read_text(encoding="utf-8"))
    assert record["status"] == "ok", record["status"]
    assert record["files"], "a good plan lists its files"
    for name, digest in record["files"].items():
        assert _sha(out / name) == digest, f"{out / name} is not the file plan.json lists"
    return record


def _kill_after(argv: list[str | Path], delay: float) -> int | None:
    """Start ``strep ARGV``, SIGKILL it after ``delay`` s; its exit code if it ended first."""
    env = {k: v for k, v in os.environ.items() if k != "STREP_DEBUG"}
    proc = subprocess.Popen(
        [*strep_cmd(), *(str(a) for a in argv)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    try:
        return proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def _debris(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


def test_kill_9_during_compile_keeps_a_complete_plan(good: Good) -> None:
    rng = random.Random(SEED)
    before = plan_complete(good.out)
    argv = ["compile", good.skill, good.deploy, "-o", good.out, "-q", "--no-plots", "--no-timings"]
    for run in range(RUNS):
        delay = rng.uniform(0.5, 12.0)
        rc = _kill_after(argv, delay)
        after = plan_complete(good.out)  # old or new, complete either way
        assert after["candidates"] == before["candidates"], f"run {run}, kill at {delay:.2f} s"
        assert rc in (None, 0), f"run {run}: exit {rc}"
    rc, out, err = run_cli(*argv)  # the next compile cleans what the killed ones left
    assert rc == 0, out + err
    plan_complete(good.out)
    assert _debris(good.out.parent, good.out.name) == []


def test_kill_9_during_acquire_keeps_a_complete_skill(good: Good) -> None:
    from strep.skill import load_skill

    rng = random.Random(SEED + 1)
    argv = ["acquire", good.source, "-o", good.skill, "--force"]
    for run in range(RUNS):
        delay = rng.uniform(0.3, 6.0)
        _kill_after(argv, delay)
        load_skill(good.skill, strict=True)  # hashes and all: old or new, complete
        assert (good.skill / "trajectory.npz").is_file(), f"run {run}, kill at {delay:.2f} s"
    rc, out, err = run_cli(*argv)
    assert rc == 0, out + err
    assert _debris(good.skill.parent, good.skill.name) == []


def test_kill_9_during_batch_keeps_every_finished_job(good: Good) -> None:
    from strep.batch.outputs import read_marker

    rng = random.Random(SEED + 2)
    manifest = good.root / "batch.yaml"
    manifest.write_text(
        json.dumps(
            {"skills": [str(good.skill)], "scenes": [str(good.deploy)],
             "settings": {"plots": False, "record_timings": False}}
        )
    )  # fmt: skip
    out = good.root / "b"
    rc, o, e = run_cli("batch", manifest, "-o", out, "--sequential")
    assert rc == 0, o + e
    job = out / "skill__deploy"
    first = plan_complete(job)
    for run in range(RUNS):
        delay = rng.uniform(0.5, 12.0)
        _kill_after(["batch", manifest, "-o", out, "--sequential", "--force"], delay)
        marker = read_marker(job)
        assert marker is not None and marker["status"] == "ok", f"run {run}, kill {delay:.2f} s"
        assert plan_complete(job)["candidates"] == first["candidates"]
    rc, o, e = run_cli("batch", manifest, "-o", out, "--sequential")  # served from the marker
    assert rc == 0, o + e
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".skill__deploy")) == []


_PUBLISH_LOOP = """
import sys
from pathlib import Path
from strep.plan.outputs import publish_dir

out = Path(sys.argv[1])
n = 0
def fill(tmp):
    for i in range(20):
        (tmp / f"part{i}.txt").write_text(str(n) * 1000)
    (tmp / "plan.json").write_text('{"status": "ok", "n": %d}' % n)
while True:
    n += 1
    publish_dir(out, fill, good=True)
"""


def test_kill_9_in_the_publish_window_never_leaves_a_partial_output(tmp_path: Path) -> None:
    """Many publishes per second, killed at random: OUT is always one whole generation."""
    rng = random.Random(SEED + 3)
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "STREP_DEBUG"}
    for _ in range(8 * RUNS):
        proc = subprocess.Popen([sys.executable, "-c", _PUBLISH_LOOP, str(out)], env=env)
        time.sleep(rng.uniform(0.4, 1.5))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        if not out.exists():
            continue  # killed before the first publish
        n = json.loads((out / "plan.json").read_text())["n"]
        parts = {(out / f"part{i}.txt").read_text() for i in range(20)}
        assert parts == {str(n) * 1000}, "OUT mixes two generations"
        assert sorted(p.name for p in out.iterdir()) == sorted(
            ["plan.json", *(f"part{i}.txt" for i in range(20))]
        )


def test_two_concurrent_compiles_into_one_out_end_with_one_complete_plan(good: Good) -> None:
    out = good.root / "shared"
    argv = [*strep_cmd(), "compile", str(good.skill), str(good.deploy), "-o", str(out), "-q",
            "--no-plots", "--no-timings"]  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k != "STREP_DEBUG"}
    procs = [subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env) for _ in "ab"]
    results = [(p.wait(timeout=600), p.stderr.read() if p.stderr else "") for p in procs]
    for rc, err in results:
        assert rc == 0, err
    plan_complete(out)
    assert _debris(out.parent, out.name) == []


@pytest.mark.parametrize("where", ["compile", "batch"])
def test_a_moved_aside_output_is_put_back_after_a_crash(tmp_path: Path, where: str) -> None:
    """The fallback publish (no atomic exchange) moves OUT aside first; a crash right then
    leaves ``.OUT.old-PID-*`` and no OUT: the next run puts it back, it never deletes it."""
    from strep.batch.outputs import clean_stale
    from strep.fileio import clean_stale_siblings

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    aside = tmp_path / f".out.old-{dead.pid}-abcd1234"
    aside.mkdir()
    (aside / "plan.json").write_text('{"status": "ok"}')
    if where == "compile":
        clean_stale_siblings(tmp_path / "out")
    else:
        clean_stale(tmp_path)
    assert json.loads((tmp_path / "out" / "plan.json").read_text())["status"] == "ok"
    assert not aside.exists()
