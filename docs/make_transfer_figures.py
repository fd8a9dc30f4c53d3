"""Draw docs/img/transfer_<geometry>.png: a source and a transferred trajectory per geometry.

    .venv/bin/python docs/make_transfer_figures.py

Each figure shows the source object trajectory (grey) relative to the source target,
and the deployment reference built by ``strep.transfer.build.build_reference``
(colour; dashed = transition phase) relative to the deployment target, with object
frame triads (x red, y green, z blue) along the way.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from scipy.spatial.transform import Rotation

from strep.geometry.se3 import interpolate_poses, make_pose, rotation_about
from strep.geometry.target import Target
from strep.skill.models import Phase
from strep.transfer.build import build_reference
from strep.transfer.transition import min_jerk
from strep.vocab import Geometry, MotionSource, Reference

OUT = Path(__file__).parent / "img"
FPS = 30.0
Z = np.array([0.0, 0.0, 1.0])


def _segment(Ta: np.ndarray, Tb: np.ndarray, n: int) -> np.ndarray:
    return interpolate_poses(Ta, Tb, min_jerk(np.arange(n) / max(n - 1, 1)))


def _pose(p: list[float], rv: list[float] | None = None) -> np.ndarray:
    R = np.eye(3) if rv is None else Rotation.from_rotvec(np.radians(rv)).as_matrix()
    return make_pose(R, np.asarray(p, dtype=float))


def _phases(n_transition: int, n_total: int) -> list[Phase]:
    return [
        Phase(name="approach", frames=[0, n_transition - 1], motion=MotionSource.transition),
        Phase(
            name="act",
            frames=[n_transition, n_total - 1],
            motion=MotionSource.retain_video,
            reference=Reference.target,
        ),
    ]


def scenario(g: Geometry) -> dict:  # type: ignore[type-arg]
    """Source trajectory, targets, deployment start and options for geometry ``g``."""
    if g is Geometry.point:  # apple placement: carry to a point and set down
        a, b, c = _pose([0.45, -0.15, 0.04]), _pose([0.55, 0.0, 0.18]), _pose([0.6, 0.12, 0.04])
        T = np.concatenate([_segment(a, b, 40), _segment(b, c, 50)])
        src = Target(g, point=np.array([0.6, 0.12, 0.0]))
        dep = Target(g, point=np.array([0.5, -0.2, 0.1]))
        return {"T": T, "src": src, "dep": dep, "T0d": _pose([0.35, 0.1, 0.04]), "n_tr": 30}
    if g is Geometry.point_normal:  # upright placement on a tilted shelf
        a = _pose([0.45, -0.15, 0.06])
        b = _pose([0.55, 0.05, 0.2], [0, 30, 0])
        c = _pose([0.6, 0.12, 0.06])
        T = np.concatenate([_segment(a, b, 40), _segment(b, c, 50)])
        src = Target(g, point=np.array([0.6, 0.12, 0.0]), normal=Z)
        n_d = rotation_about([1.0, 0, 0], np.radians(-35)) @ Z
        dep = Target(g, point=np.array([0.55, -0.15, 0.15]), normal=n_d)
        return {"T": T, "src": src, "dep": dep, "T0d": _pose([0.35, 0.15, 0.06]), "n_tr": 30}
    if g is Geometry.plane:  # table wiping -> wiping a tilted board
        t = np.arange(120) / FPS
        start = _pose([0.5, -0.1, 0.03])
        lower = _pose([0.5, -0.1, 0.02])
        wipe = np.stack(
            [
                0.5 + 0.08 * np.sin(2 * np.pi * 0.6 * t),
                -0.1 + 0.25 * t / t[-1],
                0.02 + 0.006 * np.sin(2 * np.pi * 2.0 * t),  # the video's normal wobble
            ],
            axis=1,
        )
        T = np.concatenate([_segment(start, lower, 20), make_pose(np.eye(3), wipe)])
        src = Target(g, point=np.array([0.5, 0.0, 0.0]), normal=Z)
        n_d = rotation_about([0, 1.0, 0], np.radians(-40)) @ Z
        dep = Target(g, point=np.array([0.65, -0.05, 0.25]), normal=n_d)
        return {
            "T": T,
            "src": src,
            "dep": dep,
            "T0d": _pose([0.3, 0.1, 0.02]),
            "n_tr": 20,
            "h": 0.02,
        }
    if g is Geometry.axis:  # door opening about a hinge; the door rests until grasped
        hinge_s = np.array([0.7, 0.2, 0.0])
        p0 = np.array([0.7, -0.15, 0.3])
        angles = np.radians(80) * min_jerk(np.arange(90) / 89)
        R = rotation_about(Z, angles)
        p = hinge_s + (p0 - hinge_s) @ np.swapaxes(R, 1, 2)
        T = np.concatenate([np.repeat(_pose(p0.tolist())[None], 30, axis=0), make_pose(R, p)])
        src = Target(g, point=hinge_s, direction=Z)
        hinge_d = np.array([0.45, -0.1, 0.0])
        dep = Target(g, point=hinge_d, direction=Z)
        # the deployment door is turned by -60 deg about its hinge (radius 0.35 m as in source)
        phi = np.radians(-150)
        p0d = hinge_d + np.array([0.35 * np.cos(phi), 0.35 * np.sin(phi), 0.3])
        T0d = _pose(p0d.tolist(), [0, 0, -60])
        return {"T": T, "src": src, "dep": dep, "T0d": T0d, "n_tr": 30}
    # full_6D_pose: drawer matching, insert into a target frame
    Tg_s = _pose([0.65, 0.1, 0.1])
    pre = Tg_s @ _pose([-0.12, 0.0, 0.05], [0, 0, 0])
    T = np.concatenate(
        [
            _segment(_pose([0.45, -0.15, 0.05]), pre, 40),
            _segment(pre, Tg_s @ _pose([-0.12, 0, 0]), 20),
            _segment(Tg_s @ _pose([-0.12, 0, 0]), Tg_s, 30),
        ]
    )
    src = Target(g, pose=Tg_s)
    dep = Target(g, pose=_pose([0.5, -0.2, 0.2], [0, 0, -50]))
    return {"T": T, "src": src, "dep": dep, "T0d": _pose([0.3, 0.15, 0.05]), "n_tr": 40}


def _triads(ax, T: np.ndarray, every: int, scale: float = 0.03, alpha: float = 1.0) -> None:  # type: ignore[no-untyped-def]
    for Ti in T[::every]:
        for k, col in enumerate(("tab:red", "tab:green", "tab:blue")):
            e = Ti[:3, 3] + scale * Ti[:3, k]
            ax.plot(*np.stack([Ti[:3, 3], e]).T, color=col, lw=1.0, alpha=alpha)


def _draw_target(ax, tgt: Target, color: str) -> None:  # type: ignore[no-untyped-def]
    p = tgt.reference_point
    ax.scatter(*p, color=color, s=40, marker="*")
    if tgt.kind in (Geometry.point_normal, Geometry.plane) and tgt.normal is not None:
        ax.quiver(*p, *(0.1 * tgt.normal), color=color, lw=1.5)
        if tgt.kind is Geometry.plane:
            n = tgt.normal
            u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
            u /= np.linalg.norm(u)
            v = np.cross(n, u)
            s = np.linspace(-0.2, 0.2, 2)
            S, W = np.meshgrid(s, s)
            P = p[:, None, None] + u[:, None, None] * S + v[:, None, None] * W
            ax.plot_surface(P[0], P[1], P[2], color=color, alpha=0.12)
    if tgt.kind is Geometry.axis and tgt.direction is not None:
        seg = np.stack([p - 0.05 * tgt.direction, p + 0.4 * tgt.direction])
        ax.plot(*seg.T, color=color, lw=2, ls="-.")
    if tgt.kind is Geometry.full_6D_pose and tgt.pose is not None:
        _triads(ax, tgt.pose[None], 1, scale=0.07)


def draw(g: Geometry) -> Path:
    sc = scenario(g)
    T = sc["T"]
    N, n_tr = T.shape[0], sc["n_tr"]
    ref = build_reference(
        T,
        _phases(n_tr, N),
        [None, None],
        g,
        sc["src"],
        sc["dep"],
        sc["T0d"],
        fps=FPS,
        contact_offset_m=sc.get("h", 0.0),
    )
    Td = ref.T_world_obj
    fig = plt.figure(figsize=(12, 5.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.plot(*T[:, :3, 3].T, color="0.55", lw=2, label="source T^s(t)")
    _triads(ax, T, 15, alpha=0.35)
    _draw_target(ax, sc["src"], "0.4")
    ax.plot(*Td[:n_tr, :3, 3].T, color="tab:orange", lw=2, ls="--", label="deployment: transition")
    ax.plot(
        *Td[n_tr:, :3, 3].T, color="tab:purple", lw=2.5, label="deployment: retain_video (target)"
    )
    _triads(ax, Td, 15)
    _draw_target(ax, sc["dep"], "tab:purple")
    ax.scatter(*sc["T0d"][:3, 3], color="tab:orange", s=30, label="T^d(0)")
    allp = np.concatenate([T[:, :3, 3], Td[:, :3, 3]])
    c, r = allp.mean(axis=0), max(np.ptp(allp, axis=0).max() / 2, 0.1) * 1.1
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(max(c[2] - r, -0.05), max(c[2] - r, -0.05) + 2 * r)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{g.value}: source (grey) and transferred (colour)")
    ax.legend(loc="upper left", fontsize=8)
    # Right: a second, unambiguous view. The plane rule: height of the object origin
    # above its plane over time; otherwise a top view (x-y).
    ax2 = fig.add_subplot(1, 2, 2)
    if g is Geometry.plane:
        frames = np.arange(N)
        h_s = (T[:, :3, 3] - sc["src"].point) @ sc["src"].normal
        h_d = (Td[:, :3, 3] - sc["dep"].point) @ sc["dep"].normal
        ax2.plot(frames, 1e3 * h_s, color="0.55", lw=2, label="source: n^s . (p^s - p_g^s)")
        ax2.plot(frames, 1e3 * h_d, color="tab:purple", lw=2, label="deployment: n^d . (p - p_g^d)")
        ax2.axhline(1e3 * sc.get("h", 0.0), color="k", ls=":", lw=1, label="contact offset h")
        ax2.set_xlabel("source frame")
        ax2.set_ylabel("height of the object origin above its plane [mm]")
        ax2.set_title("plane rule: the normal variation is removed, contact kept")
    else:
        ax2.plot(T[:, 0, 3], T[:, 1, 3], color="0.55", lw=2, label="source")
        ax2.plot(
            Td[:n_tr, 0, 3], Td[:n_tr, 1, 3], color="tab:orange", lw=2, ls="--", label="transition"
        )
        ax2.plot(Td[n_tr:, 0, 3], Td[n_tr:, 1, 3], color="tab:purple", lw=2.5, label="retain_video")
        for tgt, col in ((sc["src"], "0.4"), (sc["dep"], "tab:purple")):
            ax2.scatter(*tgt.reference_point[:2], color=col, marker="*", s=80)
        for Ti in Td[::15]:
            ax2.arrow(
                Ti[0, 3], Ti[1, 3], 0.03 * Ti[0, 0], 0.03 * Ti[1, 0], color="tab:red", width=0.001
            )
        for Ti in T[::15]:
            ax2.arrow(
                Ti[0, 3],
                Ti[1, 3],
                0.03 * Ti[0, 0],
                0.03 * Ti[1, 0],
                color="tab:red",
                alpha=0.3,
                width=0.001,
            )
        ax2.set_aspect("equal")
        ax2.set_xlabel("x [m]")
        ax2.set_ylabel("y [m]")
        ax2.set_title("top view (stars: target reference points; red: object x axis)")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"transfer_{g.value}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    for g in Geometry:
        print(draw(g))


if __name__ == "__main__":
    main()
