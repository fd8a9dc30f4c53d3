"""In-process memo of deterministic grounding steps, keyed by content (not identity).

A first ``strep compile`` grounds the deployment scene twice: the adapt stage segments
the manipulated object, lifts its cloud and fits the table plane, then the ground stage
loads the scene again (new arrays) and repeats the same steps on the same bytes; a
process adapting one skill to many scenes (a ``strep batch`` pool worker) detects the
same source features every time. Each such step is a pure function of its inputs
(pixels, depth, camera, cue, fixed seeds), so its result is kept here under a digest of
those inputs and handed out again as a copy: the values are the ones a fresh computation
gives, bit for bit. At most ``MAX_ENTRIES`` results per kind stay (least recently used
goes first), and each adapt drops what was not computed from its skill's source scene
(:func:`keep_only`).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Callable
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
    key = digest(image_digest(scene.rgb), scene.depth, scene.camera.model_dump_json())
    if len(_SCENE_DIGESTS) > MAX_ENTRIES:
        _SCENE_DIGESTS.clear()
    _SCENE_DIGESTS[id(scene)] = (scene.rgb, scene.depth, key)
    return key


def image_digest(rgb: np.ndarray) -> str:
    """Digest of an image's pixels, kept per array object (callers must not write into
    an image once grounded)."""
    cached = _IMAGE_DIGESTS.get(id(rgb))
    if cached is not None and cached[0] is rgb:
        return cached[1]
    key = digest(rgb)
    if len(_IMAGE_DIGESTS) > MAX_ENTRIES:
        _IMAGE_DIGESTS.clear()
    _IMAGE_DIGESTS[id(rgb)] = (rgb, key)
    return key


_SCENE_DIGESTS: dict[int, tuple[np.ndarray, np.ndarray, str]] = {}
_IMAGE_DIGESTS: dict[int, tuple[np.ndarray, str]] = {}


#: How a memo's values go to arrays and back for :mod:`strep.grounding.source_cache`:
#: (encode: value -> list of arrays, decode: list of arrays -> value), bit for bit.
Codec = tuple[Callable[[Any], list[np.ndarray]], Callable[[list[np.ndarray]], Any]]


class Memo:
    """A small least-recently-used map key -> value, each entry tagged with the digest of
    the scene (or image) it was computed from; with ``copy`` arrays go in and out as
    copies (without, the caller promises not to write into what it gets). A memo with a
    ``name`` and a ``codec`` can be persisted (:mod:`strep.grounding.source_cache`): its
    keys must then be digests of content only (no process-specific ids)."""

    def __init__(
        self,
        max_entries: int = MAX_ENTRIES,
        *,
        copy: bool = True,
        name: str | None = None,
        codec: Codec | None = None,
    ) -> None:
        self._items: OrderedDict[str, tuple[str, Any]] = OrderedDict()
        self.max_entries = max_entries
        self.copy = copy
        self.name = name
        self.codec = codec
        _ALL.append(self)

    def get(self, key: str) -> Any:
        """The value stored under ``key`` (a copy), or None."""
        if key not in self._items:
            return None
        self._items.move_to_end(key)
        return self._out(self._items[key][1])

    def put(self, key: str, value: Any, *, tag: str) -> Any:
        """Store ``value`` (a copy) under ``key``, computed from the scene ``tag``
        (:func:`scene_digest` or :func:`image_digest`); returns ``value``."""
        self._items[key] = (tag, self._out(value))
        self._items.move_to_end(key)
        while len(self._items) > self.max_entries:
            self._items.popitem(last=False)
        return value

    def keep_tags(self, tags: set[str]) -> None:
        """Drop every entry not computed from one of ``tags``."""
        for key in [k for k, (tag, _) in self._items.items() if tag not in tags]:
            del self._items[key]

    def clear(self) -> None:
        self._items.clear()

    def tagged(self, tags: set[str]) -> dict[str, tuple[str, Any]]:
        """``{key: (tag, value)}`` of the entries computed from one of ``tags`` (not
        copied)."""
        return {k: (tag, v) for k, (tag, v) in self._items.items() if tag in tags}

    def _out(self, value: Any) -> Any:
        return _copied(value) if self.copy else value


_ALL: list[Memo] = []


def persistable() -> dict[str, Memo]:
    """The memos that can be persisted, by name (those created with a name and a codec)."""
    return {m.name: m for m in _ALL if m.name is not None and m.codec is not None}


def array_codec() -> Codec:
    """The codec of a memo whose values are single arrays."""
    return (lambda v: [v], lambda arrays: arrays[0])


def scene_tags(scene: Scene) -> set[str]:
    """The tags of what is computed from ``scene``: its content's and its image's."""
    return {scene_digest(scene), image_digest(scene.rgb)}


def keep_only(scene: Scene) -> None:
    """Drop everything the memos hold except what was computed from ``scene``.

    The adapt stage calls it with the skill's source scene as it starts: what a compile
    computes on its deployment scene is reused within that compile (adapt, then its
    ground stage), the source's across the compiles of one process (a batch worker
    adapting one skill to many scenes); a repeated compile of the same deployment content in the
    same process computes it again, as a first compile does."""
    tags = scene_tags(scene)
    for m in _ALL:
        m.keep_tags(tags)


def _copied(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, tuple):
        return tuple(_copied(v) for v in value)
    return value
