"""The viser replay scene builds headless on a free local port and moves with the plan."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_motion import synthetic_motion

from strep.errors import StrepInputError
from strep.optimize.robot import load_panda
from strep.plan.assemble import assemble_plan
from strep.plan.outputs import write_trajectory_files


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_viewer_builds_and_replays(tmp_path) -> None:
    pytest.importorskip("viser")
    from strep.plan.viewer import build_viewer

    panda = load_panda()
    motion, reference, T0 = synthetic_motion()
    plan = assemble_plan(panda, motion, reference, T0)
    write_trajectory_files(tmp_path, plan, panda.joint_names)
    viewer = build_viewer(tmp_path, host="127.0.0.1", port=_free_port())
    try:
        assert len(viewer._handles) >= 9  # links 0-7, hand, fingers
        viewer.show(plan.grasp_index)
        hand = next(
            h for gid, h in viewer._handles if "hand" in viewer._geoms.geometryObjects[gid].name
        )
        # the hand mesh sits where forward kinematics puts the hand (TCP is 0.1034 m ahead)
        tcp = plan.tcp[plan.grasp_index]
        assert np.linalg.norm(np.asarray(hand.position) - tcp[:3, 3]) < 0.2
        assert np.allclose(viewer._object.position, plan.object_achieved[plan.grasp_index][:3, 3])
    finally:
        viewer.stop()


def test_viewer_rejects_a_directory_without_a_plan(tmp_path) -> None:
    from strep.plan.viewer import load_trajectory

    with pytest.raises(StrepInputError, match=r"trajectory\.npz"):
        load_trajectory(tmp_path)
