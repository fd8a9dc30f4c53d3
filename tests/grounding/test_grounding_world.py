"""Grounding accuracy on the synthetic world's six tasks (``strep.world.generate_case``).

Generating a case renders a video and its flow (~30 s each on this machine), so these
tests run only with ``STREP_WORLD_TESTS=1`` (cases go to ``STREP_WORLD_CASES`` or a
temporary folder); ``tests/grounding/eval_world.py`` prints the same numbers as a table.

Bounds: object frames < 1 cm, deployment frame < 3 deg (< 6 deg for a rotationally
symmetric body — apple, bottle, square bar — whose spin only texture shows);
target directions < 3 deg, target positions < 1 cm where the cues determine them (not
the microwave hinge, which lies behind the door face the cues are drawn on, nor the
bar's plate, whose centre the surface pixels only sample: ~1 cm); grasp anchors of
feasible candidates < 1 cm from the oracle's surface point; the oracle's "poor"
proposal is rejected.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest

if os.environ.get("STREP_WORLD_TESTS") != "1":
    pytest.skip("set STREP_WORLD_TESTS=1 to run the world-case tests", allow_module_level=True)

_spec = importlib.util.spec_from_file_location(
    "grounding_eval_world", Path(__file__).with_name("eval_world.py")
)
assert _spec is not None and _spec.loader is not None
ev = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ev)

SYMMETRIC = {"apple_placement", "bottle_placement", "bar_tapping"}


@pytest.fixture(scope="module")
def cases(tmp_path_factory) -> Path:
    root = Path(os.environ.get("STREP_WORLD_CASES", tmp_path_factory.mktemp("world")))
    ev.generate(root)
    return root


@pytest.mark.parametrize("task", ev.TASKS)
def test_world_case(cases: Path, task: str) -> None:
    row = ev.evaluate_case(cases / task)
    assert row["obj_src_pos_m"] < 0.01
    for scene in ("src", "dep"):
        if f"tgt_{scene}_dir_deg" in row:
            assert row[f"tgt_{scene}_dir_deg"] < 3.0
        if f"tgt_{scene}_pos_m" in row and task not in ("microwave_opening", "bar_tapping"):
            assert row[f"tgt_{scene}_pos_m"] < 0.01
    assert row["grasp_anchor_max_m"] < 0.01
    # the oracle's proposals are good, ok, poor: the poor one must be rejected
    assert row["grasp_feasible"][0] == "y" and row["grasp_feasible"][2] == "n"
    assert np.isfinite(row["grasp_tcp_max_m"])
    assert row["obj_dep_pos_m"] < 0.01
    # a rotationally symmetric body's spin is seen only through its texture
    assert row["obj_dep_rot_deg"] < (6.0 if task in SYMMETRIC else 3.0)
