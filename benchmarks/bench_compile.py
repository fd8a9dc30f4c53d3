"""Benchmark of the whole ``strep compile`` command, process start to exit, per stage.

One command prints the table:

    .venv/bin/python benchmarks/bench_compile.py [--repeat 5] [--ref /work/main] [--work DIR]

Tasks: the bundled ``examples/bottle_placement`` and two generated cases that the world's
default settings do not make (``microwave_opening`` and ``table_wiping`` at variant 2,
seed 3: another deployment configuration and other sensor noise). Set-up (not timed):
generate the cases, acquire the skills.

Per task, ``--repeat`` rounds of:

* **first compile**: a fresh copy of the deployment scene without ``deployment.yaml``
  and a fresh output directory, so adapt runs inside the compile;
* **recompile**: the same command again (the binding is reused: the scene's, or the one
  the first compile kept in its output).

Each pair gets an empty ``STREP_CACHE_DIR`` (``strep.cache``): the first compile computes
everything, the recompile may read what the first one stored.

Each is ``strep compile SKILL SCENE -o OUT --json`` in a fresh process (plots on, the
default). Reported (medians): the process's wall time; "plan published", the wall time
until the plan's files are in place (the process wall time minus the plots drawn after
publication); "plots" on its own; the process's CPU seconds (user + sys, from
``getrusage``); each stage's wall and CPU seconds from the ``--json`` summary (a second
table: CPU is what to read on a shared machine); and "startup", the
wall time outside the stages (interpreter, imports, argument parsing, exit). Process
start is also measured on its own: ``strep --version`` (interpreter + CLI imports) and
``python -c pass`` (the bare interpreter). Each tree is byte-compiled first
(``compileall``, as an installed package is), and the children run without
``PYTHONDONTWRITEBYTECODE``.

``--server`` also runs every compile of each tree through a resident compile server of
that tree (``strep serve``, started once before the runs, its start-up time printed;
``strep.server``), interleaved with the in-process runs (``STREP_SERVER=0``); the server
rows' ``cpu`` is the client's plus the forked worker's (the server logs each worker's
``wait4`` CPU), their ``startup`` the wall time outside the stages (client start,
request, fork, exit).

``--ref TREE`` runs a second strep source tree (e.g. the main checkout, for a before /
after comparison) with ``PYTHONPATH=TREE``, interleaved run by run with this tree, so
both see the same machine load. The machine's load average is printed with the table.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
STAGES = ("load", "adapt", "ground", "reference", "optimize", "assemble", "write", "plots")
#: (task, variant, seed) of the generated cases; the bottle comes from examples/.
GENERATED = (("microwave_opening", 2, 3), ("table_wiping", 2, 3))


def _env(tree: Path) -> dict[str, str]:
    """The child's environment: ``PYTHONPATH=tree``; no ``STREP_DEBUG``, and no
    ``PYTHONDONTWRITEBYTECODE`` — with it (set in some sandboxes) every command compiles
    strep's modules from source again, 0.1-0.2 s CPU that an installed strep never pays
    (``prepare`` byte-compiles each tree first, as pip does for an install)."""
    drop = ("STREP_DEBUG", "PYTHONDONTWRITEBYTECODE", "STREP_CACHE", "STREP_CACHE_DIR")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env["PYTHONPATH"] = str(tree)
    return env


#: what pip's console script ``bin/strep`` runs (the tree is chosen by PYTHONPATH)
CONSOLE_SCRIPT = (
    "import sys\nfrom strep.cli import main\nif __name__ == '__main__':\n    sys.exit(main())\n"
)


@functools.cache
def _console_script() -> Path:
    script = Path(tempfile.mkdtemp(prefix="strep-bench-bin-")) / "strep"
    script.write_text(CONSOLE_SCRIPT)
    return script


def _strep(tree: Path) -> list[str]:
    """The ``strep`` console script of ``tree``: a file named ``strep`` with pip's
    template, so the command runs exactly as installed (e.g. its fast exit); ``-P``: no
    script directory on sys.path, so PYTHONPATH=tree decides which strep runs."""
    return [sys.executable, "-P", str(_console_script())]


def _timed(
    cmd: list[str], env: dict[str, str]
) -> tuple[subprocess.CompletedProcess[str], float, float]:
    """(process, wall s, CPU s of the child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return proc, wall, cpu


def prepare(work: Path, trees: list[tuple[str, Path]]) -> list[tuple[str, dict[str, Path], Path]]:
    """(label, skill_dir per tree, clean deploy scene) per task; generated once, and the
    skill acquired by each tree's own ``strep acquire`` (skill files of one version may
    not load in another)."""
    from strep.world import generate_case

    for _, tree in trees:  # byte-compiled like an installed package (see _env)
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "strep")], check=True)
    cases: list[tuple[str, dict[str, Path], Path]] = []
    example = REPO / "examples" / "bottle_placement"
    specs: list[tuple[str, Path]] = [("bottle_placement (bundled)", example)]
    for task, variant, seed in GENERATED:
        case = work / f"case_{task}_v{variant}_s{seed}"
        if not (case / "truth.json").is_file():
            generate_case(task, case, variant=variant, demo=0, seed=seed)
        specs.append((f"{task} (v{variant}, seed {seed})", case))
    for label, case in specs:
        name = label.split()[0]
        skills: dict[str, Path] = {}
        for tree_name, tree in trees:
            skill = work / f"skill_{tree_name}_{name}"
            if not (skill / "skill.yaml").is_file():
                cmd = [
                    *_strep(tree),
                    "acquire",
                    str(case / "source"),
                    "-o",
                    str(skill),
                    "--name",
                    name,
                ]
                proc = subprocess.run(
                    [*cmd, "--force"], capture_output=True, text=True, env=_env(tree)
                )
                if proc.returncode != 0:
                    raise SystemExit(f"{tree}: strep acquire failed: {proc.stderr[-2000:]}")
            skills[tree_name] = skill
        scene = work / f"scene_{name}"
        if scene.exists():
            shutil.rmtree(scene)
        shutil.copytree(case / "deploy", scene, ignore=shutil.ignore_patterns("deployment.yaml"))
        cases.append((label, skills, scene))
    return cases


