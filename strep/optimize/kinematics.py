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

from collections.abc import Callable
from dataclasses import dataclass, field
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
    _memo: dict[Any, np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    def cached(self, key: Any, compute: Callable[[], np.ndarray]) -> np.ndarray:
        """A derived array of these kinematics, computed once (e.g. sphere centres)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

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
    panda: PandaModel, Q: np.ndarray, data: Any | None = None, *, backend: str = "numpy"
) -> TrajectoryKinematics:
    """Joint placements, world joint Jacobians and TCP poses at every knot of Q (T, 7).

    ``backend="pinocchio"`` calls ``computeJointJacobians`` once per knot;
    ``backend="numpy"`` (default) evaluates the same chain for all knots at once from
    the Pinocchio model's joint placements (every Panda joint is a revolute ``RZ``
    joint: ``oMi_j = oMi_{j-1} @ M_j @ Rz(q_j)``, Jacobian column ``[p_j x z_j; z_j]``)
    — identical to 1e-12 (tested) and ~10x faster, as it avoids 100 Python round trips
    per SQP iteration.
    """
    Q = np.array(Q, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != N_JOINTS:
        raise ValueError(f"compute_kinematics: Q must be (T, 7), got {Q.shape}")
    Q.setflags(write=False)
    chain = _chain(panda)
    if backend == "numpy" and chain is not None:
        oMi, J = _batched_chain(chain, Q)
    else:
        oMi, J = _pinocchio_chain(panda, Q, data)
    T_tcp = oMi[:, 7] @ _tcp_in_joint7(panda)
    for a in (oMi, J, T_tcp):
        a.setflags(write=False)
    return TrajectoryKinematics(Q=Q, oMi=oMi, J=J, T_world_tcp=T_tcp)


def _pinocchio_chain(
    panda: PandaModel, Q: np.ndarray, data: Any | None
) -> tuple[np.ndarray, np.ndarray]:
    import pinocchio as pin

    model = panda.model
    d = data if data is not None else model.createData()
    n = Q.shape[0]
    oMi = np.empty((n, 8, 4, 4))
    J = np.empty((n, 6, N_JOINTS))
    oMi_list = d.oMi
    for t in range(n):
        pin.computeJointJacobians(model, d, Q[t])
        J[t] = d.J
        for i in range(8):
            oMi[t, i] = oMi_list[i].homogeneous
    return oMi, J


def _batched_chain(M: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All knots at once: M (7, 4, 4) joint placements in their parents, Q (T, 7)."""
    n = Q.shape[0]
    c, s = np.cos(Q), np.sin(Q)
    oMi = np.empty((n, 8, 4, 4))
    oMi[:, 0] = np.eye(4)
    Rz = np.zeros((n, 4, 4))
    Rz[:, 2, 2] = 1.0
    Rz[:, 3, 3] = 1.0
    for j in range(N_JOINTS):
        Rz[:, 0, 0] = c[:, j]
        Rz[:, 0, 1] = -s[:, j]
        Rz[:, 1, 0] = s[:, j]
        Rz[:, 1, 1] = c[:, j]
        oMi[:, j + 1] = (oMi[:, j] @ M[j]) @ Rz
    z = oMi[:, 1:, :3, 2]  # (T, 7, 3) joint axes in the world
    p = oMi[:, 1:, :3, 3]
    J = np.empty((n, 6, N_JOINTS))
    J[:, :3] = np.cross(p, z).transpose(0, 2, 1)  # v_o = p x w (twist at the world origin)
    J[:, 3:] = z.transpose(0, 2, 1)
    return oMi, J


_CHAIN_CACHE: dict[int, np.ndarray | None] = {}


def _chain(panda: PandaModel) -> np.ndarray | None:
    """(7, 4, 4) joint placements if the model is a serial chain of RZ joints, else None."""
    key = id(panda.model)
    if key not in _CHAIN_CACHE:
        model = panda.model
        ok = model.njoints == N_JOINTS + 1 and all(
            model.joints[j].shortname() == "JointModelRZ" and model.parents[j] == j - 1
            for j in range(1, N_JOINTS + 1)
        )
        _CHAIN_CACHE[key] = (
            np.array([model.jointPlacements[j].homogeneous for j in range(1, N_JOINTS + 1)])
            if ok
            else None
        )
    return _CHAIN_CACHE[key]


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
