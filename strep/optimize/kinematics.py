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
from typing import Any, TypeVar, cast

import numpy as np

from strep.optimize.robot import RobotModel

_V = TypeVar("_V")

#: Arm joints of the default robot (the Panda); the arrays carry their own count nj.
N_JOINTS = 7
#: Pinocchio revolute joint types the batched chain evaluates, and their axis index.
_AXIS = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


@dataclass(frozen=True)
class TrajectoryKinematics:
    """Kinematics of a trajectory Q (T, nj) in the world (= robot base) frame.

    ``oMi`` (T, nj + 1, 4, 4): joint placements (index 0 = universe); ``J`` (T, 6, nj):
    world-frame joint Jacobian at the origin; ``T_world_tcp`` (T, 4, 4). The TCP is
    carried by the last arm joint (nj).
    """

    Q: np.ndarray
    oMi: np.ndarray
    J: np.ndarray
    T_world_tcp: np.ndarray
    _memo: dict[Any, Any] = field(default_factory=dict, compare=False, repr=False)

    def cached(self, key: Any, compute: Callable[[], _V]) -> _V:
        """A value derived from these kinematics, computed once (e.g. sphere centres)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return cast(_V, self._memo[key])

    @property
    def n_knots(self) -> int:
        return int(self.Q.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.Q.shape[1])

    def point_jacobian(self, p_world: np.ndarray, joint: np.ndarray | int) -> np.ndarray:
        """Linear Jacobians (T, n, 3, nj) of points ``p_world`` (T, n, 3) fixed to joints.

        ``joint`` (n,) or an int: the Pinocchio joint (0..nj) each point moves with;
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
        mask = np.arange(1, self.n_joints + 1)[None, :] <= joints[:, None]  # (n, nj)
        return out * mask[None, :, None, :]

    def angular_jacobian(self) -> np.ndarray:
        """(T, 3, nj) world angular-velocity Jacobian of the last link (and TCP, object)."""
        return self.J[:, 3:, :]


def compute_kinematics(
    panda: RobotModel, Q: np.ndarray, data: Any | None = None, *, backend: str = "numpy"
) -> TrajectoryKinematics:
    """Joint placements, world joint Jacobians and TCP poses at every knot of Q (T, nj).

    ``backend="pinocchio"`` calls ``computeJointJacobians`` once per knot;
    ``backend="numpy"`` (default) evaluates the same chain for all knots at once from
    the Pinocchio model's joint placements (for a serial chain of revolute joints about
    a joint-frame axis a — ``RX``, ``RY``, ``RZ``: ``oMi_j = oMi_{j-1} @ M_j @ R_a(q_j)``,
    Jacobian column ``[p_j x a_j; a_j]``) — identical to 1e-12 (tested) and ~10x faster,
    as it avoids 100 Python round trips per SQP iteration.
    """
    Q = np.array(Q, dtype=float)
    nj = int(panda.model.nq)
    if Q.ndim != 2 or Q.shape[1] != nj:
        raise ValueError(f"compute_kinematics: Q must be (T, {nj}), got {Q.shape}")
    Q.setflags(write=False)
    chain = _chain(panda)
    if backend == "numpy" and chain is not None:
        oMi, J = _batched_chain(chain[0], Q, chain[1])
    else:
        oMi, J = _pinocchio_chain(panda, Q, data)
    T_tcp = oMi[:, nj] @ _tcp_in_last_joint(panda)
    for a in (oMi, J, T_tcp):
        a.setflags(write=False)
    return TrajectoryKinematics(Q=Q, oMi=oMi, J=J, T_world_tcp=T_tcp)


def _pinocchio_chain(
    panda: RobotModel, Q: np.ndarray, data: Any | None
) -> tuple[np.ndarray, np.ndarray]:
    import pinocchio as pin

    model = panda.model
    d = data if data is not None else model.createData()
    n, nj = Q.shape
    oMi = np.empty((n, nj + 1, 4, 4))
    J = np.empty((n, 6, nj))
    oMi_list = d.oMi
    for t in range(n):
        pin.computeJointJacobians(model, d, Q[t])
        J[t] = d.J
        for i in range(nj + 1):
            oMi[t, i] = oMi_list[i].homogeneous
    return oMi, J