class Server:
    """A ``strep serve`` of one tree on a socket in the work directory."""

    def __init__(self, tree: Path, work: Path, name: str) -> None:
        self.sock = work / f"{name}.sock"
        self.log_path = work / f"{name}.serve.log"
        self.log = self.log_path.open("w")
        t0 = time.perf_counter()
        self.proc = subprocess.Popen(
            [*_strep(tree), "serve", "--socket", str(self.sock)],
            env=_env(tree),
            stdout=subprocess.DEVNULL,
            stderr=self.log,
        )
        while "listening at" not in self.log_path.read_text():
            if self.proc.poll() is not None:
                raise SystemExit(f"{tree}: strep serve failed: {self.log_path.read_text()}")
            time.sleep(0.05)
        self.ready_s = time.perf_counter() - t0

    def last_worker_cpu(self) -> float:
        """CPU seconds of the last worker that ended (``strep.server`` logs them)."""
        lines = [x for x in self.log_path.read_text().splitlines() if "(cpu " in x]
        return float(lines[-1].rsplit("(cpu ", 1)[1].split()[0])

    def stop(self) -> None:
        self.proc.send_signal(2)
        self.proc.wait(timeout=60)
        self.log.close()


def compile_pair(
    tree: Path, skill: Path, scene: Path, tmp: Path, server: Server | None = None
) -> list[dict[str, float]]:
    """A first compile (adapt inside) then a recompile; one row of seconds each; through
    ``server`` when given, else in-process (``STREP_SERVER=0``)."""
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    work_scene = tmp / "scene"
    shutil.copytree(scene, work_scene)
    out = tmp / "out"
    env = _env(tree)
    # a cache of its own per pair: the first compile starts cold, the recompile may read
    # what the first one stored (strep.cache), as a user's recompile does
    env["STREP_CACHE_DIR"] = str(tmp / "cache")
    if server is None:
        env["STREP_SERVER"] = "0"
    else:
        env["STREP_SERVER_SOCKET"] = str(server.sock)
    rows = []
    for _ in ("first", "recompile"):
        cmd = [*_strep(tree), "compile", str(skill), str(work_scene), "-o", str(out), "--json"]
        if server is not None:
            cmd.append("--server")
        proc, wall, cpu = _timed(cmd, env)
        if server is not None and proc.returncode == 0:
            cpu += server.last_worker_cpu()
        if proc.returncode != 0:
            raise SystemExit(
                f"{tree}: strep compile failed ({proc.returncode}): {proc.stderr[-2000:]}"
            )
        summary = json.loads(proc.stdout)
        timings, cpu_timings = summary["timings"], summary.get("cpu_timings") or {}
        row = {"wall": wall, "cpu": cpu, **{s: float(timings.get(s, 0.0)) for s in STAGES}}
        row.update({f"cpu_{s}": float(cpu_timings.get(s, 0.0)) for s in STAGES})
        row["startup"] = wall - sum(row[s] for s in STAGES)
        row["published"] = wall - row["plots"]
        rows.append(row)
    return rows


