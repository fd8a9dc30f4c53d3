"""Reading and writing scene directories (SPEC section 3).

A scene is ``rgb.png``, ``depth.png`` (uint16, units of ``depth_scale``, 0 = no
reading), ``camera.yaml`` and optionally ``instruction.txt``, ``vlm/*.json``,
``flow.npz`` and ``frames/*.png``. Depth is returned in metres, 0 where missing.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from strep.errors import StrepInputError
from strep.scene.camera import Camera

#: Largest image (pixels) strep reads: 4096 x 4096. Larger scenes would take minutes and
#: gigabytes in grounding before failing; downscale them (and camera.yaml's intrinsics).
MAX_PIXELS = 4096 * 4096


class SceneError(StrepInputError, ValueError):
    """A scene directory is missing a file or holds a malformed one (bad input, exit 2)."""


@dataclass(frozen=True)
class Scene:
    """One RGB-D observation. ``rgb`` (H, W, 3) uint8; ``depth`` (H, W) float32 metres."""

    path: Path
    rgb: np.ndarray
    depth: np.ndarray
    camera: Camera
    instruction: str | None

    @property
    def vlm_dir(self) -> Path:
        return self.path / "vlm"

    @property
    def flow_path(self) -> Path:
        return self.path / "flow.npz"


def load_camera(path: Path) -> Camera:
    """Read ``camera.yaml`` (SPEC section 3); raise :class:`SceneError` naming the file."""
    from ruamel.yaml import YAML, YAMLError

    from strep.skill.yamlio import MAX_FLOW_DEPTH, flow_depth

    text = read_text_input(path, what="camera file")
    depth, line, _ = flow_depth(text)
    if depth > MAX_FLOW_DEPTH:
        raise SceneError(
            f"{path}:{line}: nested {depth} levels deep; more than {MAX_FLOW_DEPTH} are refused"
        )
    try:
        data = YAML(typ="safe").load(text)
    except (YAMLError, RecursionError, ValueError, TypeError) as exc:
        raise SceneError(f"{path}: cannot read camera file: {exc}") from None
    if not isinstance(data, dict):
        raise SceneError(
            f"{path}: camera file must be a mapping (width, height, fx, ...), got "
            f"{type(data).__name__}"
        )
    try:
        return Camera.model_validate(data)
    except ValidationError as exc:
        msgs = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: "
            + str(e["msg"]).removeprefix("Value error, ")
            for e in exc.errors()
        )
        raise SceneError(f"{path}: invalid camera: {msgs}") from None


def read_image(
    path: Path, *, mode: str | None = None, size: tuple[int, int] | None = None
) -> np.ndarray:
    """Decode one image file (PNG, ...) as an array; the one image reader of strep's inputs.

    ``mode`` converts (e.g. "RGB"); ``size`` ``(width, height)`` is checked from the
    header before the pixels are decoded, and so is the cap of :data:`MAX_PIXELS`
    (PIL's own decompression-bomb limit included). Raises :class:`SceneError` naming the
    file for a missing, truncated, corrupt, oversize or wrongly sized image.
    """
    from PIL import Image  # here: a compile that reuses its scene results reads no image

    try:
        with Image.open(path) as im:
            w, h = im.size
            if w * h > MAX_PIXELS:
                raise SceneError(
                    f"{path}: image is {w}x{h} pixels; images above {MAX_PIXELS / 1e6:.1f} "
                    "megapixels are refused"
                )
            if size is not None and (w, h) != size:
                raise SceneError(
                    f"{path}: size {w}x{h} does not match camera.yaml {size[0]}x{size[1]}"
                )
            return np.asarray(im.convert(mode) if mode is not None else im)
    except SceneError:
        raise
    except Image.DecompressionBombError as exc:
        raise SceneError(f"{path}: image refused as too large: {exc}") from None
    except FileNotFoundError:
        raise SceneError(f"{path}: missing") from None
    except (OSError, SyntaxError, ValueError, EOFError, struct.error, zlib.error) as exc:
        raise SceneError(f"{path}: cannot read image: {exc or type(exc).__name__}") from None


def read_text_input(path: Path, *, what: str, max_bytes: int = 1 << 20) -> str:
    """A small UTF-8 text input (``instruction.txt``); SceneError naming it otherwise."""
    try:
        if path.stat().st_size > max_bytes:
            raise SceneError(f"{path}: {what} is larger than {max_bytes // 1024} KiB")
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: {what} is not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise SceneError(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None


def load_scene(path: str | Path) -> Scene:
    """Load a scene directory; raise :class:`SceneError` naming the bad file."""
    root = Path(path)
    if not root.is_dir():
        raise SceneError(f"{root}: not a scene directory")
    for name in ("rgb.png", "depth.png", "camera.yaml"):
        if not (root / name).is_file():
            raise SceneError(f"{root / name}: missing")
    camera = load_camera(root / "camera.yaml")
    size = (camera.width, camera.height)
    rgb = read_image(root / "rgb.png", mode="RGB", size=size)
    depth_raw = read_image(root / "depth.png", size=size)
    if depth_raw.dtype not in (np.uint16, np.int32, np.uint32, np.int64):
        raise SceneError(f"{root / 'depth.png'}: expected 16-bit depth, got {depth_raw.dtype}")
    if depth_raw.ndim != 2:
        raise SceneError(f"{root / 'depth.png'}: expected one channel, got shape {depth_raw.shape}")
    if depth_raw.min(initial=0) < 0 or depth_raw.max(initial=0) > 65535:
        raise SceneError(f"{root / 'depth.png'}: depth values outside 0..65535")
    depth = depth_raw.astype(np.float32) * np.float32(camera.depth_scale)
    instruction = None
    if (root / "instruction.txt").is_file():
        text = read_text_input(root / "instruction.txt", what="instruction file")
        instruction = text.strip() or None
    return Scene(path=root, rgb=rgb, depth=depth, camera=camera, instruction=instruction)


def write_scene(
    path: str | Path,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    *,
    instruction: str | None = None,
) -> Path:
    """Write rgb.png, depth.png (quantised by ``camera.depth_scale``) and camera.yaml."""
    from PIL import Image
    from ruamel.yaml import YAML

    root = Path(path)
    root.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(root / "rgb.png", optimize=False)
    units = np.round(np.nan_to_num(depth_m, nan=0.0) / camera.depth_scale)
    Image.fromarray(np.clip(units, 0, 65535).astype(np.uint16)).save(root / "depth.png")
    yaml = YAML()
    yaml.default_flow_style = None
    with (root / "camera.yaml").open("w", encoding="utf-8") as fh:
        yaml.dump(camera.model_dump(), fh)
    if instruction is not None:
        (root / "instruction.txt").write_text(instruction.strip() + "\n", encoding="utf-8")
    return root
