"""The instruction reader behind the oracle's deploy reply, on paraphrases: the object to
move, the mark next to a landmark, and the upright requirement dropped or kept."""

from __future__ import annotations

import pytest

from strep.world.instruction import read_instruction
from strep.world.oracle import resolve_instruction
from strep.world.tasks import ALL_TASK_DEFS

FRUIT = ["table", "plate", "apple", "lemon"]
WIPE = ["table", "wooden plate", "sponge"]
BOTTLE = ["table", "plate", "bottle"]


@pytest.mark.parametrize(
    ("text", "obj"),
    [
        ("Place the lemon on the plate.", "lemon"),
        ("Put the lemon onto the dish.", "lemon"),
        ("Leave the apple where it is and put the lemon on the plate.", "lemon"),
        ("Move the citrus to the plate, not the apple.", "lemon"),
        ("Place the apple on the plate.", "apple"),
        ("Could you set the apple on the saucer?", "apple"),
        ("Instead of the apple, place the lemon on the plate.", "lemon"),
    ],
)
def test_the_object_to_move(text: str, obj: str) -> None:
    reading = read_instruction(text, FRUIT, movable=["apple", "lemon"])
    assert reading.object == obj
    assert reading.target == "plate"


@pytest.mark.parametrize(
    ("text", "near"),
    [
        ("Wipe the mark next to the wooden plate with the sponge.", "wooden plate"),
        ("Use the sponge to clean the stain beside the cutting board.", "wooden plate"),
        ("With the sponge, scrub the spot near the board.", "wooden plate"),
        ("Wipe the mark off the table with the sponge.", None),
    ],
)
def test_the_mark_by_its_landmark(text: str, near: str | None) -> None:
    reading = read_instruction(text, WIPE, movable=["sponge"])
    assert reading.object == "sponge"
    assert reading.near == near


@pytest.mark.parametrize(
    ("text", "upright"),
    [
        ("Place the bottle on the plate; it does not need to stay upright.", False),
        ("Put the bottle on the plate, any orientation is fine.", False),
        ("Set the bottle on the dish without keeping it upright.", False),
        ("Place the bottle on the plate, it doesn't have to stand.", False),
        ("Lay the bottle on the plate on its side.", False),
        ("Place the bottle upright on the plate.", True),
        ("Stand the bottle on the plate.", True),
        ("Put the bottle on the plate.", None),
    ],
)
def test_the_upright_requirement(text: str, upright: bool | None) -> None:
    assert read_instruction(text, BOTTLE, movable=["bottle"]).upright is upright


def test_it_says_when_it_cannot_tell() -> None:
    reading = read_instruction("Tidy up, please.", FRUIT, movable=["apple", "lemon"])
    assert reading.object is None and reading.notes


def test_the_deploy_reply_follows_the_text_not_the_case() -> None:
    """A lemon case whose instruction asks for the apple: the reply moves the apple."""
    spec = ALL_TASK_DEFS["apple_placement"]
    lay = spec.layout(0, reuse="lemon", deploy=True)
    chosen, key, why = resolve_instruction(spec, lay)
    assert chosen.manipulated == "lemon" and "lemon" in why and key is None
    lay.instruction = "Place the apple on the plate and leave the lemon."
    chosen, _, why = resolve_instruction(spec, lay)
    assert chosen.manipulated == "apple" and chosen.distractors == ["lemon"]


def test_the_deploy_reply_picks_the_mark_and_the_constraint() -> None:
    wipe = ALL_TASK_DEFS["table_wiping"]
    lay = wipe.layout(0, reuse="second_mark", deploy=True)
    chosen, _, _ = resolve_instruction(wipe, lay)
    marks = lay.success["marks"]
    assert list(chosen.cues.point[:2]) == pytest.approx(marks[1]["center"][:2])
    lay.instruction = "Wipe the mark off the table with the sponge."
    chosen, _, _ = resolve_instruction(wipe, lay)
    assert list(chosen.cues.point[:2]) == pytest.approx(marks[0]["center"][:2])
    bottle = ALL_TASK_DEFS["bottle_placement"]
    relaxed = bottle.layout(0, reuse="relaxed", deploy=True)
    assert resolve_instruction(bottle, relaxed)[1] == "relaxed"
    assert resolve_instruction(bottle, bottle.layout(0))[1] is None
