"""Importers: what learned point trackers write -> ``Flow`` (SPEC section 4), behind one seam.

Every importer is a function ``(path, camera, depth, fps, metric) -> Flow`` registered by
name (``strep track SCENE --from NAME FILE``). Formats, as the trackers' own demo and
inference scripts save them (read from their public code; strep reimplements only the
reading):

- ``cotracker`` (CoTracker2 / CoTracker3, online or offline predictor):
  ``pred_tracks`` (B, T, N, 2) pixels [x, y] in the input video's pixel grid and
  ``pred_visibility`` (B, T, N) bool (or (B, T, N, 1), or probabilities in [0, 1]),
  B = 1, saved with ``np.savez(path, pred_tracks=..., pred_visibility=...)`` (or a
  ``torch.save`` dict, read when torch is installed). 2D only: a depth sequence is
  required and the tracks are lifted through it (:mod:`strep.track.lift`).
- ``spatracker2`` (SpatialTrackerV2) and ``tapip3d`` (TAPIP3D) save the same
  "tapip3d format" ``.npz``: ``coords`` (T, N, 3) 3D tracks in the tracker's world frame,
  ``extrinsics`` (T, 4, 4) world-to-camera per frame, ``intrinsics`` (T, 3, 3) in the
  pixel grid the tracker ran at, ``visibs`` (T, N) (or (T, N, 1); bool or probability),
  and ``video`` (T, 3, H, W) / ``depths`` (T, H, W) at that resolution. Each point is
  moved into its frame's camera (``extrinsics[t]``), projected with ``intrinsics[t]`` to
  a pixel, rescaled to the scene's pixel grid, re-lifted at its camera depth through the
  scene camera's intrinsics and expressed in the frame-0 camera (the SOURCE camera frame).
  The depth is the tracker's own (not metric unless ``metric``); strep aligns it.

Malformed files raise ``StrepInputError`` naming the file and the array.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from strep.errors import StrepInputError
from strep.motion.flow import Flow
from strep.scene import Camera
from strep.track.io import DepthSequence
from strep.track.lift import lift_tracks

#: (path, camera, depth or None, fps or None, metric or None) -> Flow
Importer = Callable[[Path, Camera, DepthSequence | None, float | None, bool | None], Flow]

_REGISTRY: dict[str, Importer] = {}


def register_importer(name: str, importer: Importer) -> None:
    """Register an importer under ``name`` (a later registration replaces it)."""
    _REGISTRY[name] = importer


def available_importers() -> list[str]:
    return sorted(_REGISTRY)


def get_importer(name: str) -> Importer:
    if name not in _REGISTRY:
        raise StrepInputError(
            f"unknown tracker format {name!r} for --from; available: "
            f"{', '.join(available_importers())}"
        )
    return _REGISTRY[name]


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    """Arrays of an ``.npz`` (or, with torch installed, a ``torch.save`` dict of tensors)."""
    path = Path(path)
    if not path.is_file():
        raise StrepInputError(f"{path}: tracker output not found")
    if path.suffix.lower() in (".pt", ".pth"):
        try:
            import torch  # type: ignore[import-not-found]
        except ImportError:
            raise StrepInputError(
                f"{path}: reading torch files needs the 'torch' package; or save the arrays "
                "with np.savez (e.g. pred_tracks=pred_tracks.cpu().numpy())"
            ) from None
        try:
            obj = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:
            raise StrepInputError(f"{path}: not a readable torch file ({exc})") from None
        if not isinstance(obj, dict):
            raise StrepInputError(f"{path}: expected a dict of arrays, got {type(obj).__name__}")
        return {k: np.asarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v)
                for k, v in obj.items()}  # fmt: skip
    from strep.fileio import read_npz

    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
    except OSError as exc:
        raise StrepInputError(f"{path}: cannot read the tracker output: {exc}") from None
    if magic == b"\x93NUMPY":
        raise StrepInputError(f"{path}: a single .npy array, expected an .npz of arrays")
    return read_npz(path, what="tracker output")


def _get(data: dict[str, np.ndarray], path: Path, *names: str) -> tuple[str, np.ndarray]:
    for n in names:
        if n in data:
            return n, np.asarray(data[n])
    raise StrepInputError(
        f"{path}: missing array '{names[0]}' (has: {', '.join(sorted(data)) or 'nothing'})"
    )


def _numeric(path: Path, name: str, arr: np.ndarray) -> np.ndarray:
    if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_):
        raise StrepInputError(f"{path}: '{name}' must hold numbers, got dtype {arr.dtype}")
    return arr


def _visibility(path: Path, name: str, arr: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(T, N) bool from (T, N) or (T, N, 1) bools or probabilities."""
    a = _numeric(path, name, arr)
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    if a.shape != shape:
        raise StrepInputError(
            f"{path}: '{name}' must have shape (T, N) = {shape} to match the tracks, got "
            f"{arr.shape}"
        )
    if a.dtype == np.bool_:
        return a.copy()
    a = a.astype(float)
    if not np.isfinite(a).all() or a.min() < 0 or a.max() > 1:
        raise StrepInputError(
            f"{path}: '{name}' must be bool or probabilities in [0, 1], got values in "
            f"[{np.nanmin(a):.3g}, {np.nanmax(a):.3g}]"
        )
    return a > 0.5


