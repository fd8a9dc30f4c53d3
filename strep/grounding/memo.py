"""In-process memo of deterministic grounding steps, keyed by content (not identity).

A first ``strep compile`` grounds the deployment scene twice: the adapt stage segments
the manipulated object, lifts its cloud and fits the table plane, then the ground
stage loads the scene again (new arrays) and repeats the same steps on the same bytes;
a compile server adapting one skill to many scenes detects the same source features
every time. Each such step is a pure function of its inputs (pixels, depth, camera,
cue, fixed seeds), so its result is kept here under a digest of those inputs and
handed out again as a copy: the values are the ones a fresh computation gives, bit for
bit. At most ``MAX_ENTRIES`` results per kind stay (least recently used goes first).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from typing import Any

import numpy as np

from strep.scene import Scene

#: Results kept per memo (a deployment's few masks and clouds, a few scenes' planes).
MAX_ENTRIES = 16


def digest(*parts: Any) -> str:
    """A hex digest of ``parts``: arrays by dtype, shape and bytes, the rest by ``repr``."""
    h = hashlib.blake2b(digest_size=20)
    for part in parts:
        if isinstance(part, np.ndarray):
            arr = np.ascontiguousarray(part)
            h.update(f"{arr.dtype.str}{arr.shape}".encode())
            h.update(arr.view(np.uint8).reshape(-1).data if arr.size else b"")
        else:
            h.update(repr(part).encode())
        h.update(b"\0")
    return h.hexdigest()


def scene_digest(scene: Scene) -> str:
    """Digest of what grounding reads of a scene: rgb, depth and camera (its path and
    instruction do not change a mask or a cloud). Kept per loaded scene object."""
    cached = _SCENE_DIGESTS.get(id(scene))
    if cached is not None and cached[0] is scene.rgb and cached[1] is scene.depth:
        return cached[2]
    key = digest(scene.rgb, scene.depth, scene.camera.model_dump_json())
    if len(_SCENE_DIGESTS) > MAX_ENTRIES:
        _SCENE_DIGESTS.clear()
    _SCENE_DIGESTS[id(scene)] = (scene.rgb, scene.depth, key)
    return key


_SCENE_DIGESTS: dict[int, tuple[np.ndarray, np.ndarray, str]] = {}


class Memo:
    """A small least-recently-used map key -> value; arrays go in and out as copies."""

    def __init__(self, max_entries: int = MAX_ENTRIES) -> None:
        self._items: OrderedDict[str, Any] = OrderedDict()
        self.max_entries = max_entries

    def get(self, key: str) -> Any:
        """A copy of the value stored under ``key``, or None."""
        if key not in self._items:
            return None
        self._items.move_to_end(key)
        return _copied(self._items[key])

    def put(self, key: str, value: Any) -> Any:
        """Store a copy of ``value`` under ``key``; returns ``value``."""
        self._items[key] = _copied(value)
        self._items.move_to_end(key)
        while len(self._items) > self.max_entries:
            self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        self._items.clear()


def _copied(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, tuple):
        return tuple(_copied(v) for v in value)
    return value
