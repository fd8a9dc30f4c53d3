"""Where the start-up of ``strep compile`` goes: CPU seconds per import group, in order.

    .venv/bin/python benchmarks/bench_startup.py [--repeats 7] [--tree DIR]

In a fresh process per repeat, the modules a recompile needs are imported group by
group in the order the command meets them, each group's CPU seconds
(``time.process_time``) taken as the increase over the groups before it (a module
shared by two groups counts in the first). Also measured, each in fresh processes,
from outside (``getrusage``): the bare interpreter (``python -c pass``), the
interpreter's teardown after those imports (normal exit minus ``os._exit``), pydantic's
plugin scan (the entry points of every installed distribution) and the strep modules
compiled from source (``PYTHONDONTWRITEBYTECODE`` with no bytecode cache) against their
cached bytecode. After the imports, the Panda model a compile builds is timed step by
step (URDF parse, collision spheres, hand surface points, gripper hulls). A tree with
``strep.cli.startup`` gets its trims first, as ``strep compile`` does. Medians; CPU
seconds, so a loaded machine inflates them less than wall times (the load average is
printed).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: (label, modules), in the order a recompile imports them
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("typer + rich + pydantic (the CLI)", ("typer", "rich.console", "pydantic")),
    ("strep.cli", ("strep.cli",)),
    ("compile's start-up trim where the tree has it (imports numpy, scipy's base)", ("TRIM",)),
    ("numpy", ("numpy",)),
    ("scipy.sparse", ("scipy.sparse",)),
    ("scipy.spatial.transform", ("scipy.spatial.transform",)),
    ("scipy.interpolate (+ optimize, linalg, fft, special)", ("scipy.interpolate",)),
    ("pinocchio", ("pinocchio",)),
    ("ruamel.yaml", ("ruamel.yaml",)),
    (
        "strep compile-path modules",
        (
            "strep.stages.compile",
            "strep.skill.loader",
            "strep.optimize.select",
            "strep.plan.assemble",
            "strep.plan.outputs",
            "strep.grounding.occupancy",
        ),
    ),
    ("osqp (+ jinja2 unless the tree imports it without)", ("osqp",)),
)
#: Timed after the imports, each on its own: the robot model a compile builds (Panda).
ROBOT_STEPS = (
    ("robot: URDF parse + reduced model (load_robot)", "R = robot.load_robot('panda')"),
    ("robot: self-collision spheres (meshes read)", "collision.load_sphere_model(R)"),
    ("robot: hand surface points (scene term)", "scene_collision.surface_points(R)"),
    ("robot: open-gripper hulls (fit check)", "gripper_fit.gripper_hulls(R)"),
)

PROBE = """
import importlib, json, sys, time
groups, robot_steps = json.loads(sys.argv[1]), json.loads(sys.argv[2])
out = []
for label, mods in groups:
    c = time.process_time()
    if mods == ["TRIM"]:  # what `strep compile` does first, in trees that have it
        try:
            from strep.cli.startup import skip_scipy_doc_notes
            skip_scipy_doc_notes()  # imports numpy and scipy's base: counted here
        except ImportError:
            pass
        mods = []
    for m in mods:
        if m == "osqp":
            try:
                from strep.optimize.qp import import_osqp
                import_osqp()
            except ImportError:
                importlib.import_module(m)
        importlib.import_module(m)
    out.append(time.process_time() - c)
from strep.optimize import collision, gripper_fit, robot, scene_collision
env = dict(robot=robot, collision=collision, scene_collision=scene_collision)
env["gripper_fit"] = gripper_fit
for label, stmt in robot_steps:
    c = time.process_time()
    exec(stmt, env)
    out.append(time.process_time() - c)
print(json.dumps(out))
"""

ALL_MODULES = "import " + ", ".join(m for _, mods in GROUPS for m in mods if m != "TRIM")


def _env(tree: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(tree)
    env.update(extra)
    return env


def _child_cpu(cmd: list[str], env: dict[str, str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--tree", type=Path, default=REPO, help="the strep tree to measure")
    args = ap.parse_args()
    tree = args.tree.resolve()
    py = [sys.executable, "-P"]
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "strep")], check=True)
    env = _env(tree)
    groups = [[label, list(mods)] for label, mods in GROUPS]
    rows: list[list[float]] = []
    bare, normal, fast, scan, no_scan = [], [], [], [], []
    for _ in range(args.repeats):
        proc = subprocess.run(
            [*py, "-c", PROBE, json.dumps(groups), json.dumps(ROBOT_STEPS)],
            check=True,
            env=env,
            capture_output=True,
            text=True,
        )
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        bare.append(_child_cpu([*py, "-c", "pass"], env))
        normal.append(_child_cpu([*py, "-c", ALL_MODULES], env))
        fast.append(_child_cpu([*py, "-c", ALL_MODULES + "; import os; os._exit(0)"], env))
        model = "import pydantic; type('M', (pydantic.BaseModel,), {'__annotations__': {'x': int}})"
        scan.append(_child_cpu([*py, "-c", model], env))
        no_scan.append(_child_cpu([*py, "-c", model], _env(tree, PYDANTIC_DISABLE_PLUGINS="1")))
    # strep's modules from source: a copy of the tree without bytecode, not written
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "tree"
        shutil.copytree(tree / "strep", src / "strep", ignore=shutil.ignore_patterns("__pycache__"))
        strep_mods = "import " + ", ".join(GROUPS[-2][1][:-1])
        cold, warm = [], []
        for _ in range(args.repeats):
            cold.append(_child_cpu([*py, "-c", strep_mods], _env(src, PYTHONDONTWRITEBYTECODE="1")))
            warm.append(_child_cpu([*py, "-c", strep_mods], env))
    med = statistics.median
    load = os.getloadavg()
    print(
        f"tree {tree}; medians of {args.repeats}; CPU seconds; load average "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} CPUs\n"
    )
    print("| start-up part | CPU s |")
    print("| --- | --- |")
    print(f"| interpreter (`python -c pass`) | {med(bare):.3f} |")
    total = med(bare)
    for k, (label, _) in enumerate(GROUPS):
        v = med(r[k] for r in rows)
        total += v
        print(f"| {label} | {v:.3f} |")
    for k, (label, _) in enumerate(ROBOT_STEPS):
        print(f"| {label} | {med(r[len(GROUPS) + k] for r in rows):.3f} |")
    teardown = med(normal) - med(fast)
    print(f"| teardown after these imports (the fast exit skips it) | {teardown:.3f} |")
    print(f"| sum (imports + interpreter, without teardown and robot) | {total:.3f} |")
    print(
        f"\npydantic's plugin scan (first model, PYDANTIC_DISABLE_PLUGINS unset minus set): "
        f"{med(scan) - med(no_scan):.3f} s"
    )
    print(
        f"strep compile-path modules without bytecode cache (PYTHONDONTWRITEBYTECODE, "
        f"fresh copy) minus with it: {med(cold) - med(warm):.3f} s "
        f"({med(cold):.3f} against {med(warm):.3f}, third-party imports included)"
    )


if __name__ == "__main__":
    main()
