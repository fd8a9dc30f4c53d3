"""Batched forward kinematics and Jacobians of a joint trajectory (Pinocchio, per knot).

One ``computeJointJacobians`` per knot per SQP iteration gives every joint pose
``oMi`` and the world-frame joint Jacobian ``data.J`` (columns = joint twists
``[v_o; w]`` expressed at the world origin). Everything else — TCP and object poses,
the linear Jacobian of any point attached to any link — is computed from those with
vectorised numpy over all knots: the velocity of a world point ``p`` carried by joint
``j`` is ``sum_{i<=j} (v_o,i + w_i x p) qdot_i``.

Like pink's ``Configuration``, a :class:`TrajectoryKinematics` is built from ``Q`` and
holds it read-only: holding one proves the kinematics are current.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from strep.optimize.robot import PandaModel

N_JOINTS = 7


@dataclass(frozen=True)
class TrajectoryKinematics:
    """Kinematics of a trajectory Q (T, 7) in the world (= ``panda_link0``) frame.

    ``oMi`` (T, 8, 4, 4): joint placements (index 0 = universe); ``J`` (T, 6, 7):
    world-frame joint Jacobian at the origin; ``T_world_tcp`` (T, 4, 4).
    """

    Q: np.ndarray
    oMi: np.ndarray
    J: np.ndarray
    T_world_tcp: np.ndarray

    @property
    def n_knots(self) -> int:
        return int(self.Q.shape[0])

    def point_jacobian(self, p_world: np.ndarray, joint: np.ndarray | int) -> np.ndarray:
        """Linear Jacobians (T, n, 3, 7) of points ``p_world`` (T, n, 3) fixed to joints.

        ``joint`` (n,) or an int: the Pinocchio joint (0..7) each point moves with;
        columns of joints after it are zero.
        """
        Jv = self.J[:, None, :3, :]  # (T,1,3,7)
        Jw = self.J[:, None, 3:, :]
        # w x p, column-wise: (T, n, 3, 7)
        p = p_world[..., :, None]
        cross = np.stack(
            (
                Jw[:, :, 1] * p[..., 2, :] - Jw[:, :, 2] * p[..., 1, :],
                Jw[:, :, 2] * p[..., 0, :] - Jw[:, :, 0] * p[..., 2, :],
                Jw[:, :, 0] * p[..., 1, :] - Jw[:, :, 1] * p[..., 0, :],
            ),
            axis=-2,
        )
        out = Jv + cross
        joints = np.broadcast_to(np.asarray(joint), (p_world.shape[1],))
        mask = np.arange(1, N_JOINTS + 1)[None, :] <= joints[:, None]  # (n, 7)
        return out * mask[None, :, None, :]

    def angular_jacobian(self) -> np.ndarray:
        """(T, 3, 7) world angular-velocity Jacobian of the last link (and TCP, object)."""
        return self.J[:, 3:, :]


def compute_kinematics(
    panda: PandaModel, Q: np.ndarray, data: Any | None = None
) -> TrajectoryKinematics:
    """Run Pinocchio once per knot: joint placements, joint Jacobians, TCP poses."""
    import pinocchio as pin

    model = panda.model
    d = data if data is not None else model.createData()
    Q = np.array(Q, dtype=float)
    Q.setflags(write=False)
    n = Q.shape[0]
    oMi = np.empty((n, 8, 4, 4))
    J = np.empty((n, 6, N_JOINTS))
    oMi_list = d.oMi
    for t in range(n):
        pin.computeJointJacobians(model, d, Q[t])
        J[t] = d.J
        for i in range(8):
            oMi[t, i] = oMi_list[i].homogeneous
    T_tcp = oMi[:, 7] @ _tcp_in_joint7(panda)
    for a in (oMi, J, T_tcp):
        a.setflags(write=False)
    return TrajectoryKinematics(Q=Q, oMi=oMi, J=J, T_world_tcp=T_tcp)


_TCP_CACHE: dict[int, np.ndarray] = {}


def _tcp_in_joint7(panda: PandaModel) -> np.ndarray:
    """(4, 4) placement of the TCP frame in joint 7's frame."""
    key = id(panda.model)
    if key not in _TCP_CACHE:
        frame = panda.model.frames[panda.tcp_frame_id]
        if int(frame.parentJoint) != N_JOINTS:
            raise RuntimeError("panda_hand_tcp is expected to be carried by panda_joint7")
        _TCP_CACHE[key] = np.array(frame.placement.homogeneous)
    return _TCP_CACHE[key]
