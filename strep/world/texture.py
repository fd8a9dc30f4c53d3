"""Procedural solid textures for the synthetic world (strep.world).

A texture is a colour field over the 3D points of a part, in the part's own frame
(metres), so it moves rigidly with the object and is dense everywhere on the surface,
whatever the mesh resolution. Multi-octave value noise between two colours, plus
optional dark speckles and drawn marks, gives the corner-rich appearance that SIFT or
LoFTR need to match source and deployment images. Pure numpy; deterministic from the
texture's integer seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

_TABLE_SIZE = 4096


def _lattice(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random(_TABLE_SIZE)


def _hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray) -> np.ndarray:
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791)
    return np.mod(h, _TABLE_SIZE)


def value_noise(points: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] at ``points`` (M, 3) [m], feature size ``scale`` [m]."""
    table = _lattice(seed)
    q = np.asarray(points, dtype=float) / scale
    i = np.floor(q).astype(np.int64)
    f = q - i
    w = f * f * (3.0 - 2.0 * f)  # smoothstep weights
    out = np.zeros(q.shape[0])
    for dx in (0, 1):
        wx = w[:, 0] if dx else 1.0 - w[:, 0]
        for dy in (0, 1):
            wy = w[:, 1] if dy else 1.0 - w[:, 1]
            for dz in (0, 1):
                wz = w[:, 2] if dz else 1.0 - w[:, 2]
                out += wx * wy * wz * table[_hash(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz)]
    return out


@dataclass(frozen=True)
class Mark:
    """A drawn mark: a scribble of a few strokes around ``center`` (part frame, metres)."""

    center: tuple[float, float]
    radius: float
    color: tuple[float, float, float] = (0.08, 0.08, 0.12)
    seed: int = 0

    def polyline(self) -> np.ndarray:
        """(K, 2) scribble points in the part frame (xy), a zig-zag inside the radius."""
        rng = np.random.default_rng(self.seed)
        n = 9
        t = np.linspace(-1.0, 1.0, n)
        x = t * self.radius * 0.85
        y = np.where(np.arange(n) % 2 == 0, -1.0, 1.0) * self.radius * 0.55
        y = y + rng.normal(0.0, 0.08 * self.radius, n)
        angle = rng.uniform(0, np.pi)
        c, s = np.cos(angle), np.sin(angle)
        pts = np.stack([c * x - s * y, s * x + c * y], -1)
        return pts + np.asarray(self.center)

    def coverage(self, xy: np.ndarray, *, width: float = 0.012) -> np.ndarray:
        """Mask of part-frame ``xy`` (M, 2) points that lie on the mark's strokes."""
        poly = self.polyline()
        out = np.zeros(xy.shape[0], bool)
        reach = np.abs(poly - np.asarray(self.center)).max() + width
        near = np.nonzero(np.abs(xy - np.asarray(self.center)).max(axis=1) < reach)[0]
        if len(near) == 0:
            return out
        pts = xy[near]
        d = np.full(len(near), np.inf)
        for p, q in pairwise(poly):
            ab = q - p
            t = np.clip(((pts - p) @ ab) / (ab @ ab), 0.0, 1.0)
            d = np.minimum(d, np.linalg.norm(pts - (p + t[:, None] * ab), axis=1))
        out[near] = d < width / 2
        return out


@dataclass(frozen=True)
class Texture:
    """Two-colour multi-octave noise; ``scales`` are feature sizes in metres."""

    color_a: tuple[float, float, float]
    color_b: tuple[float, float, float]
    seed: int = 0
    scales: tuple[float, ...] = (0.03, 0.008, 0.003)
    contrast: float = 1.0
    speckle: float = 0.0
    spots: float = 0.2
    marks: tuple[Mark, ...] = field(default_factory=tuple)

    @property
    def mean_color(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.color_a) + np.asarray(self.color_b))

    def albedo(self, points: np.ndarray) -> np.ndarray:
        """RGB albedo in [0, 1], (M, 3), at part-frame ``points`` (M, 3)."""
        points = np.asarray(points, dtype=float)
        if points.shape[0] == 0:
            return np.zeros((0, 3))
        weights = np.array([0.5, 0.32, 0.18][: len(self.scales)])
        n = np.zeros(points.shape[0])
        for k, (s, w) in enumerate(zip(self.scales, weights, strict=False)):
            n += w * value_noise(points, s, self.seed * 31 + k)
        n /= weights.sum()
        t = np.clip(0.5 + self.contrast * 2.2 * (n - 0.5), 0.0, 1.0)
        rgb = (1.0 - t)[:, None] * np.asarray(self.color_a) + t[:, None] * np.asarray(self.color_b)
        if self.speckle > 0:
            sp = value_noise(points, 0.0025, self.seed * 31 + 17) > 1.0 - self.speckle
            rgb[sp] *= 0.35
        if self.spots > 0:  # blob-like marks of ~1 cm: what keypoint detectors lock onto
            a = value_noise(points, 0.009, self.seed * 31 + 23)
            b = value_noise(points, 0.009, self.seed * 31 + 29)
            rgb[a > 1.0 - self.spots] *= 0.3
            bright = (b > 1.0 - self.spots) & (a <= 1.0 - self.spots)
            rgb[bright] = 1.0 - 0.4 * (1.0 - rgb[bright])
        return self.apply_marks(points, rgb)

    def apply_marks(self, points: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        """Paint the drawn marks over albedo ``rgb`` (M, 3) at part-frame ``points`` (M, 3)."""
        for mark in self.marks:
            on = mark.coverage(points[:, :2])
            rgb[on] = np.asarray(mark.color)
        return rgb
