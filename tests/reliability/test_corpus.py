"""Runs the bad-input corpus (``reliability_corpus.py``): every case exits 2 with no
traceback and a message naming the input; ``docs/reliability.md`` lists its size and
families."""

from __future__ import annotations

import re

import pytest
from reliability_corpus import CASES, Case, families, files
from reliability_support import REPO, Good, assert_refused, run_cli, run_sub

#: Every file strep reads appears in the corpus.
FILES = {
    "rgb.png", "depth.png", "frames/*.png", "camera.yaml", "flow.npz", "vlm/source.json",
    "vlm/deploy.json", "vlm/grasps.json", "skill.yaml", "skill dir", "trajectory.npz",
    "deployment.yaml", "batch manifest", "instruction.txt", "-o", "track video frame",
    "track depth", "tracker output",
}  # fmt: skip


def test_corpus_covers_every_family_and_file() -> None:
    assert len(CASES) >= 90
    assert len({c.id for c in CASES}) == len(CASES)
    assert set(files()) == FILES
    assert min(families().values()) >= 1


def test_docs_list_the_corpus_as_it_is() -> None:
    doc = (REPO / "docs" / "reliability.md").read_text(encoding="utf-8")
    assert f"**{len(CASES)} cases**" in doc
    for family, n in families().items():
        assert re.search(rf"\| {re.escape(family)} \| {n} \|", doc), family


@pytest.mark.parametrize("c", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_refused_with_exit_2_naming_it(c: Case, good: Good) -> None:
    argv, named = c.make(good)
    assert_refused(run_cli(*argv), named)


SUBPROCESS = (
    "rgb.png:deploy-rgb.png-bomb-header",
    "trajectory.npz:crc",
    "vlm/source.json:source-deep",
    "skill.yaml:python-apply-tag",
    "-o:under-a-file",
)


@pytest.mark.parametrize("c", [c for c in CASES if c.id in SUBPROCESS], ids=lambda c: c.id)
def test_a_real_subprocess_agrees(c: Case, good: Good) -> None:
    argv, named = c.make(good)
    assert_refused(run_sub(*argv), named)


@pytest.mark.parametrize("reader", ["sim", "view"])
def test_plan_readers_of_sim_and_view_refuse_a_broken_trajectory(good: Good, reader: str) -> None:
    """``strep sim`` / ``strep view`` read a compile output's trajectory.npz the same way."""
    from strep.errors import StrepInputError

    path = good.out / "trajectory.npz"
    path.write_bytes(path.read_bytes()[:300])  # truncated
    if reader == "sim":
        from strep.sim.run import load_plan as load
    else:
        from strep.plan.viewer import load_trajectory as load
    with pytest.raises(StrepInputError, match=r"trajectory\.npz"):
        load(good.out)
