"""Reading a video and a depth sequence for tracking; bad files raise StrepInputError.

Video: a folder of frames named by their index (``000000.png``, ``0001.jpg``, ...; every
index from 0, frame 0 = the scene's ``rgb.png``) or a video file OpenCV reads (mp4, avi,
mov, ...). Depth, one map per video frame, in the video's pixel grid:

- a folder of 16-bit PNGs named by frame index, in units of the camera's ``depth_scale``
  (an RGB-D recording, e.g. a RealSense bag exported aligned to colour): metric;
- a folder of ``.npy`` maps, or one ``.npy`` / ``.npz`` array (T, H, W) of floats (what
  video-depth models write, e.g. a ``depths`` array): metres at the model's own scale, not
  metric unless the user says so; with ``inverse`` the values are inverse depth
  (disparity-like, as relative depth models give) and depth is their reciprocal.

0, NaN and non-positive values mean "no reading". Maps of another size are resized to the
camera's with nearest-neighbour interpolation (so holes stay holes).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from strep.errors import StrepInputError
from strep.scene import Camera

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Array names a video-depth model's npz may use, in order of preference.
DEPTH_KEYS = ("depth", "depths", "disparity", "disp", "pred_depth", "arr_0")


def _indexed_files(folder: Path, suffixes: tuple[str, ...]) -> list[Path]:
    """Files of ``folder`` with these suffixes, ordered by the integer in their stem; the
    indices must run 0, 1, 2, ... (keyframe folders are not videos)."""
    files: dict[int, Path] = {}
    for p in folder.iterdir():
        if p.suffix.lower() not in suffixes:
            continue
        m = re.search(r"(\d+)$", p.stem)
        if m is None:
            raise StrepInputError(f"{p}: frame files must be named by their frame index")
        i = int(m.group(1))
        if i in files:
            raise StrepInputError(f"{p}: frame index {i} appears twice ({files[i].name})")
        files[i] = p
    if not files:
        raise StrepInputError(f"{folder}: no {'/'.join(suffixes)} frames")
    idx = sorted(files)
    if idx != list(range(len(idx))):
        missing = sorted(set(range(idx[-1] + 1)) - set(idx))
        raise StrepInputError(
            f"{folder}: frame indices must run 0..{idx[-1]} without gaps; missing "
            f"{missing[:5]}{'...' if len(missing) > 5 else ''} (a folder of keyframes is not a "
            "video)"
        )
    return [files[i] for i in idx]


def read_video(path: Path) -> tuple[np.ndarray, float | None]:
    """Frames (T, H, W, 3) uint8 RGB and the file's fps (None for a frame folder)."""
    path = Path(path)
    if path.is_dir():
        from strep.scene.io import read_image  # names the file; caps the size

        frames = [read_image(f, mode="RGB") for f in _indexed_files(path, IMAGE_SUFFIXES)]
        shapes = {fr.shape for fr in frames}
        if len(shapes) > 1:
            raise StrepInputError(f"{path}: frames differ in size: {sorted(shapes)}")
        return np.stack(frames), None
    if not path.is_file():
        raise StrepInputError(f"{path}: video not found")
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise StrepInputError(f"{path}: OpenCV cannot open this video")
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or None
        out = []
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    if not out:
        raise StrepInputError(f"{path}: no frame could be decoded")
    return np.stack(out), fps


@dataclass(frozen=True)
class DepthSequence:
    """Per-frame depth maps. ``frame(t)`` (H, W) float32 depth (0 = no reading) in the
    camera's pixel grid; ``metric``: metres aligned to the sensor (an RGB-D recording);
    ``origin``: where it came from (for messages)."""

    n_frames: int
    load: Callable[[int], np.ndarray]
    metric: bool
    origin: str

    def frame(self, t: int) -> np.ndarray:
        return self.load(t)


