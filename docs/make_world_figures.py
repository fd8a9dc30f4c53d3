"""Draw the synthetic world's pictures for docs/world.md (docs/img/world_*.png).

For each task (the paper's six and the new ones): the source scene with the oracle VLM's
cues (manipulated object box and point, target cues by geometry), a video keyframe with flow tracks
coloured by what they really are (object, tracker failures, background, hand), and the
deployment scene with the three grasp proposals; and ``world_cameras.png``: source
images of one case from cameras sampled by seed (``--camera random``) with the mounts
seen from above. Run from the repository root:

    .venv/bin/python docs/make_world_figures.py [--out docs/img] [--variant 1] [TASK ...]
    .venv/bin/python docs/make_world_figures.py --cameras-only
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from strep.world import ALL_TASKS, generate_case

ROLE_STYLE = {
    "o": ("tab:green", "object"),
    "s": ("tab:red", "stuck (outlier)"),
    "d": ("tab:orange", "dragged by hand (outlier)"),
    "b": ("tab:blue", "background"),
    "h": ("tab:pink", "hand"),
}
QUALITY_COLOUR = ["lime", "gold", "red"]


def _box(ax, box, colour) -> None:
    u0, v0, u1, v1 = box
    ax.add_patch(plt.Rectangle((u0, v0), u1 - u0, v1 - v0, fill=False, ec=colour, lw=1.5))


def _cues(ax, reply: dict) -> None:
    g = reply["grounding"]
    m, t = g["manipulated"], g["target"]
    _box(ax, m["box"], "yellow")
    ax.plot(*m["point"], "o", ms=7, mfc="yellow", mec="k")
    ax.text(m["box"][0], m["box"][1] - 6, m["label"], color="yellow", fontsize=8, weight="bold")
    _box(ax, t["box"], "cyan")
    ax.text(t["box"][0], t["box"][3] + 14, t["label"], color="cyan", fontsize=8, weight="bold")
    if "point" in t:
        ax.plot(*t["point"], "*", ms=14, mfc="cyan", mec="k")
    if "surface" in t:
        s = np.asarray(t["surface"])
        ax.plot(s[:, 0], s[:, 1], "s", ms=5, mfc="cyan", mec="k")
    if "axis" in t:
        a = np.asarray(t["axis"]["along"])
        ax.plot(a[:, 0], a[:, 1], "-", color="cyan", lw=2)
        ax.annotate("", xy=a[-1], xytext=a[0], arrowprops={"arrowstyle": "->", "color": "cyan"})
        ax.plot(*t["axis"]["origin"], "D", ms=7, mfc="cyan", mec="k")


def _grasps(ax, reply: dict) -> None:
    for i, p in enumerate(reply["proposals"]):
        c = QUALITY_COLOUR[i]
        ax.plot(*p["anchor"], "o", ms=8, mfc=c, mec="k")
        if p["opening"]["cue"] == "pixels":
            q = np.asarray(p["opening"]["pixels"])
            ax.plot(q[:, 0], q[:, 1], "-", color=c, lw=2)
        ax.text(
            p["anchor"][0] + 6,
            p["anchor"][1] + 4,
            f"{i}:{p['pointing']}",
            color=c,
            fontsize=7,
            weight="bold",
        )


def _tracks(ax, case: Path, roles: str, rng: np.random.Generator) -> int:
    with np.load(case / "source" / "flow.npz") as f:
        uv, vis = f["uv"], f["visible"]
    roles_a = np.array(list(roles))
    for code, (colour, _) in ROLE_STYLE.items():
        idx = np.nonzero(roles_a == code)[0]
        if len(idx) == 0:
            continue
        for i in rng.choice(idx, min(len(idx), 14 if code == "o" else 5), replace=False):
            seen = vis[:, i]
            ax.plot(uv[:, i, 0], uv[:, i, 1], "-", color=colour, lw=0.9, alpha=0.85)
            ax.plot(uv[seen, i, 0][-1:], uv[seen, i, 1][-1:], "o", ms=3, color=colour)
    return uv.shape[0]


def draw(task: str, out: Path, variant: int) -> Path:
    with tempfile.TemporaryDirectory() as tmp:
        case = generate_case(task, Path(tmp) / task, variant=variant)
        src, dep = case.source, case.deploy
        reply = json.loads((src / "vlm" / "source.json").read_text())
        grasps = json.loads((dep / "vlm" / "grasps.json").read_text())
        keys = sorted((src / "frames").glob("*.png"))
        key = keys[len(keys) // 2]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.3), dpi=90)
        axes[0].imshow(Image.open(src / "rgb.png"))
        _cues(axes[0], reply)
        axes[0].set_title(f"source + VLM cues ({reply['geometry']})", fontsize=9)
        axes[1].imshow(Image.open(key))
        n = _tracks(axes[1], case.root, case.truth.flow["roles"], np.random.default_rng(0))
        axes[1].set_title(f"video frame {int(key.stem)} of {n}, flow tracks", fontsize=9)
        handles = [plt.Line2D([], [], color=c, label=lab) for c, lab in ROLE_STYLE.values()]
        axes[1].legend(handles=handles, fontsize=6, loc="lower left", framealpha=0.7)
        axes[2].imshow(Image.open(dep / "rgb.png"))
        _grasps(axes[2], grasps)
        axes[2].set_title(f"deployment (variant {variant}) + grasp proposals", fontsize=9)
        for ax in axes:
            ax.set_xlim(0, 639)
            ax.set_ylim(479, 0)
            ax.axis("off")
        phases = ", ".join(f"{p.name} {p.frames}" for p in case.truth.phases)
        fig.suptitle(f"{task}: {case.truth.source.instruction}   phases: {phases}", fontsize=10)
        fig.tight_layout()
        path = out / f"world_{task}.png"
        fig.savefig(path)
        plt.close(fig)
    return path


def draw_cameras(out: Path, cases: list[tuple[str, int]]) -> Path:
    """Source images of (task, seed) cases filmed from sampled mounts, and a top view."""
    from strep.world import load_truth
    from strep.world.cameras import Mount

    fig = plt.figure(figsize=(13, 5.6), dpi=90)
    grid = fig.add_gridspec(2, 4)
    top = fig.add_subplot(grid[:, 3])
    top.add_patch(plt.Circle((0, 0), 0.09, color="0.6"))
    top.add_patch(plt.Rectangle((-0.25, -0.8), 1.4, 1.6, fill=False, ec="0.4"))
    top.axvline(-0.375, color="0.3", lw=3)
    with tempfile.TemporaryDirectory() as tmp:
        for k, (task, seed) in enumerate(cases):
            case = generate_case(task, Path(tmp) / f"{task}_{seed}", seed=seed, camera="random")
            m = load_truth(case.root).axes["source_mount"]
            mount = Mount(m["azimuth_deg"], m["elevation_deg"], m["distance_m"], tuple(m["aim"]))
            ax = fig.add_subplot(grid[k // 3, k % 3])
            ax.imshow(Image.open(case.source / "rgb.png"))
            ax.set_title(
                f"{task} seed {seed}: az {m['azimuth_deg']:.0f}, el {m['elevation_deg']:.0f} deg,"
                f" {m['distance_m']:.2f} m",
                fontsize=7,
            )
            ax.axis("off")
            e, a = mount.eye, np.asarray(m["aim"])
            top.plot([e[0], a[0]], [e[1], a[1]], "-", lw=1)
            top.plot(e[0], e[1], "o")
            top.text(e[0], e[1], str(k + 1), fontsize=8)
    top.set_aspect("equal")
    top.set_title("mounts from above (robot base grey, wall dark)", fontsize=8)
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    fig.tight_layout()
    path = out / "world_cameras.png"
    fig.savefig(path)
    plt.close(fig)
    return path


CAMERA_CASES = [
    ("bottle_placement", 1),
    ("bottle_placement", 2),
    ("drawer_matching", 3),
    ("lid_opening", 4),
    ("board_wiping", 5),
    ("box_stacking", 6),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    ap.add_argument("--variant", type=int, default=1)
    ap.add_argument("--cameras-only", action="store_true", help="only world_cameras.png")
    ap.add_argument("tasks", nargs="*", default=list(ALL_TASKS))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.cameras_only:
        for task in args.tasks:
            print(draw(task, args.out, args.variant))
    print(draw_cameras(args.out, CAMERA_CASES))


if __name__ == "__main__":
    main()
