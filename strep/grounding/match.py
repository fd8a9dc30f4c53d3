"""2D correspondence seam between two images: ``Matcher`` protocol, registry, SIFT default.

The paper matches source and deployment images with LoFTR (Sec. III.C). Here the
matcher is a seam like the segmenter's: ``sift`` (OpenCV SIFT with a low contrast
threshold, 0.005, for weakly textured objects; Lowe ratio test 0.85,
mutual check, then RANSAC on the fundamental matrix — a rigid object seen in two
images obeys epipolar geometry relative to the object — or a homography when there
are too few matches for F) is the default; ``loftr`` registers only where kornia
imports. Matches are restricted to the two object masks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np

from strep.backends import Backends
from strep.grounding.errors import GroundingError
from strep.grounding.memo import Memo, digest, image_digest


@runtime_checkable
class Matcher(Protocol):
    """Correspondences between two RGB images inside their (H, W) bool masks."""

    def __call__(
        self, rgb0: np.ndarray, mask0: np.ndarray, rgb1: np.ndarray, mask1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Matched pixels ``(uv0 (M, 2), uv1 (M, 2))`` float, [u, v] in each image."""
        ...


def _unknown_matcher(name: str, available: list[str]) -> GroundingError:
    hint = " (install 'kornia' and 'torch' to enable it)" if name == "loftr" else ""
    return GroundingError("matcher", f"unknown backend {name!r}{hint}; available: {available}")


#: The matcher backends; the learned one (:mod:`strep.grounding.match_loftr`) registers
#: where its libraries import, on the first look-up.
MATCHERS: Backends[Matcher] = Backends(_unknown_matcher, ("strep.grounding.match_loftr",))

#: Backend used when none is named.
DEFAULT_MATCHER = "sift"


def register_matcher(name: str, factory: Callable[[], Matcher]) -> None:
    """Register a matcher backend under ``name``."""
    MATCHERS.register(name, factory)


def available_matchers() -> list[str]:
    return MATCHERS.names()


def get_matcher(name: str) -> Matcher:
    """A new instance of the backend ``name``."""
    return MATCHERS.get(name)


