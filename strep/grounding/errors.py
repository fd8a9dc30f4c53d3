"""The grounding stage's input error: a VLM cue that cannot be lifted to 3D.

Every message starts with the cue it is about (``target.surface[2] ('plate')``,
``manipulated.box ('bottle')``), so the CLI's exit-2 message tells the user which
pixel or box of which reply to fix.
"""

from __future__ import annotations

from strep.errors import StrepInputError


class GroundingError(StrepInputError):
    """A grounding cue is off the image, degenerate, or has no usable depth."""

    def __init__(self, cue: str, message: str) -> None:
        super().__init__(f"{cue}: {message}")
        self.cue = cue
