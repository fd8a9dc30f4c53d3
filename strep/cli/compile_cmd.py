"""``strep compile``, ``strep demo`` and ``strep view`` (SPEC section 8).

``compile`` runs stage 3 (``strep.stages.compile.compile_skill``) with rich progress on
stderr and a summary table at the end (``--json``: a JSON summary on stdout instead);
``demo`` runs acquire + adapt + compile on the bundled bottle example; ``plot`` (re)draws
a compile output's ``plots/``; ``view`` replays a compiled plan on the robot in a
browser (viser). Heavy libraries are imported inside
the command bodies.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Annotated, Any

import typer

from strep.errors import PlanInfeasible, StrepInputError


def _console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


class _RichProgress:
    """Maps compile progress callbacks onto a rich status line (stderr)."""

    def __init__(self, console: Any) -> None:
        self.console = console
        self.status = console.status("compiling ...")
        self.stage = ""

    def __enter__(self) -> _RichProgress:
        self.status.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.status.__exit__(*exc)

    def __call__(self, kind: str, **info: Any) -> None:
        if kind == "stage":
            self.stage = str(info.get("name", ""))
            self.status.update(f"[bold]{self.stage}[/bold] ...")
            return
        parts = [f"{k}={_short(v)}" for k, v in info.items() if _scalar(v)]
        self.status.update(f"[bold]{self.stage}[/bold] {kind} " + " ".join(parts))


def _scalar(v: Any) -> bool:
    return isinstance(v, str | int | float | bool) or v is None


def _short(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _summary_table(console: Any, report: dict[str, Any]) -> None:
    from rich.table import Table

    table = Table(title=f"strep compile: {report['skill']} {report['skill_version']}")
    for col in ("grasp", "feasible", "cost", "iterations", "posedness", "why"):
        table.add_column(col, overflow="fold")
    for c in report["candidates"]:
        mark = "*" if c["index"] == report["chosen"] else ""
        cost = c.get("selection_cost")
        twin = f" p{c['proposal']}{'~' if c.get('flipped') else ''}" if "proposal" in c else ""
        why: list[str] = []
        sel = c.get("selection")
        if c["feasible"] and sel is not None:
            why.append(str(sel.get("verdict")))
        why += c["violations"]
        variant = c.get("variant")
        if variant is not None and variant.get("description"):
            why.append(f"variant: {variant['description']}")
        table.add_row(
            f"{c['index']}{mark}{twin}",
            "yes" if c["feasible"] else "no",
            "" if cost is None or cost == float("inf") else f"{cost:.4g}",
            "" if c.get("iterations") is None else str(c["iterations"]),
            _posedness(c.get("uncertainty"), sel),
            "; ".join(why)[:300],
        )
    console.print(table)
    lines = [f"status: {report['status']}   output: {report['out_dir']}"]
    if report.get("duration_s") is not None:
        lim = report["limits"] or {}
        lines.append(
            f"plan: {report['duration_s']:.2f} s, {report['samples']} samples; limits used: "
            f"position {lim.get('position_ratio', 0):.0%}, velocity "
            f"{lim.get('velocity_ratio', 0):.0%}, acceleration "
            f"{lim.get('acceleration_ratio', 0):.0%}"
        )
    for warning in report.get("warnings") or []:
        lines.append(f"warning (source motion): {warning}")
    err = report.get("retain_position_error_max_m")
    if err is not None:
        lines.append(f"retain_video tracking: max position error {err * 1000:.2f} mm")
    if report.get("timings"):
        lines.append("time: " + ", ".join(f"{k} {v:.2f} s" for k, v in report["timings"].items()))
    lines += [f"warning: {w}" for w in report.get("warnings") or []]
    for line in lines:
        console.print(line)


SkillDirArg = Annotated[Path, typer.Argument(help="Skill directory (with skill.yaml).")]
SceneDirArg = Annotated[Path, typer.Argument(help="Deployment scene directory.")]
OutDirOpt = Annotated[Path, typer.Option("-o", "--out", help="Output directory to write.")]
InstructionOpt = Annotated[
    str | None,
    typer.Option("-i", "--instruction", help="Deployment instruction (re-adapts when it differs)."),
]
RateOpt = Annotated[float, typer.Option("--rate", help="Control rate of the plan, Hz.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress, no table.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print a JSON summary on stdout.")]
ForceOpt = Annotated[
    bool,
    typer.Option(
        "--force", help="Replace OUT_DIR even if it is not a strep output or holds a good plan."
    ),
]
NoPlotsOpt = Annotated[
    bool,
    typer.Option(
        "--no-plots",
        help="Do not draw plots/ (drawn after the plan is published; later: strep plot OUT).",
    ),
]
NoTimingsOpt = Annotated[
    bool,
    typer.Option(
        "--no-timings", help="Leave wall-clock timings out of plan.json (bit-identical reruns)."
    ),
]
RobotOpt = Annotated[
    str,
    typer.Option(
        "--robot",
        help="Robot: a shipped name (panda, ur5, xarm7, so101) or a description YAML file.",
    ),
]
ServerOpt = Annotated[
    bool | None,
    typer.Option(
        "--server/--no-server",
        help="Run on the compile server (`strep serve`; error when none answers) or in this "
        "process. Default: the server when one answers, else this process.",
    ),
]


def compile_command(
    skill_dir: SkillDirArg,
    scene_dir: SceneDirArg,
    out_dir: OutDirOpt,
    instruction: InstructionOpt = None,
    rate: RateOpt = 100.0,
    quiet: QuietOpt = False,
    as_json: JsonOpt = False,
    force: ForceOpt = False,
    no_plots: NoPlotsOpt = False,
    no_timings: NoTimingsOpt = False,
    robot: RobotOpt = "panda",
    server: ServerOpt = None,
) -> None:
    """Stage 3: compile a skill for a deployment scene into a robot plan (runs adapt if needed)."""
    if server:  # the `strep` script's client (strep.cli.client) forwards before this
        raise StrepInputError(
            "--server: no compile server ran this command (start one with `strep serve`; "
            "only the installed `strep` command hands compiles to it)"
        )
    settings = _compile_settings(rate, robot, plots=not no_plots, timings=not no_timings)
    console = _console()
    report, error = _run_compile(
        skill_dir,
        scene_dir,
        out_dir,
        settings=settings,
        instruction=instruction,
        force=force,
        progress_console=None if quiet else console,
    )
    if as_json:
        sys.stdout.write(json.dumps(report, indent=2) + "\n")
    elif not quiet:
        _summary_table(console, report)
    if error is not None:
        raise error


def _compile_settings(rate: float, robot: str, *, plots: bool, timings: bool) -> Any:
    """The ``CompileSettings`` of ``strep compile``'s options; a bad ``--rate`` [Hz] or
    ``--robot`` is refused here, before any work (exit 2). Trims scipy's import first
    (:mod:`strep.cli.startup`)."""
    from strep.cli.startup import skip_scipy_doc_notes

    skip_scipy_doc_notes()
    from strep.plan.assemble import PlanSettings
    from strep.robots.description import load_description
    from strep.stages.compile import CompileSettings

    if not (0.0 < rate <= 10000.0):
        raise StrepInputError(f"--rate must be in (0, 10000] Hz, got {rate}")
    load_description(robot)
    return CompileSettings(
        plan=PlanSettings(rate_hz=rate),
        plots=plots,
        record_timings=timings,
        robot=robot,
    )


def _run_compile(
    skill_dir: Path,
    scene_dir: Path,
    out_dir: Path,
    *,
    settings: Any,
    instruction: str | None,
    force: bool,
    progress_console: Any | None,
) -> tuple[dict[str, Any], PlanInfeasible | None]:
    """``compile_skill`` with a rich status line on ``progress_console`` (None: none);
    returns the report's dict and, for an infeasible plan, the error to raise after the
    report is shown."""
    from strep.stages.compile import CompileInfeasible, compile_skill

    def run(progress: Any) -> tuple[dict[str, Any], PlanInfeasible | None]:
        try:
            result = compile_skill(
                skill_dir,
                scene_dir,
                out_dir,
                settings=settings,
                instruction=instruction,
                progress=progress,
                force=force,
            )
        except CompileInfeasible as exc:
            return exc.report.as_dict(), exc
        return result.as_dict(), None

    if progress_console is None:
        return run(None)
    with _RichProgress(progress_console) as progress:
        return run(progress)


def _posedness(unc: dict[str, Any] | None, sel: dict[str, Any] | None) -> str:
    """Opening / approach 1-sigma [deg], jaw margin [mm], risk, for the summary table."""
    if unc is None:
        return ""
    s = f"open {unc['opening_sigma_deg']:.0f} appr {unc['approach_sigma_deg']:.0f} deg"
    if unc.get("jaw_margin_m") is not None:
        s += f", jaws {unc['jaw_margin_m'] * 1000:.0f} mm"
    if sel is not None:
        s += f", risk {sel['risk']:.2f}"
    if unc.get("ill_posed"):
        s += ", ILL-POSED"
    return s


def demo_command(
    out_dir: Annotated[Path, typer.Option("-o", "--out", help="Directory to write.")] = Path(
        "demo_out"
    ),
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress, no table.")] = False,
) -> None:
    """Acquire, adapt and compile the bundled bottle example (no network)."""
    from strep.stages.compile import compile_skill

    console = _console()
    example = Path(__file__).resolve().parents[2] / "examples" / "bottle_placement"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="strep-demo-") as tmp:
        if (example / "source").is_dir() and (example / "deploy").is_dir():
            src_scene, dep_scene = example / "source", example / "deploy"
        else:
            from strep.world import generate_case

            if not quiet:
                console.print("examples/bottle_placement is absent: generating it with strep.world")
            generate_case("bottle_placement", Path(tmp) / "case", variant=1, demo=0, seed=0)
            src_scene, dep_scene = Path(tmp) / "case" / "source", Path(tmp) / "case" / "deploy"
        # compile reads the deployment scene and writes nothing into it (its binding goes
        # into the plan directory), so the example's scene is used in place
        skill_dir = out_dir / "skill"
        _acquire(src_scene, skill_dir)
        if not quiet:
            console.print(f"acquired skill -> {skill_dir}")
        if quiet:
            report = compile_skill(skill_dir, dep_scene, out_dir / "plan", force=True)
        else:
            with _RichProgress(console) as progress:
                report = compile_skill(
                    skill_dir, dep_scene, out_dir / "plan", progress=progress, force=True
                )
            _summary_table(console, report.as_dict())
            console.print(f"replay it: strep view {out_dir / 'plan'}")


def _acquire(source_scene: Path, skill_dir: Path) -> None:
    import importlib

    acquire_stage = importlib.import_module("strep.stages.acquire")
    if skill_dir.exists():
        shutil.rmtree(skill_dir)
    acquire_stage.acquire(source_scene, skill_dir, name="bottle_placement")


def plot_command(
    out_dir: Annotated[Path, typer.Argument(help="A compile output directory.")],
) -> None:
    """Draw (or redraw) OUT_DIR/plots/ from a compile output; prints how long it took."""
    import time

    from strep.plan.plots import render_plots

    if not (out_dir / "plan.json").is_file() or not (out_dir / "deployment.yaml").is_file():
        raise StrepInputError(f"{out_dir}: not a compile output (needs plan.json, deployment.yaml)")
    t0 = time.perf_counter()
    warnings = render_plots(out_dir)
    console = _console()
    for w in warnings:
        console.print(f"warning: {w}")
    console.print(f"plots: {out_dir / 'plots'} in {time.perf_counter() - t0:.2f} s")


def view_command(
    out_dir: Annotated[Path, typer.Argument(help="A compile output directory.")],
    host: Annotated[str, typer.Option("--host", help="Address to serve on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", help="Port to serve on.")] = 8080,
    speed: Annotated[float, typer.Option("--speed", help="Replay speed factor.")] = 1.0,
    scene: Annotated[
        Path | None,
        typer.Option("--scene", help="Deployment scene to show (default: plan.json's scene)."),
    ] = None,
    sim: Annotated[
        bool, typer.Option("--sim", help="Show the simulated execution (OUT_DIR/sim) beside it.")
    ] = False,
    start: Annotated[float, typer.Option("--start", help="Initial time on the slider, s.")] = 0.0,
    paused: Annotated[bool, typer.Option("--paused", help="Start with play off.")] = False,
) -> None:
    """Replay a compiled plan on the Panda in the browser (viser; Ctrl-C to stop)."""
    try:
        from strep.plan.viewer import serve
    except ImportError as exc:  # viser is an optional extra
        raise StrepInputError(
            f"strep view needs viser: pip install 'strep[view]' ({exc})"
        ) from None
    _console().print(f"serving the replay of {out_dir} on http://{host}:{port} (Ctrl-C to stop)")
    serve(
        out_dir,
        host=host,
        port=port,
        speed=speed,
        scene=scene,
        sim=sim,
        start_s=start,
        paused=paused,
    )


def register(app: typer.Typer) -> None:
    """Add ``compile``, ``demo``, ``plot`` and ``view`` to ``app``."""
    app.command("compile")(compile_command)
    app.command("demo")(demo_command)
    app.command("plot")(plot_command)
    app.command("view")(view_command)
