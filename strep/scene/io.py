"""Reading and writing scene directories (SPEC section 3).

A scene is ``rgb.png``, ``depth.png`` (uint16, units of ``depth_scale``, 0 = no
reading), ``camera.yaml`` and optionally ``instruction.txt``, ``vlm/*.json``,
``flow.npz`` and ``frames/*.png``. Depth is returned in metres, 0 where missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from pydantic import ValidationError

from strep.scene.camera import Camera


class SceneError(ValueError):
    """A scene directory is missing a file or holds a malformed one."""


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

    try:
        data = YAML(typ="safe").load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, YAMLError) as exc:
        raise SceneError(f"{path}: cannot read camera file: {exc}") from None
    try:
        return Camera.model_validate(data)
    except ValidationError as exc:
        msgs = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '<root>'}: {e['msg']}" for e in exc.errors()
        )
        raise SceneError(f"{path}: invalid camera: {msgs}") from None


def load_scene(path: str | Path) -> Scene:
    """Load a scene directory; raise :class:`SceneError` naming the bad file."""
    root = Path(path)
    if not root.is_dir():
        raise SceneError(f"{root}: not a scene directory")
    for name in ("rgb.png", "depth.png", "camera.yaml"):
        if not (root / name).is_file():
            raise SceneError(f"{root / name}: missing")
    camera = load_camera(root / "camera.yaml")
    try:
        rgb = np.asarray(Image.open(root / "rgb.png").convert("RGB"))
        depth_raw = np.asarray(Image.open(root / "depth.png"))
    except OSError as exc:
        raise SceneError(f"{root}: cannot read image: {exc}") from None
    if depth_raw.dtype not in (np.uint16, np.int32, np.uint32, np.int64):
        raise SceneError(f"{root / 'depth.png'}: expected 16-bit depth, got {depth_raw.dtype}")
    for name, img in (("rgb.png", rgb), ("depth.png", depth_raw)):
        if img.shape[:2] != (camera.height, camera.width):
            raise SceneError(
                f"{root / name}: size {img.shape[1]}x{img.shape[0]} does not match camera.yaml "
                f"{camera.width}x{camera.height}"
            )
    depth = depth_raw.astype(np.float32) * np.float32(camera.depth_scale)
    instruction = None
    if (root / "instruction.txt").is_file():
        instruction = (root / "instruction.txt").read_text(encoding="utf-8").strip() or None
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