def _unbatch(path: Path, name: str, arr: np.ndarray, inner: int) -> np.ndarray:
    """Drop CoTracker's batch axis: (1, T, N, k) -> (T, N, k); (T, N, k) passes."""
    if arr.ndim == inner + 1:
        if arr.shape[0] != 1:
            raise StrepInputError(
                f"{path}: '{name}' holds a batch of {arr.shape[0]} videos (shape {arr.shape}); "
                "export one video (B = 1)"
            )
        return arr[0]
    return arr


def import_cotracker(
    path: Path,
    camera: Camera,
    depth: DepthSequence | None,
    fps: float | None,
    metric: bool | None = None,
) -> Flow:
    """CoTracker / CoTracker3 2D tracks lifted through ``depth`` (see the module docstring)."""
    data = load_arrays(path)
    tn, tracks = _get(data, path, "pred_tracks", "tracks")
    tracks = _unbatch(path, tn, _numeric(path, tn, tracks), 3)
    if tracks.ndim != 3 or tracks.shape[-1] != 2:
        raise StrepInputError(
            f"{path}: '{tn}' must have shape (B, T, N, 2) with B = 1, got {data[tn].shape}"
        )
    T, N = tracks.shape[:2]
    if T < 2 or N < 1:
        raise StrepInputError(f"{path}: '{tn}' is empty or a single frame (T={T}, N={N})")
    vn, vis_raw = _get(data, path, "pred_visibility", "visibility", "pred_visibilities")
    if vis_raw.ndim == 4 or (vis_raw.ndim == 3 and vis_raw.shape[-1] != 1):
        vis_raw = _unbatch(path, vn, vis_raw, vis_raw.ndim - 1)  # (1, T, N[, 1])
    vis = _visibility(path, vn, vis_raw, (T, N))
    uv = tracks.astype(np.float64)
    bad = vis & ~np.isfinite(uv).all(axis=-1)
    if bad.any():
        t, n = np.argwhere(bad)[0]
        raise StrepInputError(
            f"{path}: '{tn}' has {int(bad.sum())} non-finite positions at visible entries, "
            f"first at frame {t}, track {n}"
        )
    inside = camera.in_image(np.where(np.isfinite(uv), uv, -1e9))
    if vis.any() and (inside[vis].mean() < 0.5):
        raise StrepInputError(
            f"{path}: most visible '{tn}' positions lie outside the {camera.width}x{camera.height}"
            " image; the tracks must be in the scene's pixel grid (track the full-size video)"
        )
    if depth is None:
        raise StrepInputError(
            f"{path}: CoTracker tracks are 2D; pass --depth (the recording's depth or a "
            "video-depth model's output) to lift them to 3D"
        )
    if depth.n_frames != T:
        raise StrepInputError(
            f"{depth.origin}: {depth.n_frames} depth maps for {T} frames of '{tn}' in {path}"
        )
    if fps is None:
        raise StrepInputError(f"{path}: CoTracker output has no frame rate; pass --fps")
    vis &= inside
    flow = lift_tracks(np.where(np.isfinite(uv), uv, 0.0), vis, depth, camera, fps)
    if metric is not None and metric != flow.metric:
        return Flow(flow.uv, flow.points, flow.visible, flow.fps, metric=bool(metric))
    return flow


def _tracker_size(data: dict[str, np.ndarray], T: int, camera: Camera) -> tuple[int, int]:
    """(W, H) of the tracker's pixel grid: ``video``, ``depths``, or width/height keys."""
    if "video" in data and np.asarray(data["video"]).ndim == 4:
        v = np.asarray(data["video"])
        if v.shape[1] in (1, 3):  # (T, C, H, W)
            return int(v.shape[3]), int(v.shape[2])
        return int(v.shape[2]), int(v.shape[1])  # (T, H, W, C)
    if "depths" in data and np.asarray(data["depths"]).ndim == 3:
        d = np.asarray(data["depths"])
        return int(d.shape[2]), int(d.shape[1])
    if "width" in data and "height" in data:
        return int(np.asarray(data["width"])), int(np.asarray(data["height"]))
    return camera.width, camera.height


