"""Stage 1, ``strep acquire``: a source scene and its video -> a skill directory (SPEC 5).

Pipeline: the source prompt (first image, labelled keyframes, instruction) -> a validated
``SourceReply`` (phi^s and G^s) -> grounding of the manipulated object's frame T^s(0) and
the target Gamma_g^s -> rigid motion recovery tau^s from ``flow.npz`` -> the reply's phase
boundaries checked against tau^s (:mod:`strep.vlm.consistency`: a boundary the VLM put
mid-motion moves to the object's nearest rest, with a warning) -> the skill
directory: ``skill.yaml``, ``trajectory.npz`` (poses (N, 4, 4) world frame, fps and the
recovery's diagnostics) and ``source/`` (a copy of the source scene, with the reply used
in ``source/vlm/source.json``). The directory is built beside the target and renamed into
place only once it validates, so a failed acquire never leaves a broken skill behind or
destroys an existing one.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from strep.errors import StrepInputError
from strep.fileio import check_output_location, clean_stale_siblings, replace_dir
from strep.scene import Scene
from strep.skill.models import FORMAT_VERSION, Provenance, Skill, SourceRecord, SourceReply
from strep.vlm.session import (
    VLMOptions,
    ask,
    load_scene_input,
    now_iso,
    resolve_instruction,
    scene_png,
)

#: Keyframes shown to the VLM besides the first image.
DEFAULT_KEYFRAMES = 8
#: Files of a scene directory that are not part of the scene (never copied into source/).
_NOT_SCENE = ("deployment.yaml",)


@dataclass(frozen=True)
class AcquireResult:
    """What ``acquire`` made: the skill directory, the skill, the reply and the motion."""

    skill_dir: Path
    skill: Skill
    reply: SourceReply
    vlm_origin: str
    attempts: int
    n_frames: int
    mean_inliers: float
    bridged_frames: int
    warnings: list[str] = field(default_factory=list)


def skill_name(skill_dir: Path, name: str | None) -> str:
    """``name`` or the directory name made into a valid skill name (lower case, [a-z0-9_-])."""
    if name is not None:
        if re.fullmatch(r"[a-z0-9][a-z0-9_\-]*", name) is None:
            raise StrepInputError(
                f"--name {name!r}: a skill name is lower case letters, digits, '_' and '-', "
                "starting with a letter or digit"
            )
        return name
    slug = re.sub(r"[^a-z0-9_\-]+", "_", skill_dir.name.lower()).strip("_-")
    if not slug:
        raise StrepInputError(f"{skill_dir}: cannot make a skill name from it; pass --name")
    return slug


def _check_target(skill_dir: Path, scene_dir: Path, *, force: bool) -> None:
    out = skill_dir.resolve()
    src = scene_dir.resolve()
    if out == src or src in out.parents:
        raise StrepInputError(f"{skill_dir}: the skill directory cannot be inside the source scene")
    if out in src.parents:
        raise StrepInputError(f"{skill_dir}: the skill directory cannot contain the source scene")
    check_output_location(skill_dir, what="skill directory")
    if skill_dir.exists():
        if not skill_dir.is_dir():
            raise StrepInputError(f"{skill_dir}: exists and is not a directory")
        if any(skill_dir.iterdir()):
            if not (skill_dir / "skill.yaml").is_file():
                raise StrepInputError(
                    f"{skill_dir}: exists and is not a skill directory (no skill.yaml); "
                    "refusing to replace it, even with --force"
                )
            if not force:
                raise StrepInputError(f"{skill_dir}: already exists; pass --force to replace it")


def _video_name(scene_dir: Path) -> str | None:
    if (scene_dir / "video.mp4").is_file():
        return "video.mp4"
    if (scene_dir / "frames").is_dir():
        return "frames/"
    return None


def _copy_scene(scene_dir: Path, dest: Path) -> None:
    shutil.copytree(
        scene_dir,
        dest,
        ignore=lambda folder, names: [n for n in names if n in _NOT_SCENE or n.startswith(".")],
    )


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def acquire(
    source_scene: str | Path,
    skill_dir: str | Path,
    *,
    instruction: str | None = None,
    vlm: VLMOptions | None = None,
    name: str | None = None,
    force: bool = False,
    keyframes: int = DEFAULT_KEYFRAMES,
    contact: bool = False,
    depth_refine: bool = True,
) -> AcquireResult:
    """Acquire a skill from ``source_scene`` into ``skill_dir`` (see the module docstring).

    ``keyframes`` video frames go to the VLM after the scene image, labelled with their
    frame index: one image each, or tiled into one contact sheet with ``contact`` (for
    servers that take few images per request). ``depth_refine``: refine each frame's
    motion on the scene's per-frame depth (``SCENE/depth_frames``) when it has one.

    Raises ``StrepInputError`` (exit 2) for a missing or invalid input, reply or cue.
    """
    from strep.grounding import source_cache

    options = vlm if vlm is not None else VLMOptions()
    scene_dir = Path(source_scene)
    out = Path(skill_dir)
    _check_target(out, scene_dir, force=force)
    scene: Scene = load_scene_input(scene_dir, role="source")
    text = resolve_instruction(instruction, scene)
    flow = _load_source_flow(scene, scene_dir)
    asked = _ask_source(scene, scene_dir, text, flow, options, keyframes=keyframes, contact=contact)
    rec = _recover_source(scene, scene_dir, asked.reply, flow, keyframes, depth_refine)
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_siblings(out)  # what a killed acquire left beside the skill
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-{os.getpid()}-", dir=out.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; a skill is an ordinary folder
        _copy_scene(scene_dir, tmp / "source")
        _save_source_files(tmp, asked, rec)
        # the source side every adapt grounds, computed once (strep.grounding.source_cache)
        source_cache.prepare(tmp, scene, asked.reply.grounding.manipulated)
        skill = _make_skill(tmp, skill_name(out, name), text, scene_dir, asked, rec)
        _publish(skill, tmp, out, scene_dir, force=force)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return AcquireResult(
        skill_dir=out,
        skill=skill,
        reply=asked.reply,
        vlm_origin=asked.got.origin,
        attempts=asked.got.attempts,
        n_frames=flow.n_frames,
        mean_inliers=float(np.mean(rec.motion.inlier_count)),
        bridged_frames=int(np.count_nonzero(rec.motion.bridged)),
        warnings=rec.warnings,
    )


def _load_source_flow(scene: Scene, scene_dir: Path) -> Any:
    """The source video's flow (``strep.motion.flow.Flow``), checked against the video's
    frame count."""
    from strep.motion.flow import load_flow
    from strep.vlm.keyframes import video_frame_count

    if not scene.flow_path.is_file():
        raise StrepInputError(f"{scene.flow_path}: missing; a source scene needs the video's flow")
    flow = load_flow(scene.flow_path)
    n_frames = flow.n_frames
    n_video = video_frame_count(scene_dir)
    if n_video is not None and n_video != n_frames:
        raise StrepInputError(
            f"{scene_dir}: the video has {n_video} frames but flow.npz has {n_frames}; phase "
            "windows would not match the trajectory"
        )
    return flow


@dataclass(frozen=True)
class _Asked:
    """The source prompt, the VLM client it went to and the validated answer
    (``got.model`` is ``reply``)."""

    prompt: Any
    client: Any
    got: Any
    reply: SourceReply


def _ask_source(
    scene: Scene,
    scene_dir: Path,
    text: str,
    flow: Any,
    options: VLMOptions,
    *,
    keyframes: int,
    contact: bool,
) -> _Asked:
    """The source prompt with the scene image and ``keyframes`` labelled video frames (or
    one contact sheet of them), asked until the reply validates."""
    from strep.vlm.keyframes import contact_sheet, label_frame, load_keyframes, png_bytes
    from strep.vlm.prompts import render_source
    from strep.vlm.validation import ReplyContext

    n_frames = flow.n_frames
    # frame 0 is image 1 itself (rgb.png), so keyframes start after it
    frames = [f for f in load_keyframes(scene_dir, count=keyframes) if 0 < f.index < n_frames]
    prompt = render_source(
        instruction=text,
        image_size=(scene.camera.width, scene.camera.height),
        frame_count=n_frames,
        keyframes=[f.index for f in frames],
        fps=flow.fps,
        sheet=contact and bool(frames),
    )
    images = [scene_png(scene)]
    if contact and frames:
        images.append(png_bytes(contact_sheet(frames)))
    else:
        images += [png_bytes(label_frame(f.image, f.index)) for f in frames]
    client = options.client(scene_dir)
    ctx = ReplyContext(image_size=(scene.camera.width, scene.camera.height), frame_count=n_frames)
    got = ask(client, prompt, images, ctx, options=options, scene_dir=scene_dir)
    reply = got.model
    assert isinstance(reply, SourceReply)
    return _Asked(prompt, client, got, reply)


@dataclass(frozen=True)
class _Recovered:
    """What grounding and motion recovery made of the reply: the object frame, the target
    Gamma_g^s, the motion tau^s, the checked phases, the motion record and warnings."""

    obj: Any
    target: Any
    motion: Any
    phases: list[Any]
    motion_record: dict[str, Any]
    warnings: list[str]


def _recover_source(
    scene: Scene,
    scene_dir: Path,
    reply: SourceReply,
    flow: Any,
    keyframes: int,
    depth_refine: bool,
) -> _Recovered:
    """Ground T^s(0) and Gamma_g^s, recover tau^s from the flow and check the reply's phase
    boundaries against it (:mod:`strep.vlm.consistency`), with the motion's warnings."""
    from strep.grounding import ground_target, object_frame
    from strep.motion.diagnosis import motion_warnings, phase_rotation_axis, phase_tolerances
    from strep.motion.recovery import recover_object_motion
    from strep.optimize.settings import OptimizerSettings
    from strep.track.io import scene_depth_frames
    from strep.vlm.consistency import check_phase_windows, keyframe_interval

    n_frames = flow.n_frames
    obj = object_frame(scene, reply.grounding.manipulated)
    target = ground_target(scene, reply.geometry, reply.grounding.target)
    per_frame = scene_depth_frames(scene_dir, scene.camera, n_frames) if depth_refine else None
    motion = recover_object_motion(
        flow, obj.mask, scene.depth, scene.camera, obj.T_world_obj, depth_frames=per_frame
    )
    diagnosis = motion.diagnosis
    assert diagnosis is not None
    motion_record = diagnosis.record()
    windows = check_phase_windows(
        reply.phases,
        motion.T_world_obj,
        motion.fps,
        search_frames=keyframe_interval(n_frames, keyframes),
    )
    phases = windows.phases
    tol_pos, tol_rot = phase_tolerances(phases, OptimizerSettings())
    warnings = motion_warnings(
        motion_record,
        tol_pos_m=tol_pos,
        tol_rot_deg=tol_rot,
        rot_axis=phase_rotation_axis(phases),
    )
    warnings += windows.warnings
    hinge = _hinge_check(reply, target, motion.T_world_obj, obj, tol_pos)
    if hinge is not None and hinge.warning is not None:
        warnings.append(hinge.warning)
        if hinge.corrected:
            from dataclasses import replace

            target = replace(target, direction=hinge.direction)
    if windows.warnings:
        motion_record["vlm_checks"] = list(windows.warnings)
    return _Recovered(obj, target, motion, phases, motion_record, warnings)


