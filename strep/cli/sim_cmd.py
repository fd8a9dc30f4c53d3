"""``strep sim PLAN CASE``: execute one compiled plan on the simulated Panda (docs/sim.md).

MuJoCo and the simulation modules are imported inside the command body, so
``strep --help`` never loads them.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add ``sim`` to ``app``."""
    app.command("sim")(sim)


def sim(
    plan: Annotated[Path, typer.Argument(help="compile output directory or its trajectory.npz")],
    case: Annotated[Path, typer.Argument(help="world case directory (with truth.json)")],
    out: Annotated[
        Path | None, typer.Option("-o", "--out", help="output directory (default PLAN/sim)")
    ] = None,
    speedup: Annotated[
        float, typer.Option(help="stream the plan this many times faster (stress test)", min=0.01)
    ] = 1.0,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="write plots/")] = True,
) -> None:
    """Execute PLAN in MuJoCo in CASE's deployment scene; print the physical and the
    kinematic outcome; write sim.json, sim.npz and plots."""
    from rich.console import Console

    from strep.errors import StrepInputError
    from strep.sim.outputs import write_sim_outputs
    from strep.sim.run import load_plan, run_sim
    from strep.world import load_truth

    console = Console(stderr=True)
    if not plan.exists():
        raise StrepInputError(
            f"{plan}: no such plan (a compile output directory or trajectory.npz)"
        )
    arrays = load_plan(plan)
    truth = load_truth(case)
    plan_dir = plan if plan.is_dir() else plan.parent
    dest = out if out is not None else plan_dir / "sim"

    def progress(i: int, n: int) -> None:
        if console.is_terminal:
            console.print(f"  simulated {i}/{n} samples", end="\r")
        elif i % max(1, n // 4 // 100 * 100) == 0:
            console.print(f"  simulated {i}/{n} samples")

    result = run_sim(arrays, truth, speedup=speedup, progress=progress, source=str(plan))
    command = "strep sim " + " ".join(sys.argv[2:])
    write_sim_outputs(dest, result, arrays, command=command.strip(), plots=plots)
    m = result.physical.metrics
    typer.echo(
        f"physical:  {'success' if result.physical.success else 'FAIL'}"
        + "".join(f"\n  - {r}" for r in result.physical.reasons)
    )
    typer.echo(
        f"kinematic: {'success' if result.kinematic.success else 'FAIL'}"
        + "".join(f"\n  - {r}" for r in result.kinematic.reasons)
    )
    typer.echo(
        f"tracking: TCP error max {m['tcp_error_max_m'] * 1000:.2f} mm, "
        f"rms {m['tcp_error_rms_m'] * 1000:.2f} mm; slip {m['slip_max_m'] * 1000:.1f} mm; "
        f"grip {m['grip_force_median_n']:.0f} N (median while held)"
    )
    if result.disagreement:
        typer.echo(
            "physics and kinematics disagree:" + "".join(f"\n  - {r}" for r in result.disagreement)
        )
    typer.echo(f"written: {dest}")
