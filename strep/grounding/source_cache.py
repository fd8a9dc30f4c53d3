"""The skill's source-scene grounding, computed once and kept next to the skill.

Every ``strep adapt`` (and first ``strep compile``) of a skill grounds the same source
scene again: the manipulated object's segment, its outlier-filtered cloud, the table
plane and the SIFT features of the masked source image (for ``full_6D_pose`` the
target's too), 0.15-0.3 s CPU of an adapt. They are pure functions of the source
scene's content, the source cues and the code, kept in the content-keyed memos of
:mod:`strep.grounding.memo`. This module persists those memos' source-scene entries in
one file in the skill directory, :data:`FILE` (never in ``skill.yaml``), and puts them
back into the memos before the next adapt grounds anything:

* an entry's key is the memo's own key (a digest of its inputs: pixels, depth, camera,
  cue, mask, detector settings), so a lookup only ever finds the value a fresh
  computation of the same inputs gives, bit for bit;
* the file records a fingerprint of the code and libraries that compute the values
  (:func:`strep.cache.code_fingerprint` over ``strep/grounding``, ``strep/scene``,
  ``strep/geometry`` and numpy / scipy / OpenCV) and the source scene's digest; a file
  with another fingerprint or scene, an unreadable file or a missing one is ignored
  (everything is computed as without it, and the file is written again);
* ``STREP_CACHE=0`` turns it off (nothing read or written), as the disk cache;
* writing goes to a temporary file renamed into place; a skill directory that cannot
  be written is skipped silently.

Deleting the file is always safe.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from strep.grounding import frames, match, memo, segment, table
from strep.scene import Scene
from strep.skill.models import ManipulatedCue

#: The modules whose memos are persisted (imported here so that their memos exist).
MODULES = (frames, match, segment, table)

#: The file in the skill directory (next to ``skill.yaml``).
FILE = "source_grounding.npz"
#: What the values depend on besides their keys' inputs (:func:`strep.cache.code_fingerprint`).
CODE = ("grounding", "scene", "geometry")
LIBRARIES = ("numpy", "scipy", "cv2")

#: (memo name, key) -> (what it was computed from: "scene" (the scene's content) or
#: "image" (its pixels, :func:`strep.grounding.memo.image_digest`), the value's arrays).
Entries = dict[tuple[str, str], tuple[str, list[np.ndarray]]]


def enabled() -> bool:
    """Whether the file is read and written (``STREP_CACHE`` not 0 / false / no / off)."""
    return os.environ.get("STREP_CACHE", "1").strip() not in ("0", "false", "no", "off")


def _fingerprint() -> str:
    from strep.cache import code_fingerprint

    return code_fingerprint(CODE, LIBRARIES)


def restore(skill_dir: str | Path, scene: Scene) -> Entries:
    """Put the entries of ``skill_dir``'s :data:`FILE` into the memos when the file is of
    this code and of ``scene`` (the skill's source scene); returns what was put back
    ({} when nothing was: no file, another fingerprint or scene, unreadable)."""
    if not enabled():
        return {}
    entries = _read(Path(skill_dir) / FILE, scene)
    memos = memo.persistable()
    tags = _tags(scene)
    for (name, key), (kind, arrays) in entries.items():
        m = memos.get(name)
        if m is not None and m.codec is not None and kind in tags:
            m.put(key, m.codec[1](arrays), tag=tags[kind])
    return entries


def _tags(scene: Scene) -> dict[str, str]:
    """The memo tags of ``scene`` by kind: "scene" (its content), "image" (its pixels)."""
    return {"scene": memo.scene_digest(scene), "image": memo.image_digest(scene.rgb)}


def _read(path: Path, scene: Scene) -> Entries:
    """The file's entries, or {} when it is missing, unreadable or not of this code and
    scene."""
    if not path.is_file():
        return {}
    try:
        with np.load(path, allow_pickle=False) as z:
            header = str(z["__fingerprint__"]), str(z["__scene__"])
            if header != (_fingerprint(), memo.scene_digest(scene)):
                return {}
            return _unflatten({name: z[name] for name in z.files if "/" in name})
    except (OSError, ValueError, KeyError, EOFError):
        return {}


def _unflatten(flat: dict[str, np.ndarray]) -> Entries:
    """``"memo/key/kind/i"`` arrays -> {(memo, key): (kind, [array 0, array 1, ...])}."""
    grouped: dict[tuple[str, str, str], dict[int, np.ndarray]] = {}
    for name, arr in flat.items():
        memo_name, key, kind, index = name.split("/")
        grouped.setdefault((memo_name, key, kind), {})[int(index)] = arr
    return {(m, k): (kind, [p[i] for i in sorted(p)]) for (m, k, kind), p in grouped.items()}


def store(skill_dir: str | Path, scene: Scene, restored: Entries) -> bool:
    """Write the memos' entries computed from ``scene`` (the skill's source scene) to
    ``skill_dir``'s :data:`FILE` when there is one that ``restored`` (what
    :func:`restore` put back) lacks; returns whether the file was written."""
    if not enabled():
        return False
    current = _source_entries(scene)
    if not set(current) - set(restored):
        return False
    merged = {**restored, **current}
    flat: dict[str, Any] = {
        f"{name}/{key}/{kind}/{i}": arr
        for (name, key), (kind, arrays) in sorted(merged.items())
        for i, arr in enumerate(arrays)
    }
    flat["__fingerprint__"] = np.array(_fingerprint())
    flat["__scene__"] = np.array(memo.scene_digest(scene))
    return _write(Path(skill_dir) / FILE, flat)


def _source_entries(scene: Scene) -> Entries:
    """The persistable memos' entries computed from ``scene``, encoded."""
    kinds = {tag: kind for kind, tag in _tags(scene).items()}
    out: Entries = {}
    for name, m in memo.persistable().items():
        assert m.codec is not None
        for key, (tag, value) in m.tagged(set(kinds)).items():
            out[(name, key)] = (kinds[tag], [np.asarray(a) for a in m.codec[0](value)])
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write(path: Path, flat: dict[str, Any]) -> bool:
    """``np.savez`` of ``flat`` into a temporary file renamed to ``path``; False when the
    directory cannot be written."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
    except OSError:
        return False
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **flat)
        os.chmod(tmp, 0o666 & ~_umask())  # as an ordinary file (mkstemp makes it 0600)
        os.replace(tmp, path)
        return True
    except OSError:
        return False
    finally:
        if os.path.exists(tmp):
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def prepare(skill_dir: str | Path, scene: Scene, manipulated: ManipulatedCue) -> bool:
    """Ground what every adapt asks of a skill's source scene and store it (for the end
    of ``strep acquire``, which has segmented the object already): the manipulated
    object's segment, cloud and table plane (:func:`strep.grounding.frames.object_frame`,
    default segmenter) and the default matcher's features of the masked source image.
    Returns whether the file was written. Raises GroundingError as ``object_frame``."""
    if not enabled():
        return False
    obj = frames.object_frame(scene, manipulated)
    matcher = match.get_matcher(match.DEFAULT_MATCHER)
    if isinstance(matcher, match.SiftMatcher):
        matcher.features(scene.rgb, obj.mask)
    return store(skill_dir, scene, {})
