"""generate_case: one synthetic-world case (source scene, deployment scene, truth).

Layout of ``out_dir``::

    source/   rgb.png depth.png camera.yaml instruction.txt flow.npz frames/NNNNNN.png
              vlm/source.json
    deploy/   rgb.png depth.png camera.yaml instruction.txt vlm/deploy.json vlm/grasps.json
    truth.json

Determinism: the source scene depends on (seed, task, demo) only and the deployment
scene on (seed, task, variant, reuse) only, so one acquired skill meets five
deployments; the same arguments give byte-identical files (PNGs without timestamps,
npz members with a fixed zip date).
"""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from strep.errors import StrepInputError
from strep.fileio import replace_dir
from strep.scene import Camera, write_scene
from strep.world.bodies import Body
from strep.world.flow import FlowNoise, synthesize_flow, tracker_noise
from strep.world.motion import min_jerk
from strep.world.oracle import Pointer, deploy_reply, grasp_reply, source_reply
from strep.world.render import Frame, default_camera, render, sensor_depth, to_uint8
from strep.world.tasks import ALL_TASK_DEFS, NEW_TASK_DEFS, TASK_DEFS, Demo, Layout, Task
from strep.world.tasks.base import hand_body
from strep.world.truth import (
    BodyTruth,
    GraspTruth,
    PhaseTruth,
    PrimitiveTruth,
    SceneTruth,
    WorldTruth,
    matrices,
    pose,
)

#: The six task names, in the paper's order.
TASKS: tuple[str, ...] = tuple(TASK_DEFS)
#: The tasks beyond the paper's (docs/world.md "New tasks").
NEW_TASKS: tuple[str, ...] = tuple(NEW_TASK_DEFS)
#: Every task ``generate_case`` accepts (the order fixes each task's seed stream).
ALL_TASKS: tuple[str, ...] = TASKS + NEW_TASKS
REUSES: dict[str, str] = {
    "lemon": "apple_placement",
    "second_mark": "table_wiping",
    "relaxed": "bottle_placement",
}
N_VARIANTS = 6
N_DEMOS = 5
N_KEYFRAMES = 8
#: Where a case's flow.npz comes from (``generate_case(flow=...)``).
FLOW_SOURCES = ("synthetic", "tracked")
#: ``camera``: the fixed default mount, or one sampled per scene (strep.world.cameras)
CAMERAS = ("default", "random")
#: ``poses``: the task's fixed variants, or layouts sampled from its whole range
POSES = ("fixed", "random")


@dataclass(frozen=True)
class WorldNoise:
    """Every noise level of the world; ``WorldNoise.clean()`` switches all of them off."""

    depth: bool = True
    depth_sigma_at_1m: float = 0.0015
    rgb_sigma: float = 0.004
    cue_pixel_sigma: float = 1.5
    tremor: float = 1.0
    flow: FlowNoise = field(default_factory=FlowNoise)
    #: the oracle VLM's error level, a name of :data:`strep.world.vlm_errors.VLM_LEVELS`
    vlm: str = "exact"

    @classmethod
    def clean(cls) -> WorldNoise:
        return cls(
            depth=False,
            depth_sigma_at_1m=0.0,
            rgb_sigma=0.0,
            cue_pixel_sigma=0.0,
            tremor=0.0,
            flow=FlowNoise.clean(),
        )


def world_noise(tracker: str = "dense", depth_model: str | None = None) -> WorldNoise:
    """The default world noise with a tracker profile and depth error model (strep.world.flow).

    Raises ``StrepInputError`` naming the bad option.
    """
    try:
        return WorldNoise(flow=tracker_noise(tracker, depth_model))
    except ValueError as exc:
        raise StrepInputError(f"--tracker/--depth-model: {exc}") from None


@dataclass(frozen=True)
class WorldCase:
    """Paths of a generated case and its ground truth."""

    root: Path
    source: Path
    deploy: Path
    truth_path: Path
    truth: WorldTruth


def _rng(*key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in key]))


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed with a fixed member date, so equal arrays give equal bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asanyarray(arr), allow_pickle=False)
            zf.writestr(info, member.getvalue())
    path.write_bytes(buf.getvalue())


