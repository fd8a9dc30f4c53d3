"""One plan, one case: load, build, simulate, judge (what ``strep sim`` and the bench call).

``trajectory.npz`` is a compile output's (or a baseline's, SPEC section 7) and ``case``
a world case directory with its ``truth.json``. Frames: world = Panda base; metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from strep.bench.checks import TaskOutcome
from strep.sim.control import PlanStream, stream_from_npz
from strep.sim.execute import SimRecord, simulate
from strep.sim.judge import PhysicalOutcome, PhysicsTolerances, judge, kinematic_outcome
from strep.sim.scene import SimScene, build_scene
from strep.world.truth import WorldTruth


@dataclass
class SimResult:
    """The simulated execution of a plan and both judgements of it."""

    scene: SimScene
    stream: PlanStream
    record: SimRecord
    planned_tcp: np.ndarray
    physical: PhysicalOutcome
    kinematic: TaskOutcome

    @property
    def disagreement(self) -> list[str]:
        """Why physics and kinematics disagree (empty when they agree)."""
        if self.physical.success == self.kinematic.success:
            return []
        if self.kinematic.success:
            return [f"physics: {r}" for r in self.physical.reasons]
        return [f"kinematics: {r}" for r in self.kinematic.reasons]


def load_plan(path: Path) -> dict[str, np.ndarray]:
    """The arrays of ``trajectory.npz`` (``path`` is the file or a compile output dir)."""
    path = Path(path)
    if path.is_dir():
        path = path / "trajectory.npz"
    from strep.fileio import read_npz

    return read_npz(path, what="plan's trajectory.npz")


def planned_tcp(arrays: dict[str, np.ndarray], q: np.ndarray) -> np.ndarray:
    """The plan's TCP poses (M, 4, 4): its ``tcp`` array, else forward kinematics of ``q``."""
    if "tcp" in arrays and arrays["tcp"].shape == (q.shape[0], 4, 4):
        return np.asarray(arrays["tcp"], float)
    from strep.optimize.robot import load_panda, tcp_pose

    panda = load_panda()
    data = panda.new_data()
    return np.stack([tcp_pose(panda, qi, data) for qi in q])


def run_sim(
    arrays: dict[str, np.ndarray],
    truth: WorldTruth,
    *,
    speedup: float = 1.0,
    tolerances: PhysicsTolerances | None = None,
    progress: Any = None,
    source: str = "trajectory.npz",
) -> SimResult:
    """Execute ``arrays`` (a trajectory.npz) in ``truth``'s scene and judge it.

    ``speedup`` > 1 streams the same path that many times faster (a stress test).
    """
    stream = stream_from_npz(arrays, source)
    tcp = planned_tcp(arrays, stream.q)
    if speedup != 1.0:
        stream = stream.retimed(speedup)
    scene = build_scene(truth)
    record = simulate(scene, stream, progress=progress)
    reference = arrays.get("object_reference", arrays.get("object_achieved"))
    physical = judge(scene, stream, record, tcp, reference, tolerances)
    kinematic = kinematic_outcome(truth, arrays)
    return SimResult(scene, stream, record, tcp, physical, kinematic)
