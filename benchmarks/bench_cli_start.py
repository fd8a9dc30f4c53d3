"""Benchmark: process start of the fast commands (run on demand).

    .venv/bin/python benchmarks/bench_cli_start.py [--repeats 15] [--budget 0.5]

Runs each command as a fresh process ``repeats`` times and prints a markdown table of
wall-clock times (median, min, max) in seconds: ``strep --help``, ``strep validate`` on
one skill, on the six skills of ``skills/``, and ``strep schema --check``; plus the heavy
modules each command loaded (none may appear for validate). Exits 1 when the median of
``strep validate`` on one skill exceeds ``budget`` seconds (SPEC: validate stays fast).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "pinocchio", "open3d", "cv2", "matplotlib", "mujoco", "ray", "jinja2")
PROBE = (
    "import sys, json\n"
    "sys.argv = ['strep', *json.loads(sys.argv[1])]\n"
    "from strep.cli import main\n"
    "try:\n    main()\nexcept SystemExit:\n    pass\n"
    f"print('HEAVY', [m for m in {HEAVY!r} if m in sys.modules], file=sys.stderr)\n"
)


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _time(args: list[str], repeats: int) -> tuple[list[float], list[float], str]:
    strep = Path(sys.executable).parent / "strep"
    times, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), _cpu()
        subprocess.run([str(strep), *args], cwd=ROOT, capture_output=True, check=False)
        times.append(time.perf_counter() - t0)
        cpu.append(_cpu() - c0)
    probe = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    heavy = next((ln for ln in probe.stderr.splitlines() if ln.startswith("HEAVY")), "HEAVY ?")
    return times, cpu, heavy.removeprefix("HEAVY ")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--budget", type=float, default=0.5)
    opts = parser.parse_args()
    commands = {
        "strep --help": ["--help"],
        "strep validate skills/bottle_placement": ["validate", "skills/bottle_placement"],
        "strep validate skills/ (6 skills)": ["validate", "skills/"],
        "strep schema --check": ["schema", "--check"],
    }
    print(f"n = {opts.repeats} runs each; wall = elapsed, cpu = user + sys of the process\n")
    print("| command | wall median (s) | wall min (s) | wall max (s) | cpu median (s) | heavy |")
    print("| --- | --- | --- | --- | --- | --- |")
    medians = {}
    for label, args in commands.items():
        times, cpu, heavy = _time(args, opts.repeats)
        medians[label] = statistics.median(times)
        print(
            f"| `{label}` | {medians[label]:.3f} | {min(times):.3f} | {max(times):.3f} "
            f"| {statistics.median(cpu):.3f} | {heavy} |"
        )
    one = medians["strep validate skills/bottle_placement"]
    verdict = "within" if one <= opts.budget else "OVER"
    load = os.getloadavg()[0]
    print(
        f"\nvalidate on one skill: wall median {one:.3f} s, {verdict} the {opts.budget} s budget "
        f"(1-min load average {load:.1f} on {os.cpu_count()} CPUs; wall times grow with load)"
    )
    return 0 if one <= opts.budget else 1


if __name__ == "__main__":
    sys.exit(main())