def _save_source_files(tmp: Path, asked: _Asked, rec: _Recovered) -> None:
    """The reply into ``source/vlm/`` and ``trajectory.npz`` (tau^s (N, 4, 4) world frame,
    fps, the recovery's diagnostics, the object's points and contact offset)."""
    from strep.vlm.clients import save_reply

    motion, obj = rec.motion, rec.obj
    save_reply(tmp / "source", "source", asked.got.data)
    np.savez(
        tmp / "trajectory.npz",
        poses=np.asarray(motion.T_world_obj, dtype=np.float64),
        fps=np.float64(motion.fps),
        inlier_count=np.asarray(motion.inlier_count),
        residual_rms_m=np.asarray(motion.residual_rms_m, dtype=np.float64),
        bridged=np.asarray(motion.bridged, dtype=bool),
        depth_scale=np.float64(motion.depth_scale),
        depth_shift_m=np.float64(motion.depth_shift_m),
        n_object_tracks=np.int64(motion.n_object_tracks),
        points_obj=np.asarray(obj.points_obj, dtype=np.float32),
        contact_offset_m=np.float64(obj.contact_offset_m),
        **motion.diagnosis.npz_arrays(),
    )


def _make_skill(
    tmp: Path, name: str, text: str, scene_dir: Path, asked: _Asked, rec: _Recovered
) -> Skill:
    """The ``Skill`` of the directory ``tmp`` (its files hashed as they are now)."""
    from strep.geometry.target import matrix_to_pose
    from strep.skill import skill_dir_files

    reply = asked.reply
    return Skill(
        strep=FORMAT_VERSION,
        name=name,
        version="1.0.0",
        instruction=text,
        objects={
            "manipulated": reply.grounding.manipulated.label,
            "target": reply.grounding.target.label,
        },  # type: ignore[arg-type]
        geometry=reply.geometry,
        phases=rec.phases,
        source=SourceRecord(
            target=rec.target.to_model(),
            object_pose=matrix_to_pose(rec.obj.T_world_obj),
            files=skill_dir_files(tmp),
        ),
        provenance=Provenance(
            created=now_iso(),
            vlm=asked.client.model,
            prompts={asked.prompt.template: asked.prompt.sha256},
            video=_video_name(scene_dir),
            motion={**rec.motion_record, "warnings": rec.warnings},
        ),
    )


