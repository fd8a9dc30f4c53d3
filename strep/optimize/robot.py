"""The arm model: a robot description (``strep.robots``) loaded through Pinocchio.

:func:`load_robot` reads the description's example-robot-data URDF, locks every joint
that is not an arm joint (the fingers, at the description's values, others at zero),
adds the TCP frame when the description defines it by an offset, and attaches the
limits: position and velocity from the URDF (velocity overridable), acceleration and
jerk from the description. World frame = the robot's base frame (URDF root); tool frame
= the description's TCP (approach along its z axis, jaws opening along its y axis).

The module-level constants are the Panda's (the default robot), kept for the Panda-only
parts (``strep.sim``); the compiler reads every robot fact from a :class:`RobotModel`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from strep.robots.description import RobotDescription

JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
TCP_FRAME = "panda_hand_tcp"
#: Franka Emika Panda data sheet, rad/s^2.
ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
#: Franka Emika Panda data sheet jerk limits, rad/s^3 (the plan reports them, it does not
#: enforce them); a described robot has its own (``RobotModel.j_max``).
JERK_LIMITS = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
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


@dataclass(frozen=True, eq=False)
class RobotModel:
    """Reduced Pinocchio model of an arm and its limits (radians, rad/s, rad/s^2, rad/s^3).

    ``package_dir`` is example-robot-data's ``robots`` share directory; ``srdf_path`` is
    None when the description has no SRDF.
    """

    model: Any
    tcp_frame_id: int
    q_lower: np.ndarray
    q_upper: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    urdf_path: Path
    srdf_path: Path | None
    package_dir: Path
    joint_names: tuple[str, ...] = field(default=JOINT_NAMES)
    description: RobotDescription | None = field(default=None, compare=False, repr=False)
    q_ready: np.ndarray = field(default_factory=lambda: Q_READY.copy(), compare=False)
    j_max: np.ndarray | None = field(default=None, compare=False)

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def name(self) -> str:
        return self.description.name if self.description is not None else "panda"

    @property
    def gripper_max_opening(self) -> float:
        """Maximum jaw opening, m."""
        d = self.description
        return d.gripper.jaw_max_m if d is not None else GRIPPER_MAX_OPENING

    def new_data(self) -> Any:
        return self.model.createData()


#: The Panda's model is a :class:`RobotModel` (the name older code uses).
PandaModel = RobotModel


def load_panda() -> RobotModel:
    """The Panda arm with the fingers locked open (cached per process)."""
    return load_robot("panda")


def load_robot(robot: str | Path | RobotDescription = "panda") -> RobotModel:
    """The model of a shipped robot name, a description file, or a description (cached)."""
    from strep.robots.description import RobotDescription, load_description

    desc = robot if isinstance(robot, RobotDescription) else load_description(robot)
    key = desc.model_dump_json()
    if key not in _MODELS:
        _MODELS[key] = _build_robot(desc)
    return _MODELS[key]


_MODELS: dict[str, RobotModel] = {}


def _build_robot(desc: RobotDescription) -> RobotModel:
    import pinocchio as pin

    from strep.errors import StrepInputError

    share = robots_share_dir()
    urdf = share / desc.urdf
    srdf = share / desc.srdf if desc.srdf else None
    for what, path in (("urdf", urdf), ("srdf", srdf)):
        if path is not None and not path.is_file():
            raise StrepInputError(f"robot {desc.name}: {what}: {path} not found")
    full = pin.buildModelFromUrdf(str(urdf))
    names = list(full.names)
    missing = [j for j in desc.arm_joints if j not in names]
    if missing:
        raise StrepInputError(f"robot {desc.name}: arm_joints: {missing} not in {desc.urdf}")
    lock_values = dict(desc.gripper.locked_joints)
    lock_ids = [full.getJointId(n) for n in names[1:] if n not in desc.arm_joints]
    q_lock = pin.neutral(full)
    for jid in lock_ids:
        q_lock[full.idx_qs[jid]] = lock_values.get(names[jid], 0.0)
    model = pin.buildReducedModel(full, lock_ids, q_lock) if lock_ids else full
    if tuple(model.names[1:]) != tuple(desc.arm_joints):
        raise StrepInputError(
            f"robot {desc.name}: arm_joints must be a serial chain in URDF order, got "
            f"{list(model.names[1:])} after locking the other joints"
        )
    _add_tcp_frame(model, desc)
    if not model.existFrame(desc.tcp.frame):
        raise StrepInputError(f"robot {desc.name}: tcp.frame: no frame {desc.tcp.frame!r}")
    v_urdf = np.array(model.velocityLimit, dtype=float)
    v_max = np.array(desc.limits.velocity, dtype=float) if desc.limits.velocity else v_urdf
    return RobotModel(
        model=model,
        tcp_frame_id=int(model.getFrameId(desc.tcp.frame)),
        q_lower=np.array(model.lowerPositionLimit, dtype=float),
        q_upper=np.array(model.upperPositionLimit, dtype=float),
        v_max=v_max,
        a_max=np.array(desc.limits.acceleration, dtype=float),
        urdf_path=urdf,
        srdf_path=srdf,
        package_dir=share,
        joint_names=tuple(desc.arm_joints),
        description=desc,
        q_ready=np.array(desc.ready, dtype=float),
        j_max=np.array(desc.limits.jerk, dtype=float),
    )


def frame_placement(xyz: list[float], rpy: list[float]) -> Any:
    """pin.SE3 of a URDF-style offset: translation xyz (m), fixed-axis roll-pitch-yaw (rad)."""
    import pinocchio as pin

    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz, dtype=float))


def _add_tcp_frame(model: Any, desc: RobotDescription) -> None:
    """Add the description's TCP frame at its offset in ``tcp.parent`` (if it defines one)."""
    import pinocchio as pin

    from strep.errors import StrepInputError

    tcp = desc.tcp
    if tcp.parent is None:
        return
    if model.existFrame(tcp.frame):
        raise StrepInputError(
            f"robot {desc.name}: tcp.frame: {tcp.frame!r} already exists in the URDF "
            "(drop tcp.parent to use it as is)"
        )
    if not model.existFrame(tcp.parent):
        raise StrepInputError(f"robot {desc.name}: tcp.parent: no frame {tcp.parent!r}")
    pid = model.getFrameId(tcp.parent)
    parent = model.frames[pid]
    placement = parent.placement * frame_placement(tcp.xyz, tcp.rpy)
    model.addFrame(pin.Frame(tcp.frame, parent.parentJoint, pid, placement, pin.FrameType.OP_FRAME))


def tcp_pose(panda: RobotModel, q: np.ndarray, data: Any | None = None) -> np.ndarray:
    """Forward kinematics: the (4, 4) world-from-TCP pose at joint configuration q (nq,)."""
    import pinocchio as pin

    data = data if data is not None else panda.new_data()
    pin.framesForwardKinematics(panda.model, data, np.asarray(q, dtype=float))
    return np.array(data.oMf[panda.tcp_frame_id].homogeneous)
