"""The bad-input corpus: every case is made by code from the good skill/scenes of
``reliability_support.Good`` (no committed binaries) and must be refused by the CLI with
exit 2, no traceback and a message naming the input.

A case is ``(family, file, id, make)``: ``make(g)`` breaks one input of a private copy
``g`` and returns ``(argv, named)``, the ``strep`` arguments to run and the path (or
file name) the message must name. Families follow issue 15's findings; files cover
every file strep reads. ``tests/reliability/test_corpus.py`` runs them all.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from reliability_mutate import (
    corrupt_npz_member,
    edit_yaml,
    nested_json,
    png_claiming,
    rerecord_hash,
    sha256,
)
from reliability_support import Good

Argv = list[str | Path]
Make = Callable[[Good], tuple[Argv, str | Path]]


@dataclass(frozen=True)
class Case:
    family: str
    file: str
    id: str
    make: Make


CASES: list[Case] = []


def case(family: str, file: str, id: str) -> Callable[[Make], Make]:
    def add(fn: Make) -> Make:
        CASES.append(Case(family, file, f"{file}:{id}", fn))
        return fn

    return add


def acquire(g: Good) -> Argv:
    return ["acquire", g.source, "-o", g.root / "new_skill"]


def compile_(g: Good, *extra: str | Path) -> Argv:
    return ["compile", g.skill, g.deploy, "-o", g.root / "o", "-q", "--no-plots", *extra]


def adapt_compile(g: Good) -> Argv:
    (g.deploy / "deployment.yaml").unlink()
    return compile_(g)


def batch(g: Good, body: str) -> tuple[Argv, Path]:
    m = g.root / "batch.yaml"
    m.write_text(body, encoding="utf-8")
    return ["batch", m, "-o", g.root / "b", "--sequential"], m


# ------------------------------------------------------------------ scene images

_IMAGE_BREAKS: dict[str, Callable[[bytes], bytes]] = {
    "empty": lambda b: b"",
    "truncated": lambda b: b[: len(b) // 3],
    "header-only": lambda b: b[:33],
    "text": lambda b: b"not a png\n",
    "bomb-header": lambda b: png_claiming(30000, 30000),
    "big-header": lambda b: png_claiming(5000, 5000),
    "flipped-ihdr": lambda b: b[:16] + bytes(x ^ 0xFF for x in b[16:24]) + b[24:],
}


def _image_case(scene: str, name: str, how: str) -> None:
    family = "image bomb" if how.endswith("-header") and how != "header-only" else "scene image"

    @case(family, name, f"{scene}-{name}-{how}")
    def make(g: Good) -> tuple[Argv, Path]:
        d = g.source if scene == "source" else g.deploy
        path = d / name
        path.write_bytes(_IMAGE_BREAKS[how](path.read_bytes()))
        return (acquire(g) if scene == "source" else compile_(g)), path


for _how in _IMAGE_BREAKS:
    _image_case("deploy", "rgb.png", _how)
for _how in ("truncated", "text", "bomb-header"):
    _image_case("deploy", "depth.png", _how)
    _image_case("source", "rgb.png", _how)
_image_case("source", "depth.png", "truncated")


@case("scene image", "depth.png", "depth-is-8-bit-rgb")
def _depth_rgb(g: Good) -> tuple[Argv, Path]:
    from PIL import Image

    path = g.deploy / "depth.png"
    with Image.open(path) as im:
        Image.new("RGB", im.size).save(path)
    return compile_(g), path


@case("scene image", "depth.png", "depth-wrong-size")
def _depth_size(g: Good) -> tuple[Argv, Path]:
    from PIL import Image

    path = g.deploy / "depth.png"
    Image.new("I;16", (32, 24)).save(path)
    return compile_(g), path


@case("scene image", "frames/*.png", "keyframe-truncated")
def _frame(g: Good) -> tuple[Argv, Path]:
    frames = sorted((g.source / "frames").glob("*.png"))
    last = frames[-1]  # the last frame is always a keyframe
    last.write_bytes(last.read_bytes()[:40])
    return acquire(g), last


# ------------------------------------------------------------------ camera.yaml


def _camera_case(id: str, edit: Callable[[dict], None] | str) -> None:
    @case("deep nesting" if "deep" in id else "camera values", "camera.yaml", id)
    def make(g: Good) -> tuple[Argv, Path]:
        path = g.deploy / "camera.yaml"
        if isinstance(edit, str):
            path.write_text(edit, encoding="utf-8")
        else:
            edit_yaml(path, edit)
        return compile_(g), path


def _set(key: str, value: object) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        d[key] = value

    return edit


def _pose(value: float) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        d["T_world_camera"][1][3] = value

    return edit


for _k, _v in [
    ("cx", float("nan")),
    ("cy", float("-inf")),
    ("fx", float("inf")),
    ("fy", 1e300),
    ("fx", -600.0),
    ("depth_scale", float("inf")),
    ("depth_scale", 0.0),
    ("width", 0),
    ("width", 10**9),
    ("cx", 1e9),
    ("fx", "six hundred"),
]:
    _camera_case(f"{_k}={_v}", _set(_k, _v))
_camera_case("translation-nan", _pose(float("nan")))
_camera_case("translation-1e12", _pose(1e12))
_camera_case("missing-fx", lambda d: d.pop("fx"))
_camera_case("extra-key", _set("fov", 60))
_camera_case("not-a-mapping", "- 1\n- 2\n")
_camera_case("yaml-syntax", "width: [640\n")
_camera_case("not-utf8", "width: 640 \udcff\n".encode("utf-8", "surrogateescape").decode("latin-1"))
_camera_case("deep-nesting", "a: " + "[" * 1500 + "]" * 1500 + "\n")


@case("camera values", "camera.yaml", "binary-garbage")
def _cam_bin(g: Good) -> tuple[Argv, Path]:
    path = g.deploy / "camera.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    return compile_(g), path


# ------------------------------------------------------------------ flow.npz


def _flow_case(id: str, make_bytes: Callable[[Path], None]) -> None:
    @case("corrupt npz", "flow.npz", id)
    def make(g: Good) -> tuple[Argv, Path]:
        path = g.source / "flow.npz"
        make_bytes(path)
        return acquire(g), path

    make.__name__ = id


def _rewrite_flow(**changes: object) -> Callable[[Path], None]:
    def go(path: Path) -> None:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        for k, v in changes.items():
            if v is None:
                arrays.pop(k)
            else:
                arrays[k] = v(arrays[k]) if callable(v) else v
        np.savez(path, **arrays)

    return go


_flow_case("text-file", lambda p: p.write_text("uv,points\n1,2\n"))
_flow_case("empty", lambda p: p.write_bytes(b""))
_flow_case("truncated", lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]))
_flow_case("bare-npy", lambda p: np.save(open(p, "wb"), np.zeros(3)))  # noqa: SIM115
_flow_case("object-array", _rewrite_flow(fps=np.array([{"a": 1}], dtype=object)))
_flow_case("missing-uv", _rewrite_flow(uv=None))
_flow_case("uv-int", _rewrite_flow(uv=lambda a: a.astype(np.int32)))
_flow_case("visible-float", _rewrite_flow(visible=lambda a: a.astype(np.float32)))
_flow_case("points-nan", _rewrite_flow(points=lambda a: np.full_like(a, np.nan)))
_flow_case("fps-zero", _rewrite_flow(fps=np.float64(0.0)))
_flow_case("fps-string", _rewrite_flow(fps=np.array("thirty")))


@case("corrupt npz", "flow.npz", "crc")
def _flow_crc(g: Good) -> tuple[Argv, Path]:
    path = g.source / "flow.npz"
    _rewrite_flow()(path)  # stored (uncompressed), so one data byte can be flipped
    corrupt_npz_member(path, "uv.npy")
    return acquire(g), path


# ------------------------------------------------------------------ VLM replies


def _reply_case(kind: str, id: str, text: str) -> None:
    @case("deep nesting" if id == "deep" else "VLM reply", f"vlm/{kind}.json", f"{kind}-{id}")
    def make(g: Good) -> tuple[Argv, Path]:
        scene = g.source if kind == "source" else g.deploy
        path = scene / "vlm" / f"{kind}.json"
        path.write_text(text, encoding="utf-8")
        return (acquire(g) if kind == "source" else adapt_compile(g)), path


for _kind in ("source", "deploy", "grasps"):
    _reply_case(_kind, "deep", nested_json(100_000))
    _reply_case(_kind, "not-json", "Sure! Here is the JSON you asked for.")
    _reply_case(_kind, "array", "[1, 2, 3]")
    _reply_case(_kind, "empty-object", "{}")
_reply_case("source", "nan", '{"geometry": NaN}')
_reply_case("grasps", "huge-numbers", '{"grasps": [{"point": [1e400, 0]}]}')


@case("VLM reply", "vlm/grasps.json", "grasps-not-utf8")
def _grasps_bytes(g: Good) -> tuple[Argv, Path]:
    path = g.deploy / "vlm" / "grasps.json"
    path.write_bytes(b'{"grasps": "\xff\xfe"}')
    return adapt_compile(g), path


# ------------------------------------------------------------------ skill.yaml


def _skill_case(family: str, id: str, edit: Callable[[str], str]) -> None:
    @case(family, "skill.yaml", id)
    def make(g: Good) -> tuple[Argv, Path]:
        path = g.skill / "skill.yaml"
        path.write_text(edit(path.read_text(encoding="utf-8")), encoding="utf-8")
        return ["validate", "--strict", g.skill], path


def _frames_tag(tag: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        lines = text.splitlines()
        k = next(i for i, line in enumerate(lines) if line.strip().startswith("frames:"))
        lead = lines[k][: len(lines[k]) - len(lines[k].lstrip())]
        lines[k] = f"{lead}frames: {tag}"
        return "\n".join(lines) + "\n"

    return edit


_skill_case("YAML tags", "python-apply-tag", _frames_tag("!!python/object/apply:os.system [64]"))
_skill_case("YAML tags", "custom-seq-tag", _frames_tag("!foo [0, 63]"))
_skill_case("YAML tags", "custom-map-tag", _frames_tag("!bar {a: 0, b: 63}"))
_skill_case("YAML tags", "scalar-tag", _frames_tag("!!binary aGVsbG8="))
_skill_case("skill file", "truncated", lambda t: t[: len(t) // 2] + "\n  - [")
_skill_case("deep nesting", "deep-nesting", lambda t: t + "x: " + "[" * 1500 + "]" * 1500 + "\n")


@case("skill file", "skill.yaml", "not-utf8")
def _skill_bytes(g: Good) -> tuple[Argv, Path]:
    path = g.skill / "skill.yaml"
    path.write_bytes(path.read_bytes().replace(b"name:", b"n\xffame:", 1))
    return ["validate", "--strict", g.skill], path


@case("symlinks", "skill dir", "symlink-escapes")
def _symlink(g: Good) -> tuple[Argv, str]:
    (g.skill / "source" / "leak.txt").symlink_to("/etc/hostname")
    return ["validate", "--strict", g.skill], "source/leak.txt"


# ------------------------------------------------------------------ trajectory.npz


def _traj_case(id: str, change: Callable[[Path], None]) -> None:
    @case("corrupt npz", "trajectory.npz", id)
    def make(g: Good) -> tuple[Argv, str]:
        path = g.skill / "trajectory.npz"
        old = sha256(path)
        change(path)
        rerecord_hash(g.skill, "trajectory.npz", old)  # as a careless user would
        return compile_(g), "trajectory.npz"


def _traj(**changes: object) -> Callable[[Path], None]:
    return _rewrite_flow(**changes)  # same npz rewrite


def _scaled(a: np.ndarray) -> np.ndarray:
    b = a.copy()
    b[:, :3, :3] *= 2.0
    return b


def _nan_pose(a: np.ndarray) -> np.ndarray:
    b = a.copy()
    b[3, 0, 3] = np.nan
    return b


_traj_case("crc", lambda p: corrupt_npz_member(p))
_traj_case("text", lambda p: p.write_text("poses\n"))
_traj_case("truncated", lambda p: p.write_bytes(p.read_bytes()[:100]))
_traj_case("non-rigid", _traj(poses=_scaled))
_traj_case("nan-pose", _traj(poses=_nan_pose))
_traj_case("poses-3x3", _traj(poses=lambda a: a[:, :3, :3].copy()))
_traj_case("poses-complex", _traj(poses=lambda a: a.astype(np.complex128)))
_traj_case("missing-fps", _traj(fps=None))
_traj_case("fps-inf", _traj(fps=np.float64(np.inf)))


# ------------------------------------------------------------------ deployment.yaml


def _binding_case(id: str, edit: Callable[[dict], None] | str) -> None:
    @case("deployment binding", "deployment.yaml", id)
    def make(g: Good) -> tuple[Argv, Path]:
        path = g.deploy / "deployment.yaml"
        if isinstance(edit, str):
            path.write_text(edit, encoding="utf-8")
        else:
            edit_yaml(path, edit)
        return compile_(g), path


def _pose_nan(d: dict) -> None:
    d["object_pose"]["position"][0] = float("nan")


_binding_case("truncated", "strep: 1\nskill: {name: x\n")
_binding_case("object-pose-nan", _pose_nan)
_binding_case("missing-target", lambda d: d.pop("target"))
_binding_case("tagged-phases", "strep: 1\nphases: !x [1]\n")
_binding_case("empty", "")


# ------------------------------------------------------------------ batch manifest


def _manifest_case(id: str, body: Callable[[Good], str]) -> None:
    @case("batch manifest", "batch manifest", id)
    def make(g: Good) -> tuple[Argv, Path]:
        argv, path = batch(g, body(g))
        return argv, path

    make.__name__ = id


_manifest_case("yaml-syntax", lambda g: "skills: [\n")
_manifest_case("unknown-key", lambda g: f"skills: [{g.skill}]\nscenes: [{g.deploy}]\ncolour: red\n")
_manifest_case("no-scenes", lambda g: f"skills: [{g.skill}]\n")
_manifest_case("tagged", lambda g: f"skills: !x [{g.skill}]\nscenes: [{g.deploy}]\n")
_manifest_case("list", lambda g: "- a\n- b\n")


@case("batch manifest", "batch manifest", "unknown-optimizer-key")
def _optimizer_key(g: Good) -> tuple[Argv, str]:
    body = {"skills": [str(g.skill)], "scenes": [str(g.deploy)]}
    body["settings"] = {"optimizer": {"lambda_pp": 1}}
    argv, _ = batch(g, json.dumps(body))
    return argv, "unknown optimizer setting 'lambda_pp'"  # settings are checked per job


@case("text inputs", "instruction.txt", "instruction-not-utf8")
def _instr(g: Good) -> tuple[Argv, Path]:
    path = g.source / "instruction.txt"
    path.write_bytes(b"place the \xff bottle\n")
    return acquire(g), path


# ------------------------------------------------------------------ strep track inputs


def track(g: Good, *extra: str | Path) -> Argv:
    """``strep track`` on a 3-frame video made from the source image (a full video)."""
    video = g.root / "video"
    video.mkdir(exist_ok=True)
    for i in range(3):
        (video / f"{i:06d}.png").write_bytes((g.source / "rgb.png").read_bytes())
    return ["track", g.source, "--video", video, "--fps", "10", "-o", g.root / "f.npz", *extra]


@case("image bomb", "track video frame", "frame-bomb-header")
def _track_bomb(g: Good) -> tuple[Argv, Path]:
    argv = track(g)
    frame = g.root / "video" / "000001.png"
    frame.write_bytes(png_claiming(30000, 30000))
    return argv, frame


@case("scene image", "track video frame", "frame-truncated")
def _track_trunc(g: Good) -> tuple[Argv, Path]:
    argv = track(g)
    frame = g.root / "video" / "000002.png"
    frame.write_bytes(frame.read_bytes()[:60])
    return argv, frame


def _track_file_case(id: str, option: str, name: str, content: Callable[[Path], None]) -> None:
    what = "track depth" if option == "--depth" else "tracker output"

    @case("corrupt npz", what, id)
    def make(g: Good) -> tuple[Argv, Path]:
        path = g.root / name
        content(path)
        extra = ["--depth", path] if option == "--depth" else ["--from", "cotracker", path]
        return track(g, *extra), path


_track_file_case("depth-npz-text", "--depth", "depth.npz", lambda p: p.write_text("depth\n"))
_track_file_case("depth-npy-text", "--depth", "depth.npy", lambda p: p.write_text("depth\n"))
_track_file_case(
    "depth-object-array",
    "--depth",
    "depth.npz",
    lambda p: np.savez(p, depth=np.array([None, 1], dtype=object)),
)
_track_file_case("tracks-text", "--from", "tracks.npz", lambda p: p.write_text("tracks\n"))
_track_file_case("tracks-truncated", "--from", "tracks.npz",
                 lambda p: (np.savez(p, pred_tracks=np.zeros((1, 3, 5, 2))),
                            p.write_bytes(p.read_bytes()[:200])))  # fmt: skip


# ------------------------------------------------------------------ output paths


@case("output paths", "-o", "under-a-file")
def _under_file(g: Good) -> tuple[Argv, Path]:
    (g.root / "afile").write_text("x")
    return ["compile", g.skill, g.deploy, "-o", g.root / "afile" / "sub", "-q"], g.root / "afile"


@case("output paths", "-o", "is-a-file")
def _is_file(g: Good) -> tuple[Argv, Path]:
    (g.root / "afile").write_text("x")
    return ["compile", g.skill, g.deploy, "-o", g.root / "afile", "-q"], g.root / "afile"


@case("output paths", "-o", "acquire-under-a-file")
def _acq_under_file(g: Good) -> tuple[Argv, Path]:
    (g.root / "afile").write_text("x")
    return ["acquire", g.source, "-o", g.root / "afile" / "skill"], g.root / "afile"


@case("output paths", "-o", "batch-under-a-file")
def _batch_under_file(g: Good) -> tuple[Argv, Path]:
    (g.root / "afile").write_text("x")
    argv, _ = batch(g, f"skills: [{g.skill}]\nscenes: [{g.deploy}]\n")
    argv[3] = g.root / "afile" / "b"
    return argv, g.root / "afile"


def families() -> dict[str, int]:
    out: dict[str, int] = {}
    for c in CASES:
        out[c.family] = out.get(c.family, 0) + 1
    return out


def files() -> dict[str, int]:
    out: dict[str, int] = {}
    for c in CASES:
        out[c.file] = out.get(c.file, 0) + 1
    return out
