"""LoFTR matcher backend (paper Sec. III.C), registered only where kornia and torch import.

Runs kornia's pretrained LoFTR (``STREP_LOFTR_WEIGHTS``: ``outdoor`` or ``indoor``,
default ``indoor``) on the grayscale images and keeps matches with confidence > 0.5
whose endpoints lie inside both object masks.
"""

from __future__ import annotations

import os

import kornia.feature as KF  # ImportError -> not registered
import numpy as np
import torch

from strep.grounding.match import register_matcher


class LoftrMatcher:
    """kornia LoFTR dense matcher restricted to the object masks."""

    def __init__(self, weights: str | None = None, *, min_confidence: float = 0.5) -> None:
        self.weights = weights or os.environ.get("STREP_LOFTR_WEIGHTS", "indoor")
        self.min_confidence = min_confidence
        self._model: KF.LoFTR | None = None

    def __call__(
        self, rgb0: np.ndarray, mask0: np.ndarray, rgb1: np.ndarray, mask1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        if self._model is None:
            self._model = KF.LoFTR(pretrained=self.weights).eval()

        def tensor(rgb: np.ndarray) -> torch.Tensor:
            gray = rgb.astype(np.float32).mean(axis=2) / 255.0
            return torch.from_numpy(gray)[None, None]

        with torch.inference_mode():
            out = self._model({"image0": tensor(rgb0), "image1": tensor(rgb1)})
        uv0 = out["keypoints0"].cpu().numpy().astype(float)
        uv1 = out["keypoints1"].cpu().numpy().astype(float)
        conf = out["confidence"].cpu().numpy()
        keep = (conf > self.min_confidence) & _inside(mask0, uv0) & _inside(mask1, uv1)
        return uv0[keep], uv1[keep]


def _inside(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    u = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
    v = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
    return mask[v, u]


register_matcher("loftr", LoftrMatcher)
