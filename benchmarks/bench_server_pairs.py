"""Server against in-process on one task, quickly: rounds of (first compile, recompile).

    python benchmarks/bench_server_pairs.py SKILL SCENE WORK [--rounds 2] [--tree TREE]

Per round, through a compile server (``strep serve`` of TREE, started once) and then
in-process (``STREP_SERVER=0``): a first compile into a fresh copy of SCENE (without
``deployment.yaml``: adapt runs) with an empty ``STREP_CACHE_DIR``, then a recompile;
``--json --no-plots``; one JSON row each (wall s, CPU s of the client plus the server's
worker from its ``wait4`` log line, the stages' sum and the wall time outside them, the
1-min load average). ``benchmarks/bench_compile.py --server`` is the full version.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

SCRIPT = (
    "import sys\nfrom strep.cli import main\nif __name__ == '__main__':\n    sys.exit(main())\n"
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("skill", type=Path)
    ap.add_argument("scene", type=Path)
    ap.add_argument("work", type=Path)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--tree", type=Path, default=Path(__file__).resolve().parents[1])
    args = ap.parse_args()
    work = args.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    script = work / "strep"
    script.write_text(SCRIPT)
    drop = ("STREP_DEBUG", "PYTHONDONTWRITEBYTECODE", "STREP_CACHE", "STREP_CACHE_DIR")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env["PYTHONPATH"] = str(args.tree.resolve())
    sock, log = work / "s.sock", work / "serve.log"
    t0 = time.perf_counter()
    cmd = [sys.executable, "-P", str(script)]
    with log.open("w") as log_file:
        srv = subprocess.Popen(
            [*cmd, "serve", "--socket", str(sock)],
            env=env,
            stderr=log_file,
            stdout=subprocess.DEVNULL,
        )
        while "listening" not in log.read_text():
            time.sleep(0.05)
        print(f"server ready {time.perf_counter() - t0:.2f} s", flush=True)
        rows = []
        for rnd in range(args.rounds):
            for mode in ("server", "local"):
                rows += _pair(cmd, args.skill, args.scene, work / f"r{rnd}_{mode}", env, mode, log)
        srv.send_signal(2)
        srv.wait()
    (work / "rows.json").write_text(json.dumps(rows, indent=1))


def _pair(
    cmd: list[str], skill: Path, scene: Path, d: Path, env: dict[str, str], mode: str, log: Path
) -> list[dict[str, object]]:
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir()
    shutil.copytree(scene, d / "scene", ignore=shutil.ignore_patterns("deployment.yaml"))
    e = dict(env, STREP_CACHE_DIR=str(d / "cache"))
    if mode == "local":
        e["STREP_SERVER"] = "0"
    else:
        e["STREP_SERVER_SOCKET"] = str(log.parent / "s.sock")
    rows: list[dict[str, object]] = []
    for kind in ("first", "recompile"):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        args = ["compile", str(skill), str(d / "scene"), "-o", str(d / "out"), "--json"]
        p = subprocess.run([*cmd, *args, "--no-plots"], env=e, capture_output=True, text=True)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
        if mode == "server":
            last = [x for x in log.read_text().splitlines() if "(cpu " in x][-1]
            cpu += float(last.rsplit("(cpu ", 1)[1].split()[0])
        stages = sum(json.loads(p.stdout)["timings"].values())
        row = dict(mode=mode, kind=kind, rc=p.returncode, wall=wall, cpu=cpu, stages=stages)
        row.update(outside=wall - stages, load=os.getloadavg()[0])
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


if __name__ == "__main__":
    main()