def import_tapip3d_format(
    path: Path,
    camera: Camera,
    depth: DepthSequence | None,
    fps: float | None,
    metric: bool | None = None,
) -> Flow:
    """SpatialTrackerV2 / TAPIP3D 3D tracks (see the module docstring). ``depth`` is unused
    (the tracker's depth is in its points)."""
    data = load_arrays(path)
    cn, coords = _get(data, path, "coords")
    coords = _numeric(path, cn, coords).astype(np.float64)
    if coords.ndim != 3 or coords.shape[-1] != 3:
        raise StrepInputError(f"{path}: '{cn}' must have shape (T, N, 3), got {coords.shape}")
    T, N = coords.shape[:2]
    if T < 2 or N < 1:
        raise StrepInputError(f"{path}: '{cn}' is empty or a single frame (T={T}, N={N})")
    vn, vis_raw = _get(data, path, "visibs", "visibility")
    vis = _visibility(path, vn, vis_raw, (T, N))
    if "extrinsics" in data:
        E = _numeric(path, "extrinsics", np.asarray(data["extrinsics"])).astype(np.float64)
        if E.ndim == 4 and E.shape[0] == 1:
            E = E[0]
        if E.shape != (T, 4, 4) or not np.isfinite(E).all():
            raise StrepInputError(
                f"{path}: 'extrinsics' must be (T, 4, 4) = {(T, 4, 4)} finite world-to-camera "
                f"matrices, got {E.shape}"
            )
    else:
        E = np.repeat(np.eye(4)[None], T, axis=0)
    kn, K = _get(data, path, "intrinsics")
    K = _numeric(path, kn, K).astype(np.float64)
    if K.ndim == 4 and K.shape[0] == 1:
        K = K[0]
    if K.shape == (3, 3):
        K = np.repeat(K[None], T, axis=0)
    if K.shape != (T, 3, 3) or not np.isfinite(K).all() or (K[:, 0, 0] <= 0).any():
        raise StrepInputError(
            f"{path}: 'intrinsics' must be (T, 3, 3) = {(T, 3, 3)} finite camera matrices with "
            f"positive focal lengths, got shape {K.shape}"
        )
    bad = vis & ~np.isfinite(coords).all(axis=-1)
    if bad.any():
        t, n = np.argwhere(bad)[0]
        raise StrepInputError(
            f"{path}: '{cn}' has {int(bad.sum())} non-finite points at visible entries, "
            f"first at frame {t}, track {n}"
        )
    X = np.where(np.isfinite(coords), coords, 0.0)
    cam_t = np.einsum("tij,tnj->tni", E[:, :3, :3], X) + E[:, None, :3, 3]  # camera-t frame
    z = cam_t[..., 2]
    in_front = z > 1e-6
    zs = np.where(in_front, z, 1.0)
    u_k = K[:, None, 0, 0] * cam_t[..., 0] / zs + K[:, None, 0, 2]
    v_k = K[:, None, 1, 1] * cam_t[..., 1] / zs + K[:, None, 1, 2]
    Wt, Ht = _tracker_size(data, T, camera)
    # pixel centres: tracker pixel c covers scene pixels (c + 0.5) * W / Wt - 0.5
    uv = np.stack(
        [(u_k + 0.5) * camera.width / Wt - 0.5, (v_k + 0.5) * camera.height / Ht - 0.5], -1
    )
    vis &= in_front & camera.in_image(uv)
    if not vis[0].any():
        raise StrepInputError(f"{path}: no track of '{cn}' is visible in frame 0")
    p_t = camera.pixels_to_camera(uv, zs)  # re-lifted with the scene camera
    T0 = E[0] @ np.linalg.inv(E)  # camera t -> camera 0
    points = np.einsum("tij,tnj->tni", T0[:, :3, :3], p_t) + T0[:, None, :3, 3]
    if fps is None:
        raise StrepInputError(f"{path}: the tracker output has no frame rate; pass --fps")
    return Flow(
        uv=uv.astype(np.float32),
        points=points.astype(np.float32),
        visible=vis,
        fps=float(fps),
        metric=bool(metric) if metric is not None else False,
    )


register_importer("cotracker", import_cotracker)
register_importer("cotracker3", import_cotracker)
register_importer("spatracker2", import_tapip3d_format)
register_importer("tapip3d", import_tapip3d_format)
