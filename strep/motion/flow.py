"""The video's 3D flow (``flow.npz``, SPEC section 4): loading, validation, saving.

First step of motion recovery: the point tracker's output over the generated video
(2D tracks ``uv``, 3D points in the SOURCE CAMERA frame at the tracker's own depth,
visibility, frame rate). ``strep.motion.recovery`` turns it into the rigid object
trajectory tau^s. Bad files raise ``StrepInputError`` naming the file and array.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from strep.errors import StrepInputError


@dataclass(frozen=True)
class Flow:
    """Point tracks of one video.

    ``uv`` (T, P, 2) float32 pixels [u, v]; ``points`` (T, P, 3) float32, source camera
    frame, metres at the tracker's depth (metric only if ``metric``); ``visible`` (T, P)
    bool; ``fps`` frames per second. Invisible entries may hold any finite value.
    """

    uv: np.ndarray
    points: np.ndarray
    visible: np.ndarray
    fps: float
    metric: bool = False

    @property
    def n_frames(self) -> int:
        return int(self.uv.shape[0])

    @property
    def n_tracks(self) -> int:
        return int(self.uv.shape[1])

    def __post_init__(self) -> None:
        validate_flow(self.uv, self.points, self.visible, self.fps, source="Flow")


def validate_flow(
    uv: np.ndarray, points: np.ndarray, visible: np.ndarray, fps: float, *, source: str
) -> None:
    """Check shapes, dtypes and values; raise ``StrepInputError`` naming the array."""
    if uv.ndim != 3 or uv.shape[2] != 2:
        raise StrepInputError(f"{source}: 'uv' must have shape (T, P, 2), got {uv.shape}")
    T, P = uv.shape[:2]
    if T < 1 or P < 1:
        raise StrepInputError(f"{source}: 'uv' is empty (T={T}, P={P})")
    if points.shape != (T, P, 3):
        raise StrepInputError(
            f"{source}: 'points' must have shape (T, P, 3) = {(T, P, 3)} to match 'uv', "
            f"got {points.shape}"
        )
    if visible.shape != (T, P):
        raise StrepInputError(
            f"{source}: 'visible' must have shape (T, P) = {(T, P)} to match 'uv', "
            f"got {visible.shape}"
        )
    for name, arr in (("uv", uv), ("points", points)):
        if not np.issubdtype(arr.dtype, np.floating):
            raise StrepInputError(f"{source}: '{name}' must be float32, got dtype {arr.dtype}")
    if visible.dtype != np.bool_:
        raise StrepInputError(f"{source}: 'visible' must be bool, got dtype {visible.dtype}")
    for name, arr in (("uv", uv), ("points", points)):
        bad = ~np.isfinite(arr).all(axis=-1) & visible
        if bad.any():
            t, p = np.argwhere(bad)[0]
            raise StrepInputError(
                f"{source}: '{name}' has {int(bad.sum())} non-finite (NaN/inf) values at "
                f"visible entries, first at frame {t}, track {p}"
            )
    if not (np.isfinite(fps) and fps > 0):
        raise StrepInputError(f"{source}: 'fps' must be a positive number, got {fps}")


def load_flow(path: str | os.PathLike[str]) -> Flow:
    """Read and validate ``flow.npz`` (SPEC section 4).

    Arrays: ``uv`` (T,P,2) float32, ``points`` (T,P,3) float32 (source camera frame),
    ``visible`` (T,P) bool, ``fps`` () float, optional ``metric`` () bool. float64
    arrays are accepted and converted to float32; NaNs at visible entries are errors,
    NaNs at invisible entries are replaced by 0.
    """
    from strep.fileio import read_npz

    p = Path(path)
    data = read_npz(p, what="flow file")
    for key in ("uv", "points", "visible", "fps"):
        if key not in data:
            raise StrepInputError(
                f"{p}: missing array '{key}' (has: {', '.join(sorted(data)) or 'nothing'})"
            )
    uv, points, visible = data["uv"], data["points"], data["visible"]
    fps_arr = np.asarray(data["fps"])
    if fps_arr.size != 1 or not np.issubdtype(fps_arr.dtype, np.number):
        raise StrepInputError(f"{p}: 'fps' must be a scalar number, got {fps_arr!r}")
    fps = float(fps_arr.reshape(()))
    metric = False
    if "metric" in data:
        m = np.asarray(data["metric"])
        if m.size != 1 or m.dtype != np.bool_:
            raise StrepInputError(f"{p}: 'metric' must be a scalar bool, got {m!r}")
        metric = bool(m.reshape(()))
    validate_flow(uv, points, visible, fps, source=str(p))
    vis = visible.astype(bool)
    uv32 = np.where(vis[..., None], uv, 0).astype(np.float32)
    pts32 = np.where(vis[..., None], points, 0).astype(np.float32)
    return Flow(uv=uv32, points=pts32, visible=vis, fps=fps, metric=metric)


def save_flow(path: str | os.PathLike[str], flow: Flow) -> None:
    """Write ``flow`` as ``flow.npz`` (atomic: temporary file, then ``os.replace``)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=p.name, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez_compressed(
            tmp,
            uv=flow.uv.astype(np.float32),
            points=flow.points.astype(np.float32),
            visible=flow.visible.astype(bool),
            fps=np.float64(flow.fps),
            metric=np.bool_(flow.metric),
        )
        os.replace(tmp, p)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
