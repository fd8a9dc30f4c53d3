"""Compile's assemble stage: a plan whose open gripper sweeps into the released object
with every retreat tried gives way to the next candidate's plan that clears it."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from strep.stages.compile import first_complete_plan


def _plan(swept: bool) -> Any:
    retreat: dict[str, Any] = {"released_object_link": None}
    if swept:
        retreat = {
            "released_object_link": "panda_hand",
            "released_object_penetration_m": 0.0256,
            "released_object_note": "no retreat tried clears the released object: 0.10 m: ...",
        }
    return SimpleNamespace(lines={"retreat": retreat})


def test_a_plan_into_the_released_object_gives_way_to_a_later_clear_candidate() -> None:
    plans = {1: _plan(swept=True), 0: _plan(swept=False)}
    out = first_complete_plan([1, 0], lambda k: (plans[k], None))
    assert out.position == 0 and out.plan is plans[0]
    assert out.failures[1].startswith("retreat: no retreat tried clears")


def test_when_no_candidate_clears_the_first_swept_plan_is_used_and_reported() -> None:
    plans = {2: _plan(swept=True), 0: _plan(swept=True)}
    out = first_complete_plan([2, 3, 0], lambda k: (plans.get(k), None if k in plans else "x"))
    assert out.position == 2 and out.plan is plans[2]
    assert 2 not in out.failures and out.failures == {3: "x", 0: out.failures[0]}
    assert out.plan.lines["retreat"]["released_object_link"] == "panda_hand"


def test_the_first_clear_plan_is_used_and_nothing_after_it_is_built() -> None:
    built: list[int] = []

    def build(k: int) -> tuple[Any, str | None]:
        built.append(k)
        return (None, "approach: unreachable") if k == 4 else (_plan(False), None)

    out = first_complete_plan([4, 1, 0], build)
    assert out.position == 1 and built == [4, 1] and out.failures == {4: "approach: unreachable"}
    assert first_complete_plan([], build).plan is None
