"""``strep compile`` on the world's microwave with an ill-posed opening cue (issue 13).

Proposal 0 (the handle's middle) gets the issue's cue: two pixels 4 px apart. Its
candidates stay feasible and, on this case, one of its twins is the cheapest (0.1 %
below the well-posed grasps): the old rule chose it. Now it ranks last, the table and
plan.json say why.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
from compile_support import strep_cmd, world_case


def test_an_ill_posed_cheapest_grasp_loses_to_a_well_posed_near_tie(
    world_dir: Path, skills: dict[str, Path], tmp_path: Path
) -> None:
    scene = tmp_path / "deploy"
    shutil.copytree(world_case(world_dir, "microwave_opening", 1) / "deploy", scene)
    (scene / "deployment.yaml").unlink(missing_ok=True)
    reply = json.loads((scene / "vlm" / "grasps.json").read_text())
    prop = reply["proposals"][0]
    (u0, v0), (u1, v1) = prop["opening"]["pixels"]
    d = np.array([u1 - u0, v1 - v0], float)
    d /= np.linalg.norm(d)
    a = np.array(prop["anchor"], float)
    prop["opening"]["pixels"] = [
        np.rint(a - 2 * d).astype(int).tolist(),
        np.rint(a + 2 * d).astype(int).tolist(),
    ]
    (scene / "vlm" / "grasps.json").write_text(json.dumps(reply))
    out = tmp_path / "plan"
    env = {**os.environ, "COLUMNS": "250"}  # the summary table unwrapped
    proc = subprocess.run(
        [*strep_cmd(), "compile", str(skills["microwave_opening"]), str(scene), "-o", str(out),
         "--no-plots"],
        capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ILL-POSED" in proc.stderr and "ranked after every well-posed" in proc.stderr
    plan = json.loads((out / "plan.json").read_text())
    cands = plan["candidates"]
    ill = [c for c in cands if c["proposal"] == 0]
    assert all(c["feasible"] and c["uncertainty"]["ill_posed"] for c in ill)
    assert all("4 px apart" in c["uncertainty"]["why"][0] for c in ill)
    chosen = cands[plan["chosen"]]
    assert chosen["proposal"] != 0 and not chosen["uncertainty"]["ill_posed"]
    assert chosen["selection"]["rank"] == 0 and chosen["selection"]["verdict"].startswith("chosen")
    feasible = [c for c in cands if c["feasible"]]
    cheapest = min(feasible, key=lambda c: c["selection_cost"])
    if cheapest["proposal"] == 0:  # what the old rule picked: a near-tie, not a clear win
        assert chosen["selection_cost"] <= cheapest["selection_cost"] * 1.05
        assert cheapest["selection"]["verdict"].startswith("ill-posed")
