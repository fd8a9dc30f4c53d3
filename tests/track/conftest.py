"""Small synthetic videos for the tracker tests, made here (not by strep.world).

A textured square ("object") translates and rotates in the image plane over a static
textured background; a static striped bar (the "occluder") covers part of the object for a
few frames. Textures are smooth random noise at a few scales, so
Lucas-Kanade has something to lock on to, and the true position of every background and
object pixel at every frame is known in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    import cv2

    img = np.zeros((h, w), np.float32)
    for scale, amp in ((4, 0.5), (9, 0.3), (23, 0.2)):
        small = rng.random((h // scale + 2, w // scale + 2)).astype(np.float32)
        img += (
            amp
            * cv2.resize(small, (w + 2 * scale, h + 2 * scale))[
                scale : scale + h, scale : scale + w
            ]
        )
    img = (img - img.min()) / (img.max() - img.min())
    return img


@dataclass(frozen=True)
class SynthVideo:
    """frames (T, H, W, 3) uint8; mask0 (H, W) bool; motion(t) -> 2x3 affine of the object
    (frame-0 pixel -> frame-t pixel); occluded(t, uv) -> bool (K,)."""

    frames: np.ndarray
    mask0: np.ndarray
    A: np.ndarray  # (T, 2, 3)
    occ: np.ndarray  # (T, H, W) bool: occluder pixels

    def object_truth(self, uv0: np.ndarray) -> np.ndarray:
        """(T, K, 2) true positions of frame-0 object pixels."""
        p = np.c_[uv0, np.ones(len(uv0))]
        return np.einsum("tij,kj->tki", self.A, p)


def make_video(
    *, T: int = 40, h: int = 240, w: int = 320, seed: int = 0, occlude: tuple[int, int] = (12, 20)
) -> SynthVideo:
    import cv2

    rng = np.random.default_rng(seed)
    bg = _texture(rng, h, w) * 0.6 + 0.2
    obj_tex = _texture(rng, h, w) * 0.8 + 0.1
    c0 = np.array([120.0, 120.0])
    half = 35
    mask0 = np.zeros((h, w), bool)
    mask0[int(c0[1] - half) : int(c0[1] + half), int(c0[0] - half) : int(c0[0] + half)] = True
    frames = np.zeros((T, h, w, 3), np.uint8)
    A = np.zeros((T, 2, 3))
    occ = np.zeros((T, h, w), bool)
    for t in range(T):
        s = t / (T - 1)
        ang = np.deg2rad(20.0 * s)
        shift = np.array([80.0 * s, 25.0 * np.sin(np.pi * s)])
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        M = np.c_[R, c0 + shift - R @ c0]  # frame-0 pixel -> frame-t pixel
        A[t] = M
        warped = cv2.warpAffine(obj_tex, M, (w, h), flags=cv2.INTER_LINEAR)
        m = cv2.warpAffine(mask0.astype(np.float32), M, (w, h), flags=cv2.INTER_LINEAR) > 0.5
        img = np.where(m, warped, bg)
        if occlude[0] <= t < occlude[1]:
            u_bar = int(c0[0] + 80.0 * occlude[0] / (T - 1))  # a static bar over the object
            occ[t, :, u_bar - 12 : u_bar + 12] = True
            img = np.where(occ[t], 0.05 + 0.9 * ((np.arange(w)[None, :] // 3) % 2), img)
        frames[t] = np.repeat((np.clip(img, 0, 1) * 255).round().astype(np.uint8)[..., None], 3, -1)
    return SynthVideo(frames=frames, mask0=mask0, A=A, occ=occ)


@pytest.fixture(scope="session")
def synth_video() -> SynthVideo:
    return make_video()
