"""Reading a deployment instruction: which object, which target, which constraint.

The oracle VLM of the synthetic world answers the deploy prompt from the instruction's
text, as a VLM would, not from the generator's knowledge of the case: a small vocabulary
matcher (object and landmark names with their synonyms, the "with the X" tool phrase,
"leave / not / instead of the X" exclusions, "next to / beside / near the X" landmarks,
and the negations of an upright requirement). It is tested on paraphrases it was not
written for (``tests/world/test_instruction.py``); it knows when it cannot tell (a field
is ``None``) and says so in :attr:`InstructionReading.notes`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

#: Words a person may use for each body label of the world (lower case; longest first
#: wins, so "wooden plate" is the board, not the plate).
SYNONYMS: dict[str, tuple[str, ...]] = {
    "apple": ("apple",),
    "lemon": ("lemon", "citrus", "yellow fruit"),
    "bottle": ("bottle", "flask"),
    "bar": ("bar", "block", "stick"),
    "sponge": ("sponge", "scrubber", "cleaning pad"),
    "plate": ("plate", "dish", "saucer"),
    "wooden plate": ("wooden plate", "wooden board", "cutting board", "board", "wood plate"),
    "mark on the table": ("mark", "stain", "spot", "smudge", "dirt"),
    "drawer": ("drawer",),
    "door": ("door", "microwave door"),
}
#: Phrases that drop an upright requirement (checked before the requirement itself).
NOT_UPRIGHT = (
    r"(does not|doesn't|do not|don't|need not|needn't|no need to|not need to|"
    r"not have to|doesn't have to|does not have to)\s+(\w+\s+){0,3}"
    r"(upright|stand|standing|vertical)",
    r"\bwithout\s+(\w+\s+){0,2}(upright|standing)",
    r"\b(any|whatever)\s+(orientation|way up|pose)",
    r"\bupright\s+(is\s+)?(not required|optional|not needed|not necessary)",
    r"\b(lying|on its side|laid down|lay it down)\b",
)
UPRIGHT = (r"\bupright\b", r"\bstand(ing)?\b(?!\s*by)", r"\bvertical(ly)?\b", r"\bstraight up\b")
EXCLUDE = r"\b(leave|leaving|not|instead of|rather than|except|ignore|ignoring|but not)\s+(the\s+)?"
NEAR = r"\b(next to|beside|near|by|close to|alongside|nearest to|nearest)\s+(the\s+)?"
ON = r"\b(on|onto|on top of|into|in|to|over)\s+(the\s+)?"
WITH = r"\b(with|using)\s+(the\s+)?"


@dataclass
class InstructionReading:
    """What the instruction says. ``object``/``target``/``near``: body labels (None: not
    said); ``upright``: True required, False explicitly not required, None not said."""

    object: str | None = None
    target: str | None = None
    near: str | None = None
    upright: bool | None = None
    notes: list[str] = field(default_factory=list)


def _mentions(text: str, labels: Sequence[str]) -> list[tuple[int, int, str]]:
    """(start, end, label) of every synonym occurrence, longest match first, no overlap."""
    found: list[tuple[int, int, str]] = []
    pairs = [(syn, lab) for lab in labels for syn in SYNONYMS.get(lab, (lab,))]
    for syn, lab in sorted(pairs, key=lambda p: -len(p[0])):
        for m in re.finditer(rf"\b{re.escape(syn)}s?\b", text):
            if all(m.end() <= a or m.start() >= b for a, b, _ in found):
                found.append((m.start(), m.end(), lab))
    return sorted(found)


def _preceded_by(text: str, start: int, pattern: str) -> bool:
    window = text[max(0, start - 24) : start]
    return re.search(pattern + r"$", window) is not None


def read_instruction(
    text: str, labels: Sequence[str], *, movable: Sequence[str] | None = None
) -> InstructionReading:
    """Read ``text`` against the scene's body ``labels``; ``movable``: the labels that can
    be the object to move (default all). Pure function of the text."""
    t = " ".join(text.lower().replace(";", ",").split())
    out = InstructionReading()
    mentions = _mentions(t, labels)
    movable_set = set(movable if movable is not None else labels)
    excluded = {lab for s, _, lab in mentions if _preceded_by(t, s, EXCLUDE)}
    near = [lab for s, _, lab in mentions if _preceded_by(t, s, NEAR)]
    tools = [lab for s, _, lab in mentions if _preceded_by(t, s, WITH) and lab in movable_set]
    onto = [
        lab
        for s, _, lab in mentions
        if _preceded_by(t, s, ON) and lab not in near and lab not in movable_set
    ]
    if near:
        out.near = near[0]
    if tools:
        out.object = tools[0]
    else:
        cands = [
            lab
            for _, _, lab in mentions
            if lab in movable_set and lab not in excluded and lab not in near
        ]
        if cands:
            out.object = cands[0]
        else:
            out.notes.append("the instruction names no object to move that is in view")
    if excluded:
        out.notes.append("left alone: " + ", ".join(sorted(excluded)))
    if onto:
        out.target = onto[0]
    if any(re.search(p, t) for p in NOT_UPRIGHT):
        out.upright = False
    elif any(re.search(p, t) for p in UPRIGHT):
        out.upright = True
    return out
