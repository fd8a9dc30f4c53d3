"""The Franka Panda model: example-robot-data URDF/SRDF through Pinocchio.

Arm joints only (the two finger joints are locked open); world frame = base frame
``panda_link0``; tool frame ``panda_hand_tcp`` (approach along its z axis, jaws
opening along its y axis). Joint limits: position and velocity from the URDF,
acceleration from the Franka data sheet.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
TCP_FRAME = "panda_hand_tcp"
#: Franka Emika Panda data sheet, rad/s^2.
ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: The SRDF "default" state: a comfortable ready pose in front of the base.
Q_READY = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])
#: Maximum jaw opening of the Panda hand, metres.
GRIPPER_MAX_OPENING = 0.08


def robots_share_dir() -> Path:
    """The ``example-robot-data/robots`` folder of the installed cmeel package."""
    import sys

    for base in [Path(p) for p in sys.path] + [Path(sys.prefix) / "lib"]:
        candidate = base / "cmeel.prefix" / "share" / "example-robot-data" / "robots"
        if candidate.is_dir():
            return candidate
    import cmeel  # type: ignore[import-untyped]

    candidate = Path(cmeel.__file__).parent.parent / "cmeel.prefix/share/example-robot-data/robots"
    if candidate.is_dir():
        return candidate
    raise FileNotFoundError("example-robot-data is not installed: pip install example-robot-data")


@dataclass(frozen=True)
class PandaModel:
    """Reduced Pinocchio model of the Panda arm and its limits (radians, rad/s, rad/s^2)."""

    model: Any
    tcp_frame_id: int
    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    urdf_path: Path
    srdf_path: Path
    package_dir: Path
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    def new_data(self) -> Any:
        return self.model.createData()


@lru_cache(maxsize=1)
def load_panda() -> PandaModel:
    """Load the Panda arm with the fingers locked at half opening (cached per process)."""
    import pinocchio as pin

    share = robots_share_dir()
    urdf = share / "panda_description" / "urdf" / "panda.urdf"
    srdf = share / "panda_description" / "srdf" / "panda.srdf"
    full = pin.buildModelFromUrdf(str(urdf))
    lock = [full.getJointId(n) for n in ("panda_finger_joint1", "panda_finger_joint2")]
    q_lock = pin.neutral(full)
    q_lock[full.idx_qs[lock[0]]] = 0.04
    q_lock[full.idx_qs[lock[1]]] = 0.04
    model = pin.buildReducedModel(full, lock, q_lock)
    return PandaModel(
        model=model,
        tcp_frame_id=int(model.getFrameId(TCP_FRAME)),
        q_lower=np.array(model.lowerPositionLimit, dtype=float),
        q_upper=np.array(model.upperPositionLimit, dtype=float),
        v_max=np.array(model.velocityLimit, dtype=float),
        a_max=ACCELERATION_LIMITS.copy(),
        urdf_path=urdf,
        srdf_path=srdf,
        package_dir=share,
    )


def tcp_pose(panda: PandaModel, q: np.ndarray, data: Any | None = None) -> np.ndarray:
    """Forward kinematics: the (4, 4) world-from-TCP pose at joint configuration q (7,)."""
    import pinocchio as pin

    data = data if data is not None else panda.new_data()
    pin.framesForwardKinematics(panda.model, data, np.asarray(q, dtype=float))
    return np.array(data.oMf[panda.tcp_frame_id].homogeneous)
