"""SAM2 segmenter backend (paper Sec. III.C), registered only where ``sam2`` imports.

Prompts SAM2 with the VLM box and, when given, the object point as a positive
click; returns the single best mask. Weights come from the Hugging Face hub id in
``STREP_SAM2_MODEL`` (default ``facebook/sam2-hiera-large``), loaded on first use.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from sam2.sam2_image_predictor import SAM2ImagePredictor  # ImportError -> not registered

from strep.grounding.lift import check_box, check_pixel
from strep.grounding.segment import register_segmenter
from strep.scene import Scene


class Sam2Segmenter:
    """SAM2 image predictor prompted by box (+ point)."""

    def __init__(self, model_id: str | None = None) -> None:
        self.model_id = model_id or os.environ.get("STREP_SAM2_MODEL", "facebook/sam2-hiera-large")
        self._predictor: SAM2ImagePredictor | None = None

    def __call__(
        self, scene: Scene, box: Sequence[int], *, point: Sequence[int] | None = None, cue: str
    ) -> np.ndarray:
        u0, v0, u1, v1 = check_box(scene, box, cue=cue)
        if self._predictor is None:
            self._predictor = SAM2ImagePredictor.from_pretrained(self.model_id)
        self._predictor.set_image(scene.rgb)
        kwargs: dict[str, np.ndarray] = {"box": np.array([u0, v0, u1, v1], dtype=np.float32)}
        if point is not None:
            kwargs["point_coords"] = check_pixel(scene, point, cue=f"{cue} point")[None].astype(
                np.float32
            )
            kwargs["point_labels"] = np.array([1], dtype=np.int32)
        masks, _scores, _ = self._predictor.predict(multimask_output=False, **kwargs)
        return np.asarray(masks[0], dtype=bool)


register_segmenter("sam2", Sam2Segmenter)
