"""From a video to ``flow.npz``: a classical point tracker and importers for learned ones.

- :mod:`strep.track.base`: the ``Tracker`` seam (protocol, registry; ``lk`` default).
- :mod:`strep.track.lk`: OpenCV pyramidal Lucas-Kanade with forward-backward and motion
  checks and re-acquisition of lost tracks.
- :mod:`strep.track.io`: reading videos (frame folders, video files) and depth sequences.
- :mod:`strep.track.lift`: 2D tracks + per-frame depth -> 3D tracks (SPEC section 4).
- :mod:`strep.track.importers`: CoTracker / CoTracker3, SpatialTrackerV2, TAPIP3D outputs.
- :mod:`strep.track.pipeline`: ``strep track`` on a source scene.
"""

from strep.track import lk as _lk  # registers "lk"
from strep.track.base import (
    DEFAULT_TRACKER,
    Tracker,
    Tracks2D,
    available_trackers,
    get_tracker,
    register_tracker,
)

__all__ = [
    "DEFAULT_TRACKER",
    "Tracker",
    "Tracks2D",
    "available_trackers",
    "get_tracker",
    "register_tracker",
]
del _lk
