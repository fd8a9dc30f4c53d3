"""``strep compile`` end to end, as a subprocess, on the six synthetic-world tasks.

Each task is acquired from its source scene, then compiled (adapt runs first, since the
deployment scene has no binding) at the source configuration (variant 0) and at one
moved configuration (variant 1). A plan must exist (exit 0), respect the Panda's joint
position / velocity / acceleration limits, and carry the object within 5 mm of the
reference through every retain_video phase wherever the reference is reachable.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from compile_support import VARIANTS, Compiled

from strep.optimize.ik import solve_ik
from strep.optimize.robot import load_panda, tcp_pose
from strep.world import TASKS

CASES = [(t, v) for t in TASKS for v in VARIANTS]
RETAIN_TOL_M = 0.005
#: Cases with no plan clear of the scene, which compile must refuse (exit 1) naming why.
#: (drawer_matching v1 was one until the open-gripper fit check: the grasp turned 25 deg
#: about the handle with the jaws opened to 42 mm now clears the lower drawer.)
REFUSED: dict[tuple[str, int], tuple[str, ...]] = {}
#: Cases whose retain_video tracking the scene-collision term holds back from reachable
#: references (the reference is reachable by IK, not clear of the scene), m: in
#: drawer_matching v1 the turned hand passes 1-2 cm above the pulled-out lower drawer and
#: the pull is held up to 20 mm off the reference; the bench's task check passes it
#: (sideways 6.7 mm of the 10 allowed, handle turned 0.5 deg) with no scene collision.
SCENE_HELD = {("drawer_matching", 1): 0.025}


@pytest.mark.parametrize(("task", "variant"), CASES, ids=[f"{t}-v{v}" for t, v in CASES])
def test_compile_gives_a_plan_within_limits_that_tracks_the_reference(
    compiled: dict[tuple[str, int], Compiled], task: str, variant: int
) -> None:
    c = compiled[(task, variant)]
    if (task, variant) in REFUSED:
        assert c.proc.returncode == 1, f"exit {c.proc.returncode}: {c.proc.stderr[-2000:]}"
        for why in REFUSED[(task, variant)]:
            assert why in c.proc.stderr, f"{why!r} not among the reasons: {c.proc.stderr}"
        return
    assert c.proc.returncode == 0, f"exit {c.proc.returncode}: {c.proc.stderr[-2000:]}"
    summary = json.loads(c.proc.stdout)
    assert summary["status"] == "ok" and summary["chosen"] is not None
    plan = c.plan
    assert plan["status"] == "ok" and plan["skill"]["name"] == task
    assert plan["scene"]["adapted"] is True  # no binding in the fresh scene copy
    assert plan["plan"]["limits"]["within_limits"] is True

    z = np.load(c.out / "trajectory.npz")
    panda = load_panda()
    t, q = z["t"], z["q"]
    dt = float(t[1] - t[0])
    assert np.isclose(dt, 0.01)
    assert np.all(q >= panda.q_lower - 1e-9) and np.all(q <= panda.q_upper + 1e-9)
    # independent of the plan's own bookkeeping: finite differences of the samples
    v_fd = np.diff(q, axis=0) / dt
    a_fd = np.diff(q, n=2, axis=0) / dt**2
    assert np.max(np.abs(v_fd) / panda.v_max) <= 1.0
    assert np.max(np.abs(a_fd) / panda.a_max) <= 1.05  # second differences round corners
    assert np.max(np.abs(z["qd"]) / panda.v_max) <= 1.0 + 1e-9
    assert np.max(np.abs(z["qdd"]) / panda.a_max) <= 1.0 + 1e-9

    # the plan is complete: open -> close at grasp_index -> open at release_index
    g, r = int(z["grasp_index"]), int(z["release_index"])
    grip = z["gripper"]
    assert 0 < g < r < t.shape[0] - 1
    # the opening is the widest at which the open gripper fits (at most the 80 mm jaws),
    # recorded with the chosen candidate (strep.optimize.gripper_fit)
    open_m = float(grip[0])
    chosen = next(k for k in plan["candidates"] if k["index"] == plan["chosen"])
    assert 0.0 < open_m <= 0.08 and open_m == pytest.approx(chosen["gripper_open_m"])
    assert chosen["gripper_fit"]["fits"]
    assert np.all(grip[:g] == open_m) and np.all(grip[g:r] < open_m)
    assert np.all(grip[r:] == open_m)
    phase = z["phase"]
    assert np.all(phase[:g] == -1) and np.all(phase[r:] == -2)
    assert set(np.unique(phase[g:r])) <= {-1, *range(len(plan["reference"]["phases"]))}

    # retain_video phases: the achieved object is within 5 mm of the reference wherever the
    # reference is reachable. Reachable = IK (seeded by the plan's own q) finds a TCP pose
    # putting the object at the reference (full pose for full_tracking; for the other modes
    # the reference position with the achieved orientation, since rotation is free there).
    T_tcp_obj = np.linalg.inv(z["tcp"][g]) @ z["object_achieved"][g]
    T_obj_tcp = np.linalg.inv(T_tcp_obj)
    for k, spec in enumerate(plan["reference"]["phases"]):
        if spec["motion"] != "retain_video":
            continue
        idx = np.flatnonzero(phase == k)
        assert idx.size, f"phase {spec['name']} has no samples"
        err = np.linalg.norm(
            z["object_achieved"][idx, :3, 3] - z["object_reference"][idx, :3, 3], axis=1
        )
        if k == 0 and err[0] > RETAIN_TOL_M:
            # The reference starts away from the object's actual initial pose (a
            # target-relative first phase): the grasped object cannot jump there, so the
            # samples until the plan first catches up are not reachable by continuity.
            assert plan["reference"]["start_offset_m"] > RETAIN_TOL_M
            caught = np.flatnonzero(err <= RETAIN_TOL_M)
            assert caught.size, f"{spec['name']}: never within 5 mm of the reference"
            idx, err = idx[caught[0] :], err[caught[0] :]
        tol = SCENE_HELD.get((task, variant), RETAIN_TOL_M)
        if err.max() <= tol:
            continue
        reachable = []
        for j in idx[err > tol][::3]:
            T_want = np.array(z["object_achieved"][j])
            if spec["mode"] == "full_tracking":
                T_want = np.array(z["object_reference"][j])
            T_want[:3, 3] = z["object_reference"][j][:3, 3]
            if solve_ik(panda, T_want @ T_obj_tcp, q[j]).success:
                reachable.append(j)
        far = [
            (
                int(j),
                round(
                    float(
                        np.linalg.norm(
                            z["object_achieved"][j][:3, 3] - z["object_reference"][j][:3, 3]
                        )
                    )
                    * 1000,
                    2,
                ),
            )
            for j in reachable
        ]
        assert not far, f"{spec['name']}: off by > {tol * 1000:.0f} mm where reachable: {far[:10]}"
    # forward kinematics of q composed with the grasp is the achieved object while grasped
    k = (g + r) // 2
    assert np.allclose(tcp_pose(panda, q[k]) @ T_tcp_obj, z["object_achieved"][k], atol=1e-6)


@pytest.mark.parametrize("task", TASKS)
def test_source_configuration_output_is_complete(
    compiled: dict[tuple[str, int], Compiled], task: str
) -> None:
    c = compiled[(task, 0)]
    if c.proc.returncode != 0:
        pytest.fail(f"compile failed: {c.proc.stderr[-1000:]}")
    names = {p.name for p in c.out.iterdir()}
    assert {"plan.json", "trajectory.npz", "trajectory.csv", "joint_trajectory.json"} <= names
    pngs = {p.name for p in (c.out / "plots").iterdir()}
    assert pngs == {"grasp.png", "object_path.png", "joints.png", "tracking.png"}
    header = (c.out / "trajectory.csv").read_text().splitlines()[0]
    assert header == "t,q1,q2,q3,q4,q5,q6,q7,gripper"
    plan = c.plan
    events = [e["name"] for e in plan["plan"]["events"]]
    assert events[:3] == ["start", "pregrasp_reached", "grasp"] and events[-1] == "end"
    assert "release" in events
    assert plan["candidates"][plan["chosen"]]["feasible"] is True
    assert all("violations" in cand for cand in plan["candidates"])
    assert plan["timings"] is not None and plan["files"]["trajectory.npz"]
