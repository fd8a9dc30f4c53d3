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


TaskArg = Annotated[
    str,
    typer.Argument(
        help="apple_placement | bottle_placement | bar_tapping | drawer_matching | "
        "microwave_opening | table_wiping, or a new task (docs/world.md)"
    ),
]
OutputOpt = Annotated[Path, typer.Option("-o", "--output", help="Case directory to write.")]
VariantOpt = Annotated[
    int, typer.Option(help="0 = deployment reset to the source; 1..5 = moved and rotated.")
]
DemoOpt = Annotated[int, typer.Option(help="Which of the five demonstrations (0..4).")]
SeedOpt = Annotated[int, typer.Option(help="Seed of every noise draw (same seed, same bytes).")]
ReuseOpt = Annotated[
    str | None,
    typer.Option(help="Instruction-conditioned reuse: lemon | second_mark | relaxed."),
]
CleanOpt = Annotated[
    bool, typer.Option("--clean", help="No sensor, tracker or cue noise (for debugging).")
]
TrackerOpt = Annotated[
    str,
    typer.Option(
        "--tracker",
        help="Tracker profile: dense (object, background, hand tracks) | object-only "
        "(queries in the object mask only) | metric (metric depth, small noise).",
    ),
]
DepthModelOpt = Annotated[
    str | None,
    typer.Option(
        "--depth-model",
        help="Tracker depth error: scale | affine | inverse-affine | drift (randomised "
        "magnitude; default: the original 5-10 % scale, shift and drift).",
    ),
]
CameraOpt = Annotated[
    str,
    typer.Option(
        help="default = the fixed mount; random = a mount per scene sampled by seed "
        "(azimuth, elevation, distance; checked to see the objects)."
    ),
]
PosesOpt = Annotated[
    str,
    typer.Option(
        help="fixed = the task's variants; random = source and deployment layouts "
        "drawn by seed from the task's whole range."
    ),
]
VideoOpt = Annotated[
    bool,
    typer.Option(
        "--video",
        help="Also render the whole demonstration video: source/frames (every frame), "
        "source/depth_frames, source/video.mp4 (about 0.2 s CPU per frame).",
    ),
]
FlowOpt = Annotated[
    str,
    typer.Option(
        help="synthetic: flow.npz from the scripted tracker error model; tracked: from "
        "the classical tracker run on the rendered video (implies --video)."
    ),
]
RobotOpt = Annotated[
    str | None,
    typer.Option(
        "--robot",
        help="Robot the case is for (name or description file): the world is scaled by "
        "its world_scale, its free objects by its world_object_scale, and the "
        "deployment layout moved within its IK reach (docs/robots.md).",
    ),
]


def world(
    task: TaskArg,
    output: OutputOpt,
    variant: VariantOpt = 0,
    demo: DemoOpt = 0,
    seed: SeedOpt = 0,
    reuse: ReuseOpt = None,
    clean: CleanOpt = False,
    tracker: TrackerOpt = "dense",
    depth_model: DepthModelOpt = None,
    camera: CameraOpt = "default",
    poses: PosesOpt = "fixed",
    video: VideoOpt = False,
    flow: FlowOpt = "synthetic",
    robot: RobotOpt = None,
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