def _fit(depth: np.ndarray, camera: Camera, where: str, inverse: bool) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2:
        raise StrepInputError(f"{where}: a depth map must be 2-D (H, W), got shape {d.shape}")
    if not np.issubdtype(d.dtype, np.number):
        raise StrepInputError(f"{where}: depth must be numbers, got dtype {d.dtype}")
    d = np.nan_to_num(d.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    d[d < 0] = 0.0
    if inverse:
        d = np.where(d > 0, 1.0 / np.maximum(d, 1e-12), 0.0).astype(np.float32)
    if d.shape != (camera.height, camera.width):
        import cv2

        d = cv2.resize(d, (camera.width, camera.height), interpolation=cv2.INTER_NEAREST)
    return d


def _array_file(path: Path) -> tuple[np.ndarray, str]:
    from strep.fileio import read_npy, read_npz

    if path.suffix.lower() == ".npy":
        return read_npy(path, what="depth file"), "the .npy array"
    z = read_npz(path, what="depth file")
    keys = list(z)
    for k in DEPTH_KEYS:
        if k in keys:
            return z[k], f"array '{k}'"
    if len(keys) == 1:
        return z[keys[0]], f"array '{keys[0]}'"
    raise StrepInputError(
        f"{path}: no depth array: expected one of {', '.join(DEPTH_KEYS[:-1])} "
        f"(has: {', '.join(keys) or 'nothing'})"
    )


def read_depth(
    path: Path, camera: Camera, *, metric: bool | None = None, inverse: bool = False
) -> DepthSequence:
    """The depth sequence at ``path`` (see the module docstring).

    ``metric``: None = decide from the format (16-bit PNGs metric, float arrays not);
    True/False overrides it. ``inverse``: the values are inverse depth (never metric).
    """
    path = Path(path)
    if inverse and metric:
        raise StrepInputError(f"{path}: inverse depth cannot be metric")
    if path.is_dir():
        pngs = [p for p in path.iterdir() if p.suffix.lower() == ".png"]
        if pngs:
            files = _indexed_files(path, (".png",))

            def load_png(t: int) -> np.ndarray:
                from strep.scene.io import read_image

                raw = read_image(files[t])
                if raw.dtype not in (np.uint16, np.int32, np.uint32, np.int64):
                    raise StrepInputError(
                        f"{files[t]}: expected 16-bit depth in units of depth_scale, got "
                        f"{raw.dtype}"
                    )
                d = raw.astype(np.float32) * np.float32(camera.depth_scale)
                return _fit(d, camera, str(files[t]), inverse)

            return DepthSequence(
                len(files), load_png, bool(metric if metric is not None else not inverse), str(path)
            )
        files = _indexed_files(path, (".npy",))

        def load_npy(t: int) -> np.ndarray:
            from strep.fileio import read_npy

            arr = read_npy(files[t], what="depth frame")
            return _fit(arr, camera, str(files[t]), inverse)

        return DepthSequence(len(files), load_npy, bool(metric), str(path))
    if not path.is_file():
        raise StrepInputError(f"{path}: depth not found")
    arr, name = _array_file(path)
    if arr.ndim == 4 and arr.shape[1] == 1:  # (T, 1, H, W), as some models write
        arr = arr[:, 0]
    if arr.ndim != 3:
        raise StrepInputError(
            f"{path}: {name} must have shape (T, H, W) (one depth map per frame), got {arr.shape}"
        )
    data = arr

    def load_arr(t: int) -> np.ndarray:
        return _fit(data[t], camera, f"{path} {name} frame {t}", inverse)

    return DepthSequence(int(arr.shape[0]), load_arr, bool(metric), str(path))


def scene_depth_frames(
    scene_dir: Path, camera: Camera, n_frames: int
) -> Callable[[int], np.ndarray] | None:
    """Frame t's metric depth [m] of ``SCENE/depth_frames`` (16-bit PNGs), or None.

    What motion recovery refines each frame's motion on (``strep.motion.surface_refine``):
    an RGB-D recording's aligned depth, the world's rendered video. None when the folder
    is absent or holds no PNGs (a video-depth model's float maps are not metric: not used).
    A folder with another frame count than the flow is bad input.
    """
    d = Path(scene_dir) / "depth_frames"
    if not d.is_dir() or not any(p.suffix.lower() == ".png" for p in d.iterdir()):
        return None
    seq = read_depth(d, camera, metric=True)
    if seq.n_frames != n_frames:
        raise StrepInputError(
            f"{d}: {seq.n_frames} depth frames, but flow.npz has {n_frames}; the per-frame "
            "depth must be the video's (or remove the folder)"
        )
    return seq.frame
