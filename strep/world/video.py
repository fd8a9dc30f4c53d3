"""The whole demonstration video of a source scene: every frame's RGB (with the hand) and depth.

What a user holding an RGB-D recording (or a generated video plus a video-depth model)
would have: ``frames/NNNNNN.png`` (8-bit RGB, every frame, ``000000.png`` = ``rgb.png``),
``depth_frames/NNNNNN.png`` (16-bit depth in units of the camera's ``depth_scale``, the
same D435-like sensor model as ``depth.png``, ``000000.png`` = ``depth.png``) and
``video.mp4`` (OpenCV's ``mp4v`` writer at the demonstration's fps). Frame ``t`` shows the
manipulated body at ``T_world_body[t]`` and the hand at ``T_world_hand[t]`` where it is
present (never at frame 0, the real source image). RGB gets the scene's sensor noise, depth
its dropouts and noise, each frame from its own seeded generator, so the files are
deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from strep.scene import Camera
from strep.world.bodies import Body
from strep.world.render import Frame, render, sensor_depth, to_uint8

#: Folder names inside the source scene.
FRAMES_DIR = "frames"
DEPTH_DIR = "depth_frames"
VIDEO_FILE = "video.mp4"


@dataclass(frozen=True)
class Video:
    """The rendered video: ``rgb`` (T, H, W, 3) uint8, ``depth`` (T, H, W) float32 metres
    quantised like the written PNGs (0 = no reading), ``fps``."""

    rgb: np.ndarray
    depth: np.ndarray
    fps: float


def quantise_depth(depth_m: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(uint16 units, float32 metres) of a depth image, as ``write_scene`` stores it."""
    units = np.clip(np.round(np.nan_to_num(depth_m, nan=0.0) / camera.depth_scale), 0, 65535)
    u16 = units.astype(np.uint16)
    return u16, u16.astype(np.float32) * np.float32(camera.depth_scale)


def render_video(
    camera: Camera,
    bodies: list[Body],
    poses0: list[np.ndarray],
    manipulated: int,
    T_world_body: np.ndarray,
    hand: Body,
    T_world_hand: np.ndarray,
    hand_present: np.ndarray,
    frame0: Frame,
    rgb0: np.ndarray,
    depth0: np.ndarray,
    fps: float,
    rng_for: Callable[[int], np.random.Generator],
    *,
    rgb_sigma: float,
    depth_sigma_at_1m: float,
    depth_noise: bool,
    progress: Callable[[int, int], None] | None = None,
) -> Video:
    """Render every frame of the demonstration (see the module docstring).

    ``poses0`` are the frame-0 body poses (T_world_body each); body ``manipulated``
    follows ``T_world_body`` (N, 4, 4). Frame 0 is ``rgb0`` / ``depth0`` (the source
    image). ``rng_for(t)`` is frame ``t``'s noise generator. ``progress(t, N)`` is called
    after each frame.
    """
    N = int(T_world_body.shape[0])
    H, W = camera.height, camera.width
    rgb = np.empty((N, H, W, 3), np.uint8)
    depth = np.empty((N, H, W), np.float32)
    rgb[0] = rgb0
    depth[0] = quantise_depth(depth0, camera)[1]
    static = tuple(i for i in range(len(poses0)) if i != manipulated)
    for t in range(1, N):
        poses = list(poses0)
        poses[manipulated] = T_world_body[t]
        if hand_present[t]:
            f = render(
                camera, [*bodies, hand], [*poses, T_world_hand[t]], reuse=frame0, static=static
            )
        else:
            f = render(camera, bodies, poses, reuse=frame0, static=static)
        rng = rng_for(t)
        depth[t] = quantise_depth(
            sensor_depth(f, rng, sigma_at_1m=depth_sigma_at_1m, enabled=depth_noise), camera
        )[1]
        rgb[t] = to_uint8(f.rgb, rng, sigma=rgb_sigma)
        if progress is not None:
            progress(t, N)
    return Video(rgb=rgb, depth=depth, fps=float(fps))


def write_video(scene_dir: Path, video: Video, camera: Camera, *, mp4: bool = True) -> None:
    """Write ``frames/``, ``depth_frames/`` and (``mp4``) ``video.mp4`` into ``scene_dir``.

    Existing keyframes in ``frames/`` are overwritten by the full video's frames.
    """
    import cv2
    from PIL import Image

    fdir, ddir = scene_dir / FRAMES_DIR, scene_dir / DEPTH_DIR
    fdir.mkdir(parents=True, exist_ok=True)
    ddir.mkdir(parents=True, exist_ok=True)
    for t in range(video.rgb.shape[0]):
        Image.fromarray(video.rgb[t]).save(fdir / f"{t:06d}.png", compress_level=3)
        units = quantise_depth(video.depth[t], camera)[0]
        Image.fromarray(units).save(ddir / f"{t:06d}.png", compress_level=3)
    if not mp4:
        return
    H, W = video.rgb.shape[1:3]
    writer = cv2.VideoWriter(
        str(scene_dir / VIDEO_FILE),
        cv2.VideoWriter_fourcc(*"mp4v"),  # type: ignore[attr-defined]
        float(video.fps),
        (W, H),
    )
    if not writer.isOpened():  # pragma: no cover - depends on the OpenCV build
        raise RuntimeError("OpenCV cannot open an mp4v video writer")
    try:
        for t in range(video.rgb.shape[0]):
            writer.write(cv2.cvtColor(video.rgb[t], cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