def process_start(tree: Path) -> dict[str, float]:
    env = _env(tree)
    _, bare, _ = _timed([sys.executable, "-c", "pass"], env)
    proc, cli, _ = _timed([*_strep(tree), "--version"], env)
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: strep --version failed: {proc.stderr[-500:]}")
    return {"python": bare, "cli": cli}


def _median(rows: list[dict[str, float]], key: str) -> float:
    return statistics.median(r[key] for r in rows)


def print_table(
    results: dict[str, Any], trees: list[tuple[str, Path]], variants: list[str]
) -> None:
    load = os.getloadavg()
    print(f"\nload average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on {os.cpu_count()} CPUs")
    seen = results.get("load") or []
    if seen:
        print(
            f"1-min load average at the start of each round: {', '.join(f'{x:.1f}' for x in seen)}"
        )
    for name, _ in trees:
        st = results["start"][name]
        print(
            f"process start ({name}): python -c pass {_median(st, 'python'):.3f} s, "
            f"strep --version {_median(st, 'cli'):.3f} s (medians)"
        )
    wall_cols = ("published", "plots", "wall", "cpu", "startup", *STAGES[:-1])
    cpu_cols = ("cpu", *(f"cpu_{s}" for s in STAGES))
    for title, cols in (("wall seconds", wall_cols), ("CPU seconds per stage", cpu_cols)):
        print(f"\n{title}\n\n| tree | task | compile | " + " | ".join(cols) + " |")
        print("| --- | --- | --- | " + " | ".join("---" for _ in cols) + " |")
        for name in variants:
            for label, per_kind in results["runs"][name].items():
                for kind, rows in per_kind.items():
                    vals = " | ".join(f"{_median(rows, c):.2f}" for c in cols)
                    print(f"| {name} | {label} | {kind} | {vals} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--ref", type=Path, default=None, help="another strep tree to compare")
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--tasks", type=int, default=3, help="the first N tasks only")
    ap.add_argument("--server", action="store_true", help="also through a compile server")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="strep-bench-compile-"))
    work.mkdir(parents=True, exist_ok=True)
    trees = [("this", REPO)] + ([("ref", args.ref.resolve())] if args.ref else [])
    cases = prepare(work, trees)[: args.tasks]
    servers = {n: Server(t, work, n) for n, t in trees} if args.server else {}
    for n, srv in servers.items():
        print(f"compile server of {n}: ready in {srv.ready_s:.2f} s (wall)")
    variants: list[tuple[str, Path, Server | None]] = [(n, t, None) for n, t in trees]
    variants += [(f"{n}+server", t, servers[n]) for n, t in trees if n in servers]
    try:
        results = _run_all(args.repeat, work, trees, variants, cases)
    finally:
        for srv in servers.values():
            srv.stop()
    print(f"work dir: {work}; medians of {args.repeat} runs, seconds")
    print_table(results, trees, [v[0] for v in variants])
    (work / "bench_compile.json").write_text(json.dumps(results, indent=1))


def _run_all(
    repeat: int,
    work: Path,
    trees: list[tuple[str, Path]],
    variants: list[tuple[str, Path, Server | None]],
    cases: list[tuple[str, dict[str, Path], Path]],
) -> dict[str, Any]:
    """``repeat`` rounds; in each, process start per tree, then every variant's pairs."""
    results: dict[str, Any] = {
        "start": {n: [] for n, _ in trees},
        "runs": {
            v: {label: {"first": [], "recompile": []} for label, _, _ in cases}
            for v, _, _ in variants
        },
        "load": [],
    }
    for _ in range(repeat):
        results["load"].append(os.getloadavg()[0])
        for name, tree in trees:
            results["start"][name].append(process_start(tree))
        for vname, tree, server in variants:  # interleaved: all see the same load
            tree_name = vname.removesuffix("+server")
            for label, skills, scene in cases:
                first, again = compile_pair(
                    tree, skills[tree_name], scene, work / f"run_{tree_name}", server
                )
                results["runs"][vname][label]["first"].append(first)
                results["runs"][vname][label]["recompile"].append(again)
    return results


if __name__ == "__main__":
    main()