def _batched_chain(
    M: np.ndarray, Q: np.ndarray, axes: tuple[int, ...] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """All knots at once: M (nj, 4, 4) joint placements in their parents, Q (T, nj);
    ``axes`` (nj,) the rotation axis index (0 = x, 1 = y, 2 = z) of each joint
    (default: all z)."""
    n, nj = Q.shape
    axes = axes if axes is not None else (2,) * nj
    c, s = np.cos(Q), np.sin(Q)
    R = _rotations(c, s, axes)
    oMi = np.empty((n, nj + 1, 4, 4))
    oMi[:, 0] = np.eye(4)
    for j in range(nj):
        oMi[:, j + 1] = (oMi[:, j] @ M[j]) @ R[:, j]
    # (T, nj, 3) joint axes in the world: the axis column of each joint frame (one
    # axis for all joints, the Panda's z: a view of the same values)
    if len(set(axes)) == 1:
        z = oMi[:, 1:, :3, axes[0]]
    else:
        z = np.moveaxis(oMi[:, np.arange(1, nj + 1), :3, np.array(axes)], 0, 1)
    p = oMi[:, 1:, :3, 3]
    J = np.empty((n, 6, nj))
    # v_o = p x w (twist at the world origin), as np.cross(p, z) computes it
    J[:, 0] = p[..., 1] * z[..., 2] - p[..., 2] * z[..., 1]
    J[:, 1] = p[..., 2] * z[..., 0] - p[..., 0] * z[..., 2]
    J[:, 2] = p[..., 0] * z[..., 1] - p[..., 1] * z[..., 0]
    J[:, 3:] = z.transpose(0, 2, 1)
    return oMi, J


def _rotations(c: np.ndarray, s: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """(T, nj, 4, 4) homogeneous rotations of each joint by angles with cosines c and
    sines s (T, nj) about the x/y/z axis ``axes[j]`` (0, 1, 2) of its frame."""
    R = np.zeros((c.shape[0], len(axes), 4, 4))
    if len(set(axes)) == 1:  # one axis for all joints (the Panda's z): the same values
        a0 = axes[0]
        i0, k0 = (a0 + 1) % 3, (a0 + 2) % 3
        R[:, :, a0, a0] = 1.0
        R[:, :, 3, 3] = 1.0
        R[:, :, i0, i0] = c
        R[:, :, i0, k0] = -s
        R[:, :, k0, i0] = s
        R[:, :, k0, k0] = c
        return R
    jj = np.arange(len(axes))
    a = np.array(axes)
    i = (a + 1) % 3  # (i, k) = (1, 2), (2, 0), (0, 1) for x, y, z
    k = (a + 2) % 3
    R[:, jj, a, a] = 1.0
    R[:, :, 3, 3] = 1.0
    R[:, jj, i, i] = c
    R[:, jj, i, k] = -s
    R[:, jj, k, i] = s
    R[:, jj, k, k] = c
    return R


_CHAIN_CACHE: dict[int, tuple[np.ndarray, tuple[int, ...]] | None] = {}


def _chain(panda: RobotModel) -> tuple[np.ndarray, tuple[int, ...]] | None:
    """((nj, 4, 4) joint placements, axis indices) if the model is a serial chain of
    RX/RY/RZ joints, else None."""
    key = id(panda.model)
    if key not in _CHAIN_CACHE:
        model = panda.model
        nj = int(model.nq)
        kinds = [model.joints[j].shortname() for j in range(1, model.njoints)]
        ok = (
            model.njoints == nj + 1
            and all(k in _AXIS for k in kinds)
            and all(model.parents[j] == j - 1 for j in range(1, nj + 1))
        )
        _CHAIN_CACHE[key] = (
            (
                np.array([model.jointPlacements[j].homogeneous for j in range(1, nj + 1)]),
                tuple(_AXIS[k] for k in kinds),
            )
            if ok
            else None
        )
    return _CHAIN_CACHE[key]


_TCP_CACHE: dict[int, np.ndarray] = {}


def _tcp_in_last_joint(panda: RobotModel) -> np.ndarray:
    """(4, 4) placement of the TCP frame in the last arm joint's frame."""
    key = id(panda.model)
    if key not in _TCP_CACHE:
        frame = panda.model.frames[panda.tcp_frame_id]
        if int(frame.parentJoint) != int(panda.model.nq):
            raise RuntimeError(
                f"TCP frame {frame.name} is carried by joint {frame.parentJoint}, expected the "
                f"last arm joint {panda.model.nq}"
            )
        _TCP_CACHE[key] = np.array(frame.placement.homogeneous)
    return _TCP_CACHE[key]
