r"""``grabcut``: a classical foreground segmentation that needs no weights (OpenCV's GrabCut).

The photo is shrunk to at most ``max_side`` pixels; a frame of ``border`` (a fraction of the shorter
side) along the image border is definite background, the rest probable foreground, and GrabCut
(Gaussian-mixture colour models of both, a graph cut; Rother et al. 2004) runs ``iterations``
rounds from that seed. A second pass seeds the box around the first pass's object as probable
foreground, the rest as background, which removes background that merely looks unlike the border.
The mask is brought back to the photo's resolution (bilinear, thresholded at one half), opened and
closed with a small kernel, and checked (:func:`gen2sm.masks.base.check_mask`: the largest component
is kept, nonsense refused). Deterministic: OpenCV's GrabCut seeds its own random state.
"""

from __future__ import annotations

import cv2
import numpy as np

from gen2sm.masks.base import Masker

__all__ = ["GrabCutMasker"]


class GrabCutMasker(Masker):
    """OpenCV GrabCut seeded from the image border (module docstring).

    Args:
        iterations: GrabCut rounds per pass.
        border: width of the definite-background frame, as a fraction of the shorter side.
        max_side: the photo is shrunk to this longer side first (GrabCut's cost grows with pixels).
        box_margin: the second pass's probable-foreground box grows the first object's box by this
            fraction of its size on each side.

    Raises:
        ValueError: a bad setting.
    """

    name = "grabcut"

    def __init__(self, iterations: int = 5, border: float = 0.03, max_side: int = 320, box_margin: float = 0.1) -> None:
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
        if not 0.0 < float(border) < 0.25:
            raise ValueError(f"border must be in (0, 0.25), got {border}")
        if isinstance(max_side, bool) or not isinstance(max_side, int) or max_side < 32:
            raise ValueError(f"max_side must be an integer >= 32, got {max_side!r}")
        if not 0.0 <= float(box_margin) <= 1.0:
            raise ValueError(f"box_margin must be in [0, 1], got {box_margin}")
        self.iterations, self.border, self.max_side, self.box_margin = iterations, float(border), max_side, float(box_margin)

    def config(self) -> dict:
        return {"name": self.name, "iterations": self.iterations, "border": self.border, "max_side": self.max_side,
                "box_margin": self.box_margin}

    def _grabcut(self, bgr: np.ndarray, seed: np.ndarray) -> np.ndarray:
        cv2.setRNGSeed(0)
        mask = seed.copy()
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.grabCut(bgr, mask, None, bgd, fgd, self.iterations, cv2.GC_INIT_WITH_MASK)
        return (mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        scale = min(1.0, self.max_side / max(h, w))
        small = cv2.resize(rgb, (max(8, round(w * scale)), max(8, round(h * scale))), interpolation=cv2.INTER_AREA) if scale < 1 else rgb
        bgr = np.ascontiguousarray(small[..., ::-1])
        sh, sw = small.shape[:2]
        b = max(1, int(round(self.border * min(sh, sw))))
        seed = np.full((sh, sw), cv2.GC_PR_FGD, np.uint8)
        seed[:b], seed[-b:], seed[:, :b], seed[:, -b:] = cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD
        first = self._grabcut(bgr, seed)
        if first.any():  # second pass: probable foreground only in a box around the first object
            ys, xs = np.nonzero(first)
            my, mx = self.box_margin * (ys.max() - ys.min() + 1), self.box_margin * (xs.max() - xs.min() + 1)
            y0, y1 = max(b, int(ys.min() - my)), min(sh - b, int(ys.max() + my) + 1)
            x0, x1 = max(b, int(xs.min() - mx)), min(sw - b, int(xs.max() + mx) + 1)
            if y1 > y0 and x1 > x0:
                seed2 = np.full((sh, sw), cv2.GC_BGD, np.uint8)
                seed2[y0:y1, x0:x1] = cv2.GC_PR_BGD
                seed2[y0:y1, x0:x1][first[y0:y1, x0:x1]] = cv2.GC_PR_FGD
                second = self._grabcut(bgr, seed2)
                first = second if second.any() else first
        m = first.astype(np.float32)
        if scale < 1:
            m = cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR)
        m = (m >= 0.5).astype(np.uint8)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        m = cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k)
        return m.astype(bool)
