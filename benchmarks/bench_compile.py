"""Benchmark of the whole ``strep compile`` on the bottle task, process start to files written.

Set-up (not timed): the bundled ``examples/bottle_placement`` case, or one generated with
``strep.world.generate_case`` when it is absent; the skill is acquired and the
deployment binding made once (``strep adapt`` is not part of the timed command, as in
repeated compiles of one deployment). Then ``strep compile SKILL DEPLOY -o OUT --json``
runs ``--repeat`` times as a fresh process each, with and without ``--no-plots``.

Reported per variant: the median wall time of the process (start to exit, files
written), the median seconds of each compile stage (from the ``--json`` summary's
``timings``: load, adapt (binding check), ground, reference, optimize, assemble, write)
and their share of the wall time; "startup" is the rest: interpreter start, imports,
argument parsing and exit.

    .venv/bin/python benchmarks/bench_compile.py [--repeat 5] [--work DIR]

Target: median wall < 2 s (2-core machine shared with others: note the load).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STAGES = ("load", "adapt", "ground", "reference", "optimize", "assemble", "write")


def strep_cmd() -> list[str]:
    exe = Path(sys.executable).with_name("strep")
    return (
        [str(exe)]
        if exe.is_file()
        else [sys.executable, "-c", "from strep.cli import main; main()"]
    )


def prepare(work: Path) -> tuple[Path, Path]:
    """(skill_dir, deploy_scene) with a binding already made."""
    from strep.stages.acquire import acquire
    from strep.stages.adapt import adapt

    example = REPO / "examples" / "bottle_placement"
    if (example / "source").is_dir() and (example / "deploy").is_dir():
        src, dep = example / "source", example / "deploy"
    else:
        from strep.world import generate_case

        case = work / "case"
        if not (case / "truth.json").is_file():
            generate_case("bottle_placement", case, variant=1, demo=0, seed=0)
        src, dep = case / "source", case / "deploy"
    deploy = work / "deploy"
    if deploy.exists():
        shutil.rmtree(deploy)
    shutil.copytree(dep, deploy)
    skill = work / "skill"
    if skill.exists():
        shutil.rmtree(skill)
    acquire(src, skill, name="bottle_placement")
    adapt(skill, deploy)
    return skill, deploy


def run_once(skill: Path, deploy: Path, out: Path, extra: list[str]) -> dict[str, float]:
    t0 = time.perf_counter()
    proc = subprocess.run(
        [*strep_cmd(), "compile", str(skill), str(deploy), "-o", str(out), "--json", *extra],
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"strep compile failed ({proc.returncode}): {proc.stderr[-2000:]}")
    timings = json.loads(proc.stdout)["timings"]
    row = {"wall": wall, **{s: float(timings.get(s, 0.0)) for s in STAGES}}
    row["startup"] = wall - sum(row[s] for s in STAGES)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--work", type=Path, default=None)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="strep-bench-compile-"))
    work.mkdir(parents=True, exist_ok=True)
    skill, deploy = prepare(work)
    print(f"work dir: {work}; load average: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    results = {}
    for label, extra in (("with plots", []), ("--no-plots", ["--no-plots"])):
        rows = [run_once(skill, deploy, work / "out", extra) for _ in range(args.repeat)]
        med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
        results[label] = {"median": med, "runs": rows}
        print(f"\n### strep compile ({label}), median of {args.repeat}: {med['wall']:.2f} s wall\n")
        print("| part | median s | share |")
        print("| --- | --- | --- |")
        for k in ("startup", *STAGES):
            print(f"| {k} | {med[k]:.3f} | {med[k] / med['wall']:.0%} |")
    (work / "bench_compile.json").write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