def _publish(skill: Skill, tmp: Path, out: Path, scene_dir: Path, *, force: bool) -> None:
    """Save ``skill.yaml`` into ``tmp``, validate the whole directory (hashes included) and
    rename it to ``out``, replacing an old skill there."""
    from strep.skill import load_skill, save_skill

    save_skill(skill, tmp / "skill.yaml")
    load_skill(tmp, strict=True)  # the whole directory, hashes included, before publishing
    _check_target(out, scene_dir, force=force)
    replace_dir(tmp, out)  # an old skill there is replaced, not lost


def _hinge_check(
    reply: SourceReply, target: Any, T_world_obj: np.ndarray, obj: Any, tol_pos: float
) -> Any:
    """An articulated skill's grounded axis against the axis the video's motion turns
    about (:func:`strep.motion.hinge_check.check_hinge`), or None when there is no axis."""
    from strep.motion.hinge_check import check_hinge
    from strep.skill.geometries import get as get_geometry

    direction = getattr(target, "direction", None)
    if direction is None or not get_geometry(reply.geometry).articulated:
        return None
    T0 = obj.T_world_obj
    points = np.asarray(obj.points_obj) @ T0[:3, :3].T + T0[:3, 3]
    return check_hinge(
        np.asarray(direction, float),
        np.asarray(T_world_obj),
        points,
        tol_pos_m=tol_pos,
        label=f"{reply.grounding.target.label!r} axis",
    )


