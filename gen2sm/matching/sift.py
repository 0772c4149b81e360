"""OpenCV SIFT features matched by nearest neighbours with Lowe's ratio test (no weights needed)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from gen2sm.matching.base import Matcher, Matches, to_uint8

__all__ = ["SIFTMatcher"]


class SIFTMatcher(Matcher):
    """SIFT keypoints (``cv2.SIFT_create``) matched by brute force with Lowe's ratio test.

    Args:
        ratio: keep a match when its distance is below ``ratio`` × the second-best's (Lowe: 0.8; 0.75 is stricter).
        max_features: keypoints kept per image (0: all).
        upscale: resize both images by this factor before detection (default 2: 256-px generations have few keypoints);
            keypoints are returned in the input's pixel coordinates.
        cross_check: also require the match to be the best in the reverse direction.
        contrast_threshold: SIFT's detection threshold (OpenCV's default 0.04; lower finds more
            keypoints on weakly textured objects; the default 0.01 finds enough on renders of smooth objects).

    The confidence of a match is ``1 - d1 / d2`` (how clearly it beats the runner-up), in [0, 1].
    """

    name = "sift"

    def __init__(self, ratio: float = 0.75, max_features: int = 0, upscale: float = 2.0, cross_check: bool = True,
                 contrast_threshold: float = 0.01) -> None:
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"ratio must be in (0, 1], got {ratio}")
        if upscale <= 0:
            raise ValueError(f"upscale must be positive, got {upscale}")
        if int(max_features) < 0:
            raise ValueError(f"max_features must be >= 0, got {max_features}")
        self.ratio, self.max_features, self.upscale, self.cross_check = float(ratio), int(max_features), float(upscale), bool(cross_check)
        if not contrast_threshold > 0:
            raise ValueError(f"contrast_threshold must be positive, got {contrast_threshold}")
        self.contrast_threshold = float(contrast_threshold)
        self._sift = cv2.SIFT_create(nfeatures=self.max_features, contrastThreshold=self.contrast_threshold)

    def identity(self) -> dict:
        return {"name": self.name, "ratio": self.ratio, "max_features": self.max_features, "upscale": self.upscale,
                "cross_check": self.cross_check, "contrast_threshold": self.contrast_threshold}

    def _features(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """SIFT keypoints ``(N, 2)`` in the input's pixel coordinates and their descriptors (``None`` when none are found)."""
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        if self.upscale != 1.0:
            gray = cv2.resize(gray, None, fx=self.upscale, fy=self.upscale, interpolation=cv2.INTER_CUBIC)
        keypoints, descriptors = self._sift.detectAndCompute(gray, None)
        # the centre of pixel i of the upscaled image sits at (i + 0.5) / s - 0.5 of the original
        pts = np.array([k.pt for k in keypoints], dtype=np.float64).reshape(-1, 2)
        return (pts + 0.5) / self.upscale - 0.5, descriptors

    def match(self, image0: Any, image1: Any) -> Matches:
        """Ratio-test matches between two images (module conventions of :mod:`gen2sm.matching.base`)."""
        p0, d0 = self._features(to_uint8(image0))
        p1, d1 = self._features(to_uint8(image1))
        empty = Matches.empty()
        if d0 is None or d1 is None or len(p0) < 2 or len(p1) < 2:
            return empty
        bf = cv2.BFMatcher(cv2.NORM_L2)
        forward = bf.knnMatch(d0, d1, k=2)
        best_back = {}
        if self.cross_check:
            for m in bf.match(d1, d0):
                best_back[m.queryIdx] = m.trainIdx
        i0, i1, conf = [], [], []
        for pair in forward:
            if len(pair) < 2:
                continue
            a, b = pair
            if a.distance >= self.ratio * b.distance:
                continue
            if self.cross_check and best_back.get(a.trainIdx) != a.queryIdx:
                continue
            i0.append(a.queryIdx)
            i1.append(a.trainIdx)
            conf.append(1.0 - a.distance / max(b.distance, 1e-12))
        if not i0:
            return empty
        return Matches(p0[i0], p1[i1], np.clip(np.asarray(conf), 0.0, 1.0))