class SiftMatcher:
    """OpenCV SIFT + ratio test + mutual nearest neighbour + epipolar RANSAC."""

    def __init__(
        self,
        *,
        ratio: float = 0.85,
        ransac_px: float = 2.0,
        grow_px: int = -2,
        upsample_to: int = 480,
        contrast: float = 0.005,
    ) -> None:
        self.ratio = ratio
        self.upsample_to = upsample_to
        self.ransac_px = ransac_px
        self.grow_px = grow_px
        self._contrast = contrast
        self._sift = cv2.SIFT_create(nfeatures=4000, contrastThreshold=contrast)  # type: ignore[attr-defined]

    def __call__(
        self, rgb0: np.ndarray, mask0: np.ndarray, rgb1: np.ndarray, mask1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        kp0, des0 = self._detect(rgb0, mask0)
        kp1, des1 = self._detect(rgb1, mask1)
        empty = np.zeros((0, 2)), np.zeros((0, 2))
        if des0 is None or des1 is None or len(kp0) < 2 or len(kp1) < 2:
            return empty
        bf = cv2.BFMatcher(cv2.NORM_L2)
        fwd = bf.knnMatch(des0, des1, k=2)
        passed = [
            m for m, n in (p for p in fwd if len(p) == 2) if m.distance < self.ratio * n.distance
        ]
        bwd = self._backward(bf, des0, des1, sorted({m.trainIdx for m in passed}))
        pairs = [(m.queryIdx, m.trainIdx) for m in passed if bwd.get(m.trainIdx) == m.queryIdx]
        if not pairs:
            return empty
        uv0 = kp0[[i for i, _ in pairs]]
        uv1 = kp1[[j for _, j in pairs]]
        keep = self._epipolar_inliers(uv0, uv1)
        return uv0[keep], uv1[keep]

    @staticmethod
    def _backward(bf: Any, des0: np.ndarray, des1: np.ndarray, rows: list[int]) -> dict[int, int]:
        """The mutual check's backward nearest neighbours: image-1 descriptor index ->
        its nearest image-0 descriptor, for the ``rows`` of ``des1`` that a forward
        match passing the ratio test points at (a brute-force row's neighbour does not
        depend on the other rows, so this is the full backward match on those rows)."""
        if not rows:
            return {}
        got = bf.knnMatch(np.ascontiguousarray(des1[rows]), des0, k=1)
        return {rows[m[0].queryIdx]: m[0].trainIdx for m in got if m}

    def features(self, rgb: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """The keypoints [u, v] (N, 2) and descriptors (N, 128) or None this matcher finds
        in ``rgb`` inside ``mask`` (:meth:`_detect`: memoized)."""
        return self._detect(rgb, mask)

    def _detect(self, rgb: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Keypoints [u, v] (N, 2) in full-image pixels and descriptors inside the mask.

        Small objects are detected on a crop upsampled so its longer side is about
        ``upsample_to`` px: SIFT finds several times more stable keypoints there.
        Memoized by the image, the mask and the detector's settings
        (:mod:`strep.grounding.memo`): a skill adapted to many scenes in one process
        detects its source features once.
        """
        tag = image_digest(rgb)
        key = digest(tag, np.asarray(mask, dtype=bool), self._settings())
        cached = _FEATURES.get(key)
        if cached is None:
            cached = _FEATURES.put(key, self._detect_now(rgb, mask), tag=tag)
        return cached

    def _settings(self) -> tuple[Any, ...]:
        """What the detection depends on besides the image and the mask."""
        return (self.grow_px, self.upsample_to, self._contrast, cv2.__version__)

    def _detect_now(
        self, rgb: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`_detect` without the memo."""
        vv, uu = np.nonzero(mask)
        if vv.size == 0:
            return np.zeros((0, 2)), None
        pad = 8 + max(self.grow_px, 0)
        h, w = mask.shape
        u0, v0 = max(int(uu.min()) - pad, 0), max(int(vv.min()) - pad, 0)
        u1, v1 = min(int(uu.max()) + pad, w - 1), min(int(vv.max()) + pad, h - 1)
        gray = cv2.cvtColor(np.ascontiguousarray(rgb[v0 : v1 + 1, u0 : u1 + 1]), cv2.COLOR_RGB2GRAY)
        m: np.ndarray = mask[v0 : v1 + 1, u0 : u1 + 1].astype(np.uint8) * 255
        if self.grow_px != 0:  # > 0 grows the mask, < 0 keeps keypoints off its border
            k = 2 * abs(self.grow_px) + 1
            op = cv2.dilate if self.grow_px > 0 else cv2.erode
            m = op(m, np.ones((k, k), np.uint8))
        scale = max(1.0, min(4.0, self.upsample_to / max(gray.shape)))
        if scale > 1.0:
            gray = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
            m = cv2.resize(m, (gray.shape[1], gray.shape[0]), interpolation=cv2.INTER_NEAREST)
        kp, des = self._sift.detectAndCompute(gray, m)
        # pixel centres: crop pixel c at scale s sits at (c + 0.5) * s - 0.5
        uv = (np.array([k.pt for k in kp], dtype=float).reshape(-1, 2) + 0.5) / scale - 0.5
        return uv + np.array([u0, v0], dtype=float), des

    def _epipolar_inliers(self, uv0: np.ndarray, uv1: np.ndarray) -> np.ndarray:
        n = len(uv0)
        keep = np.ones(n, dtype=bool)
        if n >= 12:
            _, inl = cv2.findFundamentalMat(
                uv0, uv1, cv2.FM_RANSAC, self.ransac_px, 0.999, maxIters=2000
            )
        elif n >= 6:
            _, inl = cv2.findHomography(uv0, uv1, cv2.RANSAC, 4 * self.ransac_px)
        else:
            return keep
        if inl is not None and int(inl.sum()) >= 6:
            keep = inl.ravel().astype(bool)
        return keep


register_matcher("sift", SiftMatcher)


def _encode(features: tuple[np.ndarray, np.ndarray | None]) -> list[np.ndarray]:
    uv, des = features
    return [uv] if des is None else [uv, des]


def _decode(arrays: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
    return arrays[0], arrays[1] if len(arrays) > 1 else None


_FEATURES = Memo(name="features", codec=(_encode, _decode))