def summary(result: AcquireResult) -> dict[str, Any]:
    """A short, printable account of an acquisition."""
    s = result.skill
    return {
        "skill": str(result.skill_dir),
        "name": s.name,
        "geometry": s.geometry,
        "objects": f"{s.objects.manipulated} -> {s.objects.target}",
        "phases": ", ".join(f"{p.name} {p.frames} {p.motion.value}" for p in s.phases),
        "frames": result.n_frames,
        "bridged frames": result.bridged_frames,
        "depth model": _depth_line(s.provenance.motion),
        **({"WARNING": " | ".join(result.warnings)} if result.warnings else {}),
        "vlm": f"{s.provenance.vlm} ({result.vlm_origin}, {result.attempts} attempt(s))",
    }


def _depth_line(motion: dict[str, Any] | None) -> str:
    if not motion:
        return "-"
    params = ", ".join(
        f"{k} {v:.4g} +- {motion['param_std'].get(k) or 0:.2g}"
        for k, v in motion["params"].items()
        if v is not None
    )
    bound = motion.get("bound_pos_max_m")
    rot = motion.get("bound_rot_max_deg")
    tail = "" if bound is None else f"; error bound {bound * 1000:.1f} mm, {rot:.1f} deg"
    return f"{motion['depth_model']} ({params}){tail}"
