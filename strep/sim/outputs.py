"""What ``strep sim`` writes: ``sim.json`` (outcome), ``sim.npz`` (record) and plots.

``sim.npz``: the :class:`~strep.sim.execute.SimRecord` arrays plus ``planned_tcp``
(M, 4, 4) and ``planned_object`` (M, 4, 4) (the plan's welded object, SPEC section 7).
Plots (``plots/``): ``sim_tcp.png`` planned vs executed TCP position and its error,
``sim_object.png`` planned vs simulated object position, ``sim_force.png`` grip,
support, hand and collision forces. Seconds, metres, newtons.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from strep.fileio import replace_dir
from strep.plan.outputs import to_jsonable, write_json, write_npz
from strep.sim.run import SimResult


def summary(result: SimResult, command: str = "") -> dict[str, Any]:
    """The JSON-safe outcome of a simulated execution."""
    rec = result.record
    return {
        "command": command,
        "task": result.scene.truth.task,
        "physical": {
            "success": result.physical.success,
            "reasons": result.physical.reasons,
            "metrics": result.physical.metrics,
        },
        "kinematic": {
            "success": result.kinematic.success,
            "reasons": result.kinematic.reasons,
            "metrics": result.kinematic.metrics,
        },
        "disagreement": result.disagreement,
        "simulation": {
            "timestep_s": float(result.scene.model.opt.timestep),
            "steps": rec.sim_steps,
            "plan_samples": rec.plan_samples,
            "recorded_samples": int(rec.t.shape[0]),
            "duration_s": float(rec.t[-1]),
            "manipulated": result.scene.manipulated,
            "kind": result.scene.kind,
        },
    }


def write_sim_outputs(
    out: Path,
    result: SimResult,
    arrays: dict[str, np.ndarray],
    *,
    command: str = "",
    plots: bool = True,
) -> Path:
    """Write ``out`` (replacing an earlier simulation output there) and return it."""

    import tempfile

    out = Path(out).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        rec = result.record.arrays()
        rec["planned_tcp"] = result.planned_tcp
        if "object_achieved" in arrays:
            rec["planned_object"] = np.asarray(arrays["object_achieved"], float)
        write_npz(tmp / "sim.npz", rec)
        write_json(tmp / "sim.json", to_jsonable(summary(result, command)))
        if plots:
            (tmp / "plots").mkdir()
            plot_sim(tmp / "plots", result, arrays)
        replace_dir(tmp, out)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def plot_sim(folder: Path, result: SimResult, arrays: dict[str, np.ndarray]) -> None:
    """The three plots of a simulated execution into ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = result.record
    M = rec.plan_samples
    t = rec.t[:M]
    err = np.linalg.norm(rec.tcp[:M, :3, 3] - result.planned_tcp[:M, :3, 3], axis=1)
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for k, c in enumerate("xyz"):
        ax[0].plot(t, result.planned_tcp[:M, k, 3], color=f"C{k}", label=f"planned {c}")
        ax[0].plot(t, rec.tcp[:M, k, 3], color=f"C{k}", ls="--", label=f"executed {c}")
    ax[0].set_ylabel("TCP position, m")
    ax[0].legend(ncol=3, fontsize=7)
    ax[1].plot(t, err * 1000, color="k")
    ax[1].axhline(5.0, color="r", ls=":", label="5 mm")
    ax[1].set_ylabel("TCP error, mm")
    ax[1].set_xlabel("t, s")
    ax[1].legend(fontsize=7)
    ax[0].set_title(
        f"{result.scene.truth.task}: planned vs simulated TCP (max {err.max() * 1000:.2f} mm)"
    )
    fig.tight_layout()
    fig.savefig(folder / "sim_tcp.png", dpi=110)
    plt.close(fig)

    T_obj = rec.body @ result.scene.T_body_obj
    fig, ax = plt.subplots(figsize=(8, 4))
    for k, c in enumerate("xyz"):
        if "object_achieved" in arrays:
            ax.plot(t, arrays["object_achieved"][:M, k, 3], color=f"C{k}", label=f"planned {c}")
        ax.plot(rec.t, T_obj[:, k, 3], color=f"C{k}", ls="--", label=f"simulated {c}")
    for i, name in ((result.stream.grasp_index, "close"), (result.stream.release_index, "release")):
        ax.axvline(rec.t[i], color="grey", ls=":")
        ax.text(rec.t[i], ax.get_ylim()[1], name, fontsize=7, va="top")
    ax.set_xlabel("t, s")
    ax.set_ylabel("object position, m")
    ax.legend(ncol=3, fontsize=7)
    ax.set_title("object: planned (welded to the TCP) vs simulated")
    fig.tight_layout()
    fig.savefig(folder / "sim_object.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(rec.t, rec.grip_force, label="grip (squeeze)")
    ax.plot(rec.t, np.linalg.norm(rec.hand_force, axis=1), label="|hand on object|")
    ax.plot(rec.t, rec.support_force, label="object on supports")
    ax.plot(rec.t, rec.collision_force, label="robot collisions")
    ax.set_xlabel("t, s")
    ax.set_ylabel("force, N")
    ax.legend(fontsize=7)
    ax.set_title("contact forces")
    fig.tight_layout()
    fig.savefig(folder / "sim_force.png", dpi=110)
    plt.close(fig)
