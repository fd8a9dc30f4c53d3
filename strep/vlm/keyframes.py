"""Keyframes of the generated video for the source prompt, labelled with their frame index.

The VLM must return phase windows in video frames, so every keyframe it sees carries its
frame index drawn in the top-left corner. Frames come from ``frames/*.png`` (file stem =
frame index, e.g. ``0042.png``) or ``video.mp4`` (read with OpenCV) in the source scene
directory (SPEC section 3). Images are RGB uint8 (H, W, 3) throughout.
"""

from __future__ import annotations

import base64
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from strep.errors import StrepInputError


@dataclass(frozen=True)
class Keyframe:
    """One video frame: its index in the video and its RGB image (H, W, 3) uint8."""

    index: int
    image: np.ndarray


def _frame_files(folder: Path) -> dict[int, Path]:
    files: dict[int, Path] = {}
    for path in sorted(folder.glob("*.png")):
        try:
            index = int(path.stem.split("_")[-1])
        except ValueError:
            raise StrepInputError(
                f"{path}: frame files must be named by their frame index (e.g. 0042.png)"
            ) from None
        files[index] = path
    return files


def video_frame_count(scene_dir: Path) -> int | None:
    """Number of frames of the scene's video (frames/ or video.mp4), None without a video."""
    folder = scene_dir / "frames"
    if folder.is_dir():
        files = _frame_files(folder)
        if files:
            return max(files) + 1
    video = scene_dir / "video.mp4"
    if video.is_file():
        import cv2

        cap = cv2.VideoCapture(str(video))
        try:
            if not cap.isOpened():
                raise StrepInputError(f"{video}: cannot open video")
            n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        finally:
            cap.release()
        return n if n > 0 else None
    return None


def sample_indices(frame_count: int, count: int) -> list[int]:
    """``count`` frame indices spread evenly over [0, frame_count - 1], first and last included."""
    if frame_count <= 0:
        return []
    count = max(1, min(count, frame_count))
    if count == 1:
        return [0]
    return sorted({round(i * (frame_count - 1) / (count - 1)) for i in range(count)})


def load_keyframes(scene_dir: str | Path, *, count: int = 8) -> list[Keyframe]:
    """Up to ``count`` keyframes spread over the scene's video; [] when it has no video."""
    root = Path(scene_dir)
    folder = root / "frames"
    if folder.is_dir() and (files := _frame_files(folder)):
        from strep.scene.io import read_image

        indices = sorted(files)
        chosen = [indices[i] for i in sample_indices(len(indices), count)]
        return [Keyframe(i, read_image(files[i], mode="RGB")) for i in chosen]
    video = root / "video.mp4"
    if video.is_file():
        return _video_keyframes(video, count)
    return []


def _video_keyframes(video: Path, count: int) -> list[Keyframe]:
    import cv2

    cap = cv2.VideoCapture(str(video))
    try:
        if not cap.isOpened():
            raise StrepInputError(f"{video}: cannot open video")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        frames = []
        for index in sample_indices(n, count):
            cap.set(cv2.CAP_PROP_POS_FRAMES, index)
            ok, bgr = cap.read()
            if not ok:
                raise StrepInputError(f"{video}: cannot read frame {index}")
            frames.append(Keyframe(index, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)))
        return frames
    finally:
        cap.release()


def label_frame(image: np.ndarray, index: int) -> np.ndarray:
    """A copy of ``image`` with ``frame <index>`` drawn in its top-left corner."""
    import cv2

    out = np.ascontiguousarray(image, dtype=np.uint8).copy()
    h = out.shape[0]
    scale = max(0.4, h / 480.0 * 0.8)
    thickness = max(1, round(scale * 2))
    text = f"frame {index}"
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)
    pad = max(2, th // 3)
    cv2.rectangle(out, (0, 0), (tw + 2 * pad, th + base + 2 * pad), (0, 0, 0), thickness=-1)
    cv2.putText(
        out,
        text,
        (pad, th + pad),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        (255, 255, 255),
        thickness,
        cv2.LINE_AA,
    )
    return out


def contact_sheet(frames: list[Keyframe], *, columns: int = 4, tile_width: int = 320) -> np.ndarray:
    """All keyframes, labelled, tiled row-major into one RGB image (tiles ``tile_width`` wide)."""
    import cv2

    if not frames:
        raise ValueError("contact_sheet needs at least one frame")
    h0, w0 = frames[0].image.shape[:2]
    tile_h = max(1, round(h0 * tile_width / w0))
    columns = max(1, min(columns, len(frames)))
    rows = -(-len(frames) // columns)
    sheet = np.zeros((rows * tile_h, columns * tile_width, 3), dtype=np.uint8)
    for i, frame in enumerate(frames):
        tile = cv2.resize(frame.image, (tile_width, tile_h), interpolation=cv2.INTER_AREA)
        tile = label_frame(tile, frame.index)
        r, c = divmod(i, columns)
        sheet[r * tile_h : (r + 1) * tile_h, c * tile_width : (c + 1) * tile_width] = tile
    return sheet


def png_bytes(image: np.ndarray) -> bytes:
    """PNG encoding of an RGB uint8 image."""
    import cv2

    ok, buf = cv2.imencode(
        ".png", cv2.cvtColor(np.asarray(image, dtype=np.uint8), cv2.COLOR_RGB2BGR)
    )
    if not ok:
        raise ValueError("cannot encode image as PNG")
    return bytes(buf)


def data_url(png: bytes) -> str:
    """A ``data:image/png;base64,...`` URL, as chat-completions APIs accept images."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
