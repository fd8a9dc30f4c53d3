"""2D point-tracker seam: a ``Tracker`` protocol, a registry, the classical default.

Shaped like the matcher and segmenter seams (:mod:`strep.grounding.match`): every backend
is a callable object with one signature, registered by name; ``lk`` (OpenCV pyramidal
Lucas-Kanade with forward-backward checks and re-acquisition, :mod:`strep.track.lk`) is
the default and needs no weights. A learned tracker's output is brought in through the
importers (:mod:`strep.track.importers`) instead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from strep.backends import Backends
from strep.errors import StrepInputError

#: Called with (frames done, frames in all) while a tracker runs.
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Tracks2D:
    """What a 2D tracker reports over a video of T frames.

    ``uv`` (T, P, 2) float32 pixels [u, v] in the video's pixel grid (at invisible
    entries: the tracker's prediction); ``visible`` (T, P) bool; ``on_object`` (P,) bool:
    the track was seeded in the frame-0 object segment (the tracker's own bookkeeping,
    not part of ``flow.npz``); ``info``: counts for the user (seeds, re-acquisitions).
    """

    uv: np.ndarray
    visible: np.ndarray
    on_object: np.ndarray
    info: dict[str, float]


@runtime_checkable
class Tracker(Protocol):
    """Tracks points over a video, seeded at frame 0 in an object mask and around it."""

    def __call__(
        self,
        frames: np.ndarray,
        object_mask: np.ndarray,
        *,
        progress: Progress | None = None,
    ) -> Tracks2D:
        """``frames`` (T, H, W, 3) uint8 RGB, frame 0 first; ``object_mask`` (H, W) bool."""
        ...


def _unknown_tracker(name: str, available: list[str]) -> StrepInputError:
    return StrepInputError(
        f"unknown tracker {name!r}; available: {', '.join(available)} "
        "(a learned tracker's output is imported with --from)"
    )


#: The tracker backends by name.
TRACKERS: Backends[Tracker] = Backends(_unknown_tracker)

#: Backend used when none is named.
DEFAULT_TRACKER = "lk"


def register_tracker(name: str, factory: Callable[[], Tracker]) -> None:
    """Register a tracker backend under ``name`` (a later registration replaces it)."""
    TRACKERS.register(name, factory)


def available_trackers() -> list[str]:
    return TRACKERS.names()


def get_tracker(name: str) -> Tracker:
    """A new instance of the backend ``name``; StrepInputError if unknown."""
    return TRACKERS.get(name)