def _write_json(path: Path, data: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


def toward_camera(camera: Camera, layout: Layout) -> np.ndarray:
    """World unit vector from the manipulated body's origin to the camera centre."""
    d = camera.T_wc[:3, 3] - layout.poses[layout.manipulated][:3, 3]
    return d / np.linalg.norm(d)


def _hand_track(demo: Demo, T_body_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hand poses (N, 4, 4): reaching in along the approach, holding, withdrawing."""
    N = demo.n_frames
    g, r = demo.grasp_frame, demo.release_frame
    T = np.stack([demo.T_world_body[t] @ T_body_tcp for t in range(N)])
    back = np.zeros(N)
    if g > 1:
        s = min_jerk((np.arange(g + 1) - 1) / max(g - 1, 1))
        back[: g + 1] = 0.32 * (1.0 - s)
    if r < N - 1:
        back[r:] = 0.28 * min_jerk((np.arange(r, N) - r) / max(N - 1 - r, 1))
    up = np.array([0.0, 0.0, 1.0])
    for t in range(N):
        z = T[t, :3, 2]
        T[t, :3, 3] += -z * back[t] + up * 0.5 * back[t]
    present = np.ones(N, bool)
    present[0] = False  # frame 0 is the real source image: no hand yet
    return T, present


def _render_scene(
    camera: Camera, layout: Layout, rng: np.random.Generator, noise: WorldNoise
) -> tuple[Frame, np.ndarray, np.ndarray]:
    frame = render(camera, layout.bodies, layout.pose_list())
    depth = sensor_depth(frame, rng, sigma_at_1m=noise.depth_sigma_at_1m, enabled=noise.depth)
    rgb = to_uint8(frame.rgb, rng, sigma=noise.rgb_sigma)
    return frame, rgb, depth


def _visible_centroid(frame: Frame, index: int) -> tuple[np.ndarray, int]:
    m = frame.label == index
    if m.sum() == 0:
        raise RuntimeError("the manipulated object is not visible")
    return frame.points[m].mean(axis=0), int(m.sum())


def _bodies_truth(bodies: list[Body]) -> dict[str, BodyTruth]:
    return {
        b.name: BodyTruth(
            name=b.name,
            label=b.label,
            parts=[
                PrimitiveTruth(
                    name=p.name,
                    shape=p.shape,
                    size=[float(x) for x in p.size],
                    pose=pose(p.T_body_part),
                    rgb=[round(float(x), 4) for x in p.texture.mean_color],
                )
                for p in b.parts
            ],
        )
        for b in bodies
    }


def _scene_truth(layout: Layout, frame: Frame, T_obj0: np.ndarray) -> SceneTruth:
    c, n = _visible_centroid(frame, layout.index(layout.manipulated))
    return SceneTruth(
        instruction=layout.instruction,
        manipulated=layout.manipulated,
        target=layout.target,
        distractors=list(layout.distractors),
        poses={name: pose(T) for name, T in layout.poses.items()},
        object_frame=pose(T_obj0),
        visible_centroid=[round(float(x), 9) for x in c],
        visible_pixels=n,
        target_geometry=layout.target_geometry,
        success=layout.success,
    )


def _tracked_flow(sdir: Path, video: Any, reply: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """flow.npz arrays from the classical tracker on the rendered video (seeded in the
    segment of the oracle reply's manipulated box, as ``strep track`` does) and its info."""
    from strep.scene import load_scene
    from strep.track.io import DepthSequence
    from strep.track.pipeline import object_mask, report, track_frames

    scene = load_scene(sdir)
    cue = reply.grounding.manipulated
    mask = object_mask(scene, cue.box, cue.point)
    depth = DepthSequence(len(video.depth), lambda t: video.depth[t], True, "depth_frames")
    flow, tracks = track_frames(video.rgb, mask, depth, scene.camera, video.fps)
    rep = report(flow, tracks, "frames", "depth_frames")
    arrays = {
        "uv": flow.uv,
        "points": flow.points,
        "visible": flow.visible,
        "fps": np.float64(flow.fps),
        "metric": np.bool_(flow.metric),
    }
    info = {
        "source": "tracked",
        "tracker": "lk",
        "metric": True,
        "n_tracks": int(flow.n_tracks),
        "object_seeds": int(tracks.on_object.sum()),
        "on_object": "".join("o" if o else "b" for o in tracks.on_object),
        "object_visible_fraction": round(rep.object_visible_fraction, 6),
        "object_kept_fraction": round(rep.object_kept_fraction, 6),
    }
    return arrays, info


def _camera(
    spec: Task, layout: Layout, mode: str, rng: np.random.Generator, axes: dict, key: str
) -> Camera:
    """The default camera, or a sampled one that sees ``layout`` (recorded in ``axes``)."""
    if mode != "random":
        return default_camera()
    from strep.world.cameras import sample_camera

    camera, mount, tries = sample_camera(spec, layout, rng)
    axes[key] = {**asdict(mount), "tries": tries}
    return camera


def _fit_reach(
    spec: Task,
    tid: int,
    variant: int,
    demo: int,
    seed: int,
    reuse: str | None,
    noise: WorldNoise,
    robot: str,
    axes: dict,
) -> Task:
    """The task with its deployment layout moved towards the base until the robot's IK
    reaches the task's TCP poses there (:func:`strep.world.reach.nominal_tcp_poses`: the
    good grasp and the retained motion); the move is recorded in ``axes``; exit 2 if
    ``MAX_SHIFT_M`` does not do it."""
    from strep.optimize.robot import load_robot
    from strep.world.reach import (
        MAX_SHIFT_M,
        SHIFT_STEP_M,
        first_unreachable,
        nominal_tcp_poses,
        world_scale,
    )

    model, s = load_robot(robot), world_scale(robot)
    if model.nq < 6:  # which poses a 5-joint arm meets depends on the orientation policy:
        return spec  # compile judges that and says why (docs/robots.md)
    cam = default_camera()
    p0 = spec.layout(variant, reuse=reuse, deploy=True)
    p = p0.poses[p0.manipulated][:2, 3]
    u = p / max(float(np.linalg.norm(p)), 1e-9)
    first = None
    for k in range(round(MAX_SHIFT_M / SHIFT_STEP_M) + 1):
        dxy = -k * SHIFT_STEP_M * u
        cand = spec if k == 0 else spec.with_configs({variant: spec.shifted_config(variant, dxy)})
        src = cand.layout(0)
        run = cand.demo(src, demo, _rng(seed, tid, 1, demo), tremor=noise.tremor)
        dep = cand.layout(variant, reuse=reuse, deploy=True)
        grasp = cand.grasps(dep, toward_camera(cam, dep))[0]
        poses = nominal_tcp_poses(cand, src, run, dep, grasp)
        poses[:, :3, 3] *= s  # the world is scaled about the base afterwards
        why = first_unreachable(model, poses)
        if why is None:
            if k:
                axes["reach_shift_m"] = [round(float(v) * s, 4) for v in dxy]
            return cand
        first = first or why
    raise StrepInputError(
        f"{spec.name} for {robot}: out of the arm's reach in the deployment scene: {first}; "
        f"moving the layout up to {MAX_SHIFT_M:.2f} m towards the base does not reach it"
    )


def check_args(
    task: str,
    variant: int,
    demo: int,
    reuse: str | None,
    camera: str = "default",
    poses: str = "fixed",
) -> Task:
    """The task definition, or a StrepInputError naming the bad argument."""
    if camera not in CAMERAS:
        raise StrepInputError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERAS)}")
    if poses not in POSES:
        raise StrepInputError(f"unknown poses {poses!r}; choose one of {', '.join(POSES)}")
    if task not in ALL_TASK_DEFS:
        raise StrepInputError(f"unknown task {task!r}; choose one of {', '.join(ALL_TASKS)}")
    if not 0 <= variant < N_VARIANTS:
        raise StrepInputError(f"variant must be 0..{N_VARIANTS - 1}, got {variant}")
    if not 0 <= demo < N_DEMOS:
        raise StrepInputError(f"demo must be 0..{N_DEMOS - 1}, got {demo}")
    if reuse is not None:
        if reuse not in REUSES:
            raise StrepInputError(f"unknown reuse {reuse!r}; choose one of {', '.join(REUSES)}")
        if REUSES[reuse] != task:
            raise StrepInputError(f"reuse {reuse!r} belongs to task {REUSES[reuse]}, not {task}")
    return ALL_TASK_DEFS[task]


def _case_spec(
    task: str,
    variant: int,
    demo: int,
    reuse: str | None,
    camera: str,
    poses: str,
    flow: str,
    robot: str | None,
) -> Task:
    """The checked task definition, its free objects scaled for ``robot`` (when given)."""
    spec = check_args(task, variant, demo, reuse, camera, poses)
    if robot is not None:
        from strep.world.jaws import object_scale, with_object_scale

        spec = with_object_scale(spec, object_scale(robot))
    if flow not in FLOW_SOURCES:
        raise StrepInputError(f"unknown flow {flow!r}; choose one of {', '.join(FLOW_SOURCES)}")
    return spec


def generate_case(
    task: str,
    out_dir: Path,
    *,
    variant: int = 0,
    demo: int = 0,
    seed: int = 0,
    reuse: str | None = None,
    noise: WorldNoise | None = None,
    camera: str = "default",
    poses: str = "fixed",
    video: bool = False,
    flow: str = "synthetic",
    robot: str | None = None,
) -> WorldCase:
    """Generate one case of ``task`` into ``out_dir`` (see the module docstring).

    ``robot``: a robot name or description file: the case is scaled by its
    ``world_scale`` and its task bodies checked to be within its reach
    (:mod:`strep.world.reach`); None = the Panda's world, unchanged.

    ``camera="random"``: the source and the deployment scene are each filmed from a mount
    sampled by seed (:func:`strep.world.cameras.sample_camera`), the source's from
    (seed, task), the deployment's from (seed, task, variant, reuse). ``poses="random"``:
    the source layout is drawn from the task's whole range by (seed, task) and deployment
    variants 1..5 by (seed, task, variant) instead of the fixed variants (variant 0 still
    resets to the source layout).

    ``video``: also render the whole demonstration video (``strep.world.video``: every
    frame's RGB and depth, ``video.mp4``). ``flow``: ``synthetic`` (the scripted tracker
    error model of ``strep.world.flow``) or ``tracked`` (the classical tracker of
    ``strep.track`` run on the rendered video and lifted through its depth; implies
    ``video``).

    The case is built in a temporary sibling directory and moved into place when complete,
    replacing an existing ``out_dir`` (a failure leaves the old one untouched).
    """
    spec = _case_spec(task, variant, demo, reuse, camera, poses, flow, robot)
    noise = noise if noise is not None else WorldNoise()
    final = Path(out_dir)
    if final.exists() and not final.is_dir():
        raise StrepInputError(f"{final}: exists and is not a directory")
    final.parent.mkdir(parents=True, exist_ok=True)
    out = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        truth = _generate(
            spec,
            task,
            out,
            variant=variant,
            demo=demo,
            seed=seed,
            reuse=reuse,
            noise=noise,
            camera_mode=camera,
            poses=poses,
            video=video or flow == "tracked",
            flow=flow,
            robot=robot,
        )
        if robot is not None:
            from strep.world.reach import fit_case_to_robot

            fit_case_to_robot(out, truth, robot)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    os.chmod(out, 0o755)  # mkdtemp makes it private
    replace_dir(out, final)  # the old case goes only once the new one is complete
    return WorldCase(
        root=final,
        source=final / "source",
        deploy=final / "deploy",
        truth_path=final / "truth.json",
        truth=truth,
    )


@dataclass(frozen=True)
class _CaseId:
    """What names one case: its task (and that task's index in ``ALL_TASKS``), seed, demo,
    deployment variant and reuse; every noise stream of the case is keyed by these."""

    task: str
    tid: int
    seed: int
    demo: int
    variant: int
    reuse: str | None

    @property
    def rid(self) -> int:
        """0 without reuse, else 1 + the reuse's index in ``REUSES``."""
        return 0 if self.reuse is None else 1 + list(REUSES).index(self.reuse)

    def rng(self, *key: int) -> np.random.Generator:
        """The generator of stream ``key`` of this case: ``_rng(seed, tid, *key)``."""
        return _rng(self.seed, self.tid, *key)


@dataclass(frozen=True)
class _Source:
    """The source scene as rendered and written: what the deployment and the truth use.

    ``T_body_obj`` (4, 4) the object frame (visible centroid, body axes) in the body
    frame; ``traj`` (N, 4, 4) the object frame's world trajectory; ``reply`` the oracle
    VLM's exact source reply.
    """

    layout: Layout
    camera: Camera
    demo: Demo
    hand: Body
    frame0: Frame
    rgb0: np.ndarray
    depth0: np.ndarray
    T_body_obj: np.ndarray
    traj: np.ndarray
    reply: Any
    sdir: Path

    @property
    def mi(self) -> int:
        """Index of the manipulated body in the source layout's body list."""
        return self.layout.index(self.layout.manipulated)


@dataclass(frozen=True)
class _Deploy:
    """The deployment scene as rendered and written, with the oracle's exact replies.

    ``T_obj`` (4, 4) the object frame in the world; ``grasps`` the task's grasp specs of
    the deployment layout (body frame).
    """

    layout: Layout
    camera: Camera
    frame: Frame
    T_obj: np.ndarray
    reply: Any
    grasp_reply: Any
    grasps: list
    ddir: Path


def _configure(
    spec: Task, case: _CaseId, poses: str, noise: WorldNoise, robot: str | None, axes: dict
) -> Task:
    """The task with its sampled layouts (``poses="random"``) and fitted to the robot's
    reach (``robot``), both recorded in ``axes``."""
    if poses == "random":
        cfg_src = spec.sample_config(case.rng(10))
        cfg_dep = cfg_src if case.variant == 0 else spec.sample_config(case.rng(11, case.variant))
        spec = spec.with_configs({0: cfg_src, case.variant: cfg_dep})
        axes["configs"] = {"source": list(cfg_src), "deploy": list(cfg_dep)}
    if robot is not None:
        spec = _fit_reach(
            spec,
            case.tid,
            case.variant,
            case.demo,
            case.seed,
            case.reuse,
            noise,
            robot,
            axes,
        )
    return spec


def _generate(
    spec: Task,
    task: str,
    out: Path,
    *,
    variant: int,
    demo: int,
    seed: int,
    reuse: str | None,
    noise: WorldNoise,
    camera_mode: str = "default",
    poses: str = "fixed",
    video: bool = False,
    flow: str = "synthetic",
    robot: str | None = None,
) -> WorldTruth:
    """Write source/, deploy/ and truth.json into ``out``; return the truth."""
    case = _CaseId(task, ALL_TASKS.index(task), seed, demo, variant, reuse)
    axes: dict = {"camera": camera_mode, "poses": poses}
    spec = _configure(spec, case, poses, noise, robot, axes)
    src = _render_source(spec, case, out, noise, camera_mode, video, axes)
    flow_info = _write_source_flow(src, spec, case, noise, video, flow)
    dep = _render_deploy(spec, case, out, src, noise, camera_mode, axes)
    vlm_log = _imperfect_vlm(src, dep, case, noise)
    truth = _world_truth(spec, case, src, dep, noise, vlm_log, flow_info, axes)
    _write_json(out / "truth.json", truth.model_dump(mode="json"))
    return truth


def _render_source(
    spec: Task,
    case: _CaseId,
    out: Path,
    noise: WorldNoise,
    camera_mode: str,
    video: bool,
    axes: dict,
) -> _Source:
    """Script the demonstration, render and write the source scene (its keyframes unless
    the whole ``video`` follows) and the oracle's source reply."""
    src = spec.layout(0)
    camera = _camera(spec, src, camera_mode, case.rng(7), axes, "source_mount")
    mi = src.index(src.manipulated)
    demo_run = spec.demo(src, case.demo, case.rng(1, case.demo), tremor=noise.tremor)
    grasps_src = spec.grasps(src, toward_camera(camera, src))
    T_body_tcp = grasps_src[0].T_body_tcp
    T_hand, present = _hand_track(demo_run, T_body_tcp)
    demo_run.T_world_hand, demo_run.hand_present = T_hand, present
    frame0, rgb0, depth0 = _render_scene(camera, src, case.rng(2, case.demo), noise)
    c0, _ = _visible_centroid(frame0, mi)
    T_wb0 = demo_run.T_world_body[0]
    T_body_obj = np.linalg.inv(T_wb0) @ np.block(
        [[np.eye(3), c0[:, None]], [np.zeros((1, 3)), 1.0]]
    )
    traj = demo_run.T_world_body @ T_body_obj

    sdir = out / "source"
    write_scene(sdir, rgb0, depth0, camera, instruction=src.instruction)
    hand = hand_body()
    (sdir / "frames").mkdir(parents=True, exist_ok=True)
    if not video:  # the whole video overwrites the keyframes
        _write_keyframes(sdir, camera, src, demo_run, hand, frame0)
    pointer = Pointer(camera, frame0, case.rng(4, case.demo), noise.cue_pixel_sigma)
    reply = source_reply(spec, src, demo_run, pointer)
    _write_json(sdir / "vlm" / "source.json", reply.model_dump(mode="json", exclude_none=True))
    return _Source(
        layout=src,
        camera=camera,
        demo=demo_run,
        hand=hand,
        frame0=frame0,
        rgb0=rgb0,
        depth0=depth0,
        T_body_obj=T_body_obj,
        traj=traj,
        reply=reply,
        sdir=sdir,
    )


def _write_keyframes(
    sdir: Path, camera: Camera, src: Layout, demo_run: Demo, hand: Body, frame0: Frame
) -> None:
    """``N_KEYFRAMES`` frames of the demonstration (noise-free RGB) into ``sdir/frames``."""
    from PIL import Image

    mi = src.index(src.manipulated)
    keys = np.unique(np.round(np.linspace(0, demo_run.n_frames - 1, N_KEYFRAMES)).astype(int))
    for t in keys:
        if t == 0:  # the video's first frame is the source image itself
            shutil.copyfile(sdir / "rgb.png", sdir / "frames" / f"{t:06d}.png")
            continue
        key_poses = src.pose_list()
        key_poses[mi] = demo_run.T_world_body[t]
        static = tuple(i for i in range(len(key_poses)) if i != mi)
        f = render(
            camera,
            [*src.bodies, hand],
            [*key_poses, demo_run.T_world_hand[t]],
            reuse=frame0,
            static=static,
        )
        img = to_uint8(f.rgb)
        Image.fromarray(img).save(sdir / "frames" / f"{t:06d}.png", compress_level=3)


def _write_source_flow(
    src: _Source, spec: Task, case: _CaseId, noise: WorldNoise, video: bool, flow: str
) -> dict[str, Any]:
    """Render the whole ``video`` (when asked) and write ``flow.npz``: synthetic or tracked
    on that video (``flow``); returns how the flow was made (for truth.json)."""
    s, run = src, src.demo
    rendered = None
    if video:
        from strep.world.video import render_video, write_video

        rendered = render_video(
            s.camera,
            s.layout.bodies,
            s.layout.pose_list(),
            s.mi,
            run.T_world_body,
            s.hand,
            run.T_world_hand,
            run.hand_present,
            s.frame0,
            s.rgb0,
            s.depth0,
            spec.fps,
            lambda t: case.rng(20, case.demo, t),
            rgb_sigma=noise.rgb_sigma,
            depth_sigma_at_1m=noise.depth_sigma_at_1m,
            depth_noise=noise.depth,
        )
        write_video(s.sdir, rendered, s.camera)
    if flow == "tracked":
        assert rendered is not None
        arrays, flow_info = _tracked_flow(s.sdir, rendered, s.reply)
    else:
        arrays, flow_info = synthesize_flow(
            s.camera,
            s.layout.bodies,
            s.layout.pose_list(),
            s.frame0,
            s.mi,
            run.T_world_body,
            run.T_world_hand,
            run.hand_present,
            s.hand,
            run.grasp_frame,
            spec.fps,
            case.rng(3, case.demo),
            noise.flow,
        )
    save_npz(s.sdir / "flow.npz", arrays)
    return flow_info


def _render_deploy(
    spec: Task,
    case: _CaseId,
    out: Path,
    src: _Source,
    noise: WorldNoise,
    camera_mode: str,
    axes: dict,
) -> _Deploy:
    """Render and write the deployment scene and the oracle's deploy and grasp replies."""
    dep = spec.layout(case.variant, reuse=case.reuse, deploy=True)
    di = dep.index(dep.manipulated)
    r_cam = case.rng(8, case.variant, case.rid)
    camera_d = _camera(spec, dep, camera_mode, r_cam, axes, "deploy_mount")
    r_dep = case.rng(5, case.variant, case.rid)
    frame_d, rgb_d, depth_d = _render_scene(camera_d, dep, r_dep, noise)
    if dep.manipulated == src.layout.manipulated:
        T_obj_d = dep.poses[dep.manipulated] @ src.T_body_obj
    else:  # another object: its own visible centroid, world axes
        cd, _ = _visible_centroid(frame_d, di)
        T_obj_d = np.eye(4)
        T_obj_d[:3, 3] = cd
    ddir = out / "deploy"
    write_scene(ddir, rgb_d, depth_d, camera_d, instruction=dep.instruction)
    r_cue = case.rng(6, case.variant, case.rid)
    pointer_d = Pointer(camera_d, frame_d, r_cue, noise.cue_pixel_sigma)
    dreply = deploy_reply(spec, dep, pointer_d, case.reuse)
    _write_json(ddir / "vlm" / "deploy.json", dreply.model_dump(mode="json", exclude_none=True))
    specs_d = spec.grasps(dep, toward_camera(camera_d, dep))
    greply = grasp_reply(dep, specs_d, pointer_d)
    _write_json(ddir / "vlm" / "grasps.json", greply.model_dump(mode="json", exclude_none=True))
    return _Deploy(
        layout=dep,
        camera=camera_d,
        frame=frame_d,
        T_obj=T_obj_d,
        reply=dreply,
        grasp_reply=greply,
        grasps=specs_d,
        ddir=ddir,
    )


def _imperfect_vlm(src: _Source, dep: _Deploy, case: _CaseId, noise: WorldNoise) -> list[str]:
    """With an imperfect VLM (``noise.vlm`` other than "exact"): rewrite the three replies
    as it would give them; returns what changed in words (empty for the exact VLM)."""
    if noise.vlm == "exact":
        return []
    from strep.world.vlm_errors import VLM_LEVELS, perturb

    if noise.vlm not in VLM_LEVELS:
        raise StrepInputError(
            f"unknown VLM error level {noise.vlm!r}; choose one of {', '.join(VLM_LEVELS)}"
        )
    reply, dreply, greply, vlm_log = perturb(
        src.reply,
        dep.reply,
        dep.grasp_reply,
        VLM_LEVELS[noise.vlm],
        case.rng(12, case.demo, case.variant, case.rid),
        n_frames=src.demo.n_frames,
        image_size=(dep.camera.width, dep.camera.height),
        source_size=(src.camera.width, src.camera.height),
    )
    for path, r in (
        (src.sdir / "vlm" / "source.json", reply),
        (dep.ddir / "vlm" / "deploy.json", dreply),
        (dep.ddir / "vlm" / "grasps.json", greply),
    ):
        _write_json(path, r.model_dump(mode="json", exclude_none=True))
    return vlm_log


def _grasps_truth(T_world_body: np.ndarray, grasps: list) -> list[GraspTruth]:
    """The deployment grasps in the world (body pose ``T_world_body`` (4, 4))."""
    Td = T_world_body
    return [
        GraspTruth(
            index=i,
            quality=s.quality,
            anchor=[round(float(x), 9) for x in Td[:3, :3] @ s.anchor + Td[:3, 3]],
            tcp=pose(Td @ s.T_body_tcp),
            width=float(s.width),
            note=s.note,
        )
        for i, s in enumerate(grasps)
    ]


def _world_truth(
    spec: Task,
    case: _CaseId,
    src: _Source,
    dep: _Deploy,
    noise: WorldNoise,
    vlm_log: list[str],
    flow_info: dict[str, Any],
    axes: dict,
) -> WorldTruth:
    """The case's ground truth (truth.json)."""
    run, d = src.demo, dep.layout
    all_bodies = {b.name: b for b in [*src.layout.bodies, *d.bodies, src.hand]}
    return WorldTruth(
        task=case.task,
        geometry=spec.geometry,
        variant=case.variant,
        demo=case.demo,
        seed=case.seed,
        reuse=case.reuse,
        fps=spec.fps,
        n_frames=run.n_frames,
        phases=[PhaseTruth(name=n, frames=[a, b]) for n, a, b in run.phases],
        grasp_frame=run.grasp_frame,
        release_frame=run.release_frame,
        demo_params=(
            {**run.params, "vlm_level": noise.vlm, "vlm_errors": vlm_log}
            if noise.vlm != "exact"
            else run.params
        ),
        T_body_obj=pose(src.T_body_obj),
        trajectory=matrices(src.traj),
        body_trajectory=matrices(run.T_world_body),
        flow=flow_info,
        source=_scene_truth(src.layout, src.frame0, src.traj[0]),
        deploy=_scene_truth(d, dep.frame, dep.T_obj),
        grasps=_grasps_truth(d.poses[d.manipulated], dep.grasps),
        bodies=_bodies_truth(list(all_bodies.values())),
        axes=axes,
    )
