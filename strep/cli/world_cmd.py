"""``strep world``: generate one synthetic-world case (source and deployment scenes, truth).

A thin layer over :func:`strep.world.generate_case`; the world modules (open3d, scipy)
are imported inside the command body so ``strep --help`` stays fast. Bad arguments
(unknown task, reuse of another task, variant out of range) exit 2 with one message.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def register(app: typer.Typer) -> None:
    """Add ``world`` to ``app``."""
    app.command("world")(world)


def world(
    task: Annotated[
        str,
        typer.Argument(
            help="apple_placement | bottle_placement | bar_tapping | drawer_matching | "
            "microwave_opening | table_wiping, or a new task (docs/world.md)"
        ),
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="Case directory to write.")],
    variant: Annotated[
        int, typer.Option(help="0 = deployment reset to the source; 1..5 = moved and rotated.")
    ] = 0,
    demo: Annotated[int, typer.Option(help="Which of the five demonstrations (0..4).")] = 0,
    seed: Annotated[
        int, typer.Option(help="Seed of every noise draw (same seed, same bytes).")
    ] = 0,
    reuse: Annotated[
        str | None,
        typer.Option(help="Instruction-conditioned reuse: lemon | second_mark | relaxed."),
    ] = None,
    clean: Annotated[
        bool, typer.Option("--clean", help="No sensor, tracker or cue noise (for debugging).")
    ] = False,
    tracker: Annotated[
        str,
        typer.Option(
            "--tracker",
            help="Tracker profile: dense (object, background, hand tracks) | object-only "
            "(queries in the object mask only) | metric (metric depth, small noise).",
        ),
    ] = "dense",
    depth_model: Annotated[
        str | None,
        typer.Option(
            "--depth-model",
            help="Tracker depth error: scale | affine | inverse-affine | drift (randomised "
            "magnitude; default: the original 5-10 % scale, shift and drift).",
        ),
    ] = None,
    camera: Annotated[
        str,
        typer.Option(
            help="default = the fixed mount; random = a mount per scene sampled by seed "
            "(azimuth, elevation, distance; checked to see the objects)."
        ),
    ] = "default",
    poses: Annotated[
        str,
        typer.Option(
            help="fixed = the task's variants; random = source and deployment layouts "
            "drawn by seed from the task's whole range."
        ),
    ] = "fixed",
    video: Annotated[
        bool,
        typer.Option(
            "--video",
            help="Also render the whole demonstration video: source/frames (every frame), "
            "source/depth_frames, source/video.mp4 (about 0.2 s CPU per frame).",
        ),
    ] = False,
    flow: Annotated[
        str,
        typer.Option(
            help="synthetic: flow.npz from the scripted tracker error model; tracked: from "
            "the classical tracker run on the rendered video (implies --video)."
        ),
    ] = "synthetic",
    robot: Annotated[
        str | None,
        typer.Option(
            "--robot",
            help="Robot the case is for (name or description file): the world is scaled by "
            "its world_scale, its free objects by its world_object_scale, and the "
            "deployment layout moved within its IK reach (docs/robots.md).",
        ),
    ] = None,
) -> None:
    """Generate a synthetic case: OUTPUT/source, OUTPUT/deploy and OUTPUT/truth.json."""
    from strep.world import WorldNoise, generate_case, world_noise

    case = generate_case(
        task,
        output,
        variant=variant,
        demo=demo,
        seed=seed,
        reuse=reuse,
        noise=WorldNoise.clean() if clean else world_noise(tracker, depth_model),
        camera=camera,
        poses=poses,
        video=video,
        flow=flow,
        robot=robot,
    )
    t = case.truth
    typer.echo(
        f"{task}: {t.n_frames} frames at {t.fps:g} fps, phases "
        + ", ".join(f"{p.name} {p.frames}" for p in t.phases)
        + (f", flow tracked ({t.flow['n_tracks']} tracks)" if flow == "tracked" else "")
        + f"\n  source: {case.source}\n  deploy: {case.deploy}\n  truth:  {case.truth_path}"
    )
