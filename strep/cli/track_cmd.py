"""``strep track``: a source scene's video (+ depth) -> ``SCENE/flow.npz`` (see docs/track.md).

Two ways in: the classical tracker (``--tracker lk``, the default: OpenCV Lucas-Kanade, no
weights) on the scene's video, or ``--from FORMAT FILE`` to import what a learned tracker
wrote (CoTracker / CoTracker3, SpatialTrackerV2, TAPIP3D). OpenCV and the tracker modules
are imported inside the command body.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from strep.motion.flow import Flow
    from strep.track.pipeline import TrackReport


def register(app: typer.Typer) -> None:
    """Add ``track`` to ``app``."""
    app.command("track")(track)


SceneArg = Annotated[Path, typer.Argument(help="Source scene directory (rgb, depth, camera).")]
VideoOpt = Annotated[
    Path | None,
    typer.Option(help="Video file or folder of frames (default SCENE/frames or video.mp4)."),
]
DepthOpt = Annotated[
    Path | None,
    typer.Option(
        help="Depth per frame: folder of 16-bit PNGs (metric), folder of .npy, or one "
        ".npy/.npz (T, H, W) array (default SCENE/depth_frames)."
    ),
]
FromOpt = Annotated[
    tuple[str, Path] | None,
    typer.Option(
        "--from",
        help="Import a learned tracker's output instead: FORMAT FILE, FORMAT one of "
        "cotracker, cotracker3, spatracker2, tapip3d.",
    ),
]
BoxOpt = Annotated[
    tuple[int, int, int, int] | None,
    typer.Option(help="Object box U0 V0 U1 V1 (default: vlm/source.json manipulated box)."),
]
FpsOpt = Annotated[float | None, typer.Option(help="Frame rate (default: the video's).")]
MetricOpt = Annotated[
    bool | None,
    typer.Option(
        "--metric/--no-metric",
        help="Whether the depth is metric and aligned to depth.png (default: 16-bit PNG "
        "depth is, float arrays and imported 3D tracks are not).",
    ),
]
InverseDepthOpt = Annotated[
    bool, typer.Option("--inverse-depth", help="The depth files hold inverse depth.")
]
TrackerOpt = Annotated[str, typer.Option(help="Tracker backend.")]
SegmenterOpt = Annotated[str, typer.Option(help="Object segmenter backend.")]
OutputOpt = Annotated[
    Path | None, typer.Option("-o", "--output", help="Flow file (default SCENE/flow.npz).")
]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace an existing flow file.")]


def track(
    scene: SceneArg,
    video: VideoOpt = None,
    depth: DepthOpt = None,
    from_: FromOpt = None,
    box: BoxOpt = None,
    fps: FpsOpt = None,
    metric: MetricOpt = None,
    inverse_depth: InverseDepthOpt = False,
    tracker: TrackerOpt = "lk",
    segmenter: SegmenterOpt = "box_depth",
    output: OutputOpt = None,
    force: ForceOpt = False,
) -> None:
    """Track the scene's video and write flow.npz (SPEC section 4)."""
    from rich.console import Console

    from strep.errors import StrepInputError
    from strep.motion.flow import save_flow

    console = Console(stderr=True)
    out = output if output is not None else scene / "flow.npz"
    if out.exists() and not force:
        raise StrepInputError(f"{out}: already exists; pass --force to replace it")
    if from_ is not None:
        flow = _import(scene, from_, depth, fps, metric, inverse_depth)
        save_flow(out, flow)
        vis = flow.visible
        typer.echo(
            f"{out}: {flow.n_tracks} tracks over {flow.n_frames} frames at {flow.fps:g} fps "
            f"imported from {from_[0]} ({from_[1]}); visible {vis.mean():.0%} of entries, "
            f"{vis[0].mean():.0%} at frame 0; metric: {str(flow.metric).lower()}"
        )
        return

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from strep.track.pipeline import track_scene

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    ) as bar:
        task = bar.add_task("tracking", total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done + 1, total=total)

        flow, rep = track_scene(
            scene,
            video=video,
            depth=depth,
            box=box,
            fps=fps,
            metric=metric,
            inverse_depth=inverse_depth,
            tracker=tracker,
            segmenter=segmenter,
            progress=progress,
        )
    save_flow(out, flow)
    typer.echo(_tracked_summary(out, rep))


def _tracked_summary(out: Path, rep: TrackReport) -> str:
    """The lines ``strep track`` prints for a tracked flow: tracks, visibility,
    re-acquisitions, hand-overs, whether metric, and the video and depth used."""
    return (
        f"{out}: {rep.n_tracks} tracks ({rep.object_tracks} seeded on the object) over "
        f"{rep.n_frames} frames at {rep.fps:g} fps; object tracks visible "
        f"{rep.object_visible_fraction:.0%} of frames, {rep.object_kept_fraction:.0%} at the "
        f"last frame; {int(rep.extra.get('reacquired', 0))} re-acquisitions; "
        + (
            f"{int(rep.extra['handed_over'])} tracks handed over to surfaces that appeared "
            f"later ({int(rep.extra.get('handover_rounds', 0))} rounds); "
            if rep.extra.get("handed_over")
            else ""
        )
        + f"metric: {str(rep.metric).lower()}\n  video: {rep.video}\n  depth: {rep.depth}"
    )


def _import(
    scene: Path,
    from_: tuple[str, Path],
    depth: Path | None,
    fps: float | None,
    metric: bool | None,
    inverse_depth: bool,
) -> Flow:
    from strep.errors import StrepInputError
    from strep.scene.io import SceneError, load_camera
    from strep.track.importers import get_importer
    from strep.track.io import read_depth
    from strep.track.pipeline import read_video_fps

    name, file = from_
    importer = get_importer(name)
    cam_path = scene / "camera.yaml"
    if not cam_path.is_file():
        raise StrepInputError(f"{cam_path}: missing")
    try:
        camera = load_camera(cam_path)
    except SceneError as exc:
        raise StrepInputError(str(exc)) from None
    seq = None
    if depth is not None:
        seq = read_depth(depth, camera, metric=metric, inverse=inverse_depth)
    elif (scene / "depth_frames").is_dir():
        seq = read_depth(scene / "depth_frames", camera, metric=metric, inverse=inverse_depth)
    rate = fps
    if rate is None and (scene / "video.mp4").is_file():
        rate = read_video_fps(scene / "video.mp4")
    return importer(file, camera, seq, rate, metric)
