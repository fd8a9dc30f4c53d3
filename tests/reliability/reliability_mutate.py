"""Code that makes bad inputs from good ones (no committed binaries): PNG headers, npz
archives with broken CRCs, YAML edits, re-recorded hashes.
"""

from __future__ import annotations

import hashlib
import struct
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np


def png_claiming(width: int, height: int) -> bytes:
    """A tiny PNG whose IHDR claims ``width`` x ``height`` (its data is one pixel's worth)."""
    raw = zlib.compress(b"\x00\x00\x00\x00")

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", raw) + chunk(b"IEND", b"")


def corrupt_npz_member(path: Path, member: str = "poses.npy") -> None:
    """Flip one data byte of ``member`` (stored uncompressed) so its CRC no longer matches."""
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
        assert info.compress_type == zipfile.ZIP_STORED, "expects np.savez (stored) archives"
    data = bytearray(path.read_bytes())
    # local header: 30 bytes + name + extra, then the member's data; flip past the .npy header
    name_len, extra_len = struct.unpack(
        "<HH", data[info.header_offset + 26 : info.header_offset + 30]
    )
    start = info.header_offset + 30 + name_len + extra_len
    data[start + info.file_size - 8] ^= 0xFF
    path.write_bytes(bytes(data))


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def rerecord_hash(skill_dir: Path, rel: str, old: str) -> None:
    """Write the current sha256 of ``rel`` into skill.yaml where ``old`` was recorded."""
    yml = skill_dir / "skill.yaml"
    text = yml.read_text(encoding="utf-8")
    assert old in text
    yml.write_text(text.replace(old, sha256(skill_dir / rel)), encoding="utf-8")


def rewrite_trajectory(skill_dir: Path, **changes: Any) -> None:
    """Rewrite trajectory.npz with some arrays changed (re-recording its hash)."""
    path = skill_dir / "trajectory.npz"
    old = sha256(path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    for key, value in changes.items():
        if value is None:
            arrays.pop(key, None)
        else:
            arrays[key] = value(arrays[key]) if callable(value) else value
    np.savez(path, **arrays)
    rerecord_hash(skill_dir, "trajectory.npz", old)


def edit_yaml(path: Path, edit: Any) -> None:
    """Load ``path`` (safe YAML), apply ``edit(data)`` and write it back."""
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe")
    data = yaml.load(path.read_text(encoding="utf-8"))
    edit(data)
    with path.open("w", encoding="utf-8") as fh:
        yaml.dump(data, fh)


def nested_json(depth: int) -> str:
    return "[" * depth + "]" * depth
