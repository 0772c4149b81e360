r"""``grabcut``: a classical foreground segmentation that needs no weights (OpenCV's GrabCut).

The photo is shrunk to at most ``max_side`` pixels and GrabCut (Gaussian-mixture colour models of
object and background, a graph cut; Rother et al. 2004) runs ``iterations`` rounds from each of
several seeds, giving one **candidate** mask per seed:

* the **border seed**: a frame of ``border`` (a fraction of the shorter side) along the image border
  is definite background, the rest probable foreground;
* the **box seeds**: the same frame, and a centred box inset by each fraction in ``boxes`` (of the
  height and the width) probable foreground, the rest probable background.

The border seed separates an object from a background unlike it; but a photo whose background has a
salient subject of its own (a portrait behind the object) leaves the subject in it, and the centred
boxes are what separates the two. Each candidate's largest component is scored by how unlike its
inside is to its surroundings: one minus the Bhattacharyya coefficient of the Lab colour histograms
(8 bins a channel) of a band of ``ring`` (of the shorter side) just inside its outline and a band as
wide just outside. Candidates that reach the background frame (the "object" runs into the scene)
are passed over while any other is left; so is a box seed's candidate that is only a part of a clean
border-seed candidate (one inside the frame scoring at least ``clean``: a tight box cuts a distinctly
coloured part off an object, and the part's surroundings are then more unlike it than the whole
object's). Of the rest, the border seed's is kept unless a box seed's scores more than
``prefer_border_by`` above it, else the best-scoring one is (:meth:`GrabCutMasker.choose`). (A box
seed may cut off a part of an object whose colours the outside also has; the margin keeps the border
seed's whole object where the boxes gain little.)

The mask is brought back to the photo's resolution (bilinear, thresholded at one half), opened and
closed with a small kernel, and checked (:func:`gen2sm.masks.base.check_mask`: the largest component
is kept, nonsense refused). Deterministic: OpenCV's GrabCut seeds its own random state.

Measured by ``benchmarks/masks.py`` (README, "Photos without a mask").
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from gen2sm.masks.base import Masker, border_sides

__all__ = ["GrabCutMasker", "separation"]


def _band(mask: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The bands ``width`` px wide just inside and just outside ``mask``'s outline."""
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * width + 1, 2 * width + 1))
    m = mask.astype(np.uint8)
    return mask & ~cv2.erode(m, k).astype(bool), cv2.dilate(m, k).astype(bool) & ~mask


def _histogram(lab: np.ndarray, where: np.ndarray, bins: int = 8) -> np.ndarray:
    q = lab[where].astype(np.int64) * bins // 256
    h = np.bincount((q[:, 0] * bins + q[:, 1]) * bins + q[:, 2], minlength=bins**3).astype(np.float64)
    return h / max(1.0, h.sum())


def separation(rgb: np.ndarray, mask: np.ndarray, ring: float = 0.12) -> float:
    """How unlike a mask's inside is to its surroundings, in [0, 1] (module docstring); -1 for a mask too
    small or too large to have both bands.

    Args:
        rgb: ``(H, W, 3)`` uint8 image.
        mask: ``(H, W)`` bool candidate.
        ring: width of each band, a fraction of the shorter side.

    Example:
        >>> img = np.zeros((40, 40, 3), np.uint8); img[10:30, 10:30] = 255
        >>> m = np.zeros((40, 40), bool); m[10:30, 10:30] = True
        >>> round(separation(img, m), 3), round(separation(img, np.roll(m, 10, axis=1)), 3)
        (1.0, 0.047)
    """
    return _separation(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2LAB), mask, ring)


def _separation(lab: np.ndarray, mask: np.ndarray, ring: float) -> float:
    """:func:`separation` of an image already in OpenCV's 8-bit Lab (converted once for all candidates)."""
    width = max(2, int(round(ring * min(mask.shape))))
    inner, outer = _band(np.asarray(mask, bool), width)
    if inner.sum() < 10 or outer.sum() < 10:
        return -1.0
    return float(1.0 - np.sqrt(_histogram(lab, inner) * _histogram(lab, outer)).sum())


def _largest(mask: np.ndarray) -> np.ndarray:
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) if count > 2 else mask


class GrabCutMasker(Masker):
    """OpenCV GrabCut from the image border and from centred boxes, the best candidate kept (module docstring).

    Args:
        iterations: GrabCut rounds per seed.
        border: width of the definite-background frame, as a fraction of the shorter side.
        max_side: the photo is shrunk to this longer side first (GrabCut's cost grows with pixels).
        boxes: the centred boxes' insets, fractions of the height and width in [0, 0.45); empty: the
            border seed alone.
        ring: width of the bands that score a candidate, a fraction of the shorter side.
        prefer_border_by: how much more a box seed's candidate must score to replace the border seed's.
        clean: a border seed's candidate inside the frame that scores at least this is a whole object: a box
            seed's candidate mostly inside it (``part_share`` of its pixels) and smaller (under ``part_area``
            of its area) is a part of that object (a tight box cuts a distinctly coloured part off) and
            cannot replace it. ``None``: no such rule.
        part_share, part_area: see ``clean``.

    Raises:
        ValueError: a bad setting.
    """

    name = "grabcut"

    def __init__(self, iterations: int = 5, border: float = 0.03, max_side: int = 320,
                 boxes: Sequence[float] = (0.05, 0.12, 0.2, 0.28, 0.34), ring: float = 0.12,
                 prefer_border_by: float = 0.03, clean: float | None = 0.8, part_share: float = 0.9,
                 part_area: float = 0.8) -> None:
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
        if not 0.0 < float(border) < 0.25:
            raise ValueError(f"border must be in (0, 0.25), got {border}")
        if isinstance(max_side, bool) or not isinstance(max_side, int) or max_side < 32:
            raise ValueError(f"max_side must be an integer >= 32, got {max_side!r}")
        boxes = tuple(float(b) for b in boxes)
        if not all(0.0 <= b < 0.45 for b in boxes):
            raise ValueError(f"boxes must be insets in [0, 0.45), got {boxes}")
        if not 0.0 < float(ring) < 0.5:
            raise ValueError(f"ring must be in (0, 0.5), got {ring}")
        if not float(prefer_border_by) >= 0.0:
            raise ValueError(f"prefer_border_by must be >= 0, got {prefer_border_by}")
        if clean is not None and not 0.0 <= float(clean) <= 1.0:
            raise ValueError(f"clean must be a separation in [0, 1] or None, got {clean}")
        if not (0.0 < float(part_share) <= 1.0 and 0.0 < float(part_area) <= 1.0):
            raise ValueError(f"part_share and part_area must be fractions in (0, 1], got {part_share} and {part_area}")
        self.clean = None if clean is None else float(clean)
        self.part_share, self.part_area = float(part_share), float(part_area)
        self.iterations, self.border, self.max_side = iterations, float(border), max_side
        self.boxes, self.ring, self.prefer_border_by = boxes, float(ring), float(prefer_border_by)

    def identity(self) -> dict:
        return {"name": self.name, "iterations": self.iterations, "border": self.border, "max_side": self.max_side,
                "boxes": list(self.boxes), "ring": self.ring, "prefer_border_by": self.prefer_border_by, "clean": self.clean,
                "part_share": self.part_share, "part_area": self.part_area}

    def _grabcut(self, bgr: np.ndarray, seed: np.ndarray) -> np.ndarray:
        cv2.setRNGSeed(0)
        mask = seed.copy()
        bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
        cv2.grabCut(bgr, mask, None, bgd, fgd, self.iterations, cv2.GC_INIT_WITH_MASK)
        m = ((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)).astype(np.uint8)
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
        return cv2.morphologyEx(cv2.morphologyEx(m, cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k).astype(bool)

    def candidates(self, rgb: np.ndarray) -> list[tuple[float | None, np.ndarray]]:
        """``(box inset or None for the border seed, candidate (H, W) bool)`` for each seed of an ``(H, W, 3)``
        uint8 image, at its resolution (:meth:`segment` passes the shrunk photo); each candidate is its
        largest component, and seeds that found under 20 pixels are left out."""
        h, w = rgb.shape[:2]
        bgr = np.ascontiguousarray(rgb[..., ::-1])
        b = max(1, int(round(self.border * min(h, w))))
        out: list[tuple[float | None, np.ndarray]] = []
        for inset in (None, *self.boxes):
            seed = np.full((h, w), cv2.GC_PR_FGD if inset is None else cv2.GC_PR_BGD, np.uint8)
            if inset is not None:
                y, x = int(round(inset * h)), int(round(inset * w))
                seed[y:h - y, x:w - x] = cv2.GC_PR_FGD
            seed[:b], seed[-b:], seed[:, :b], seed[:, -b:] = cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD, cv2.GC_BGD
            m = self._grabcut(bgr, seed)
            if m.sum() >= 20:
                out.append((inset, _largest(m)))
        return out

    def reaches_frame(self, mask: np.ndarray) -> bool:
        """Whether an ``(H, W)`` candidate comes within 2 px of the definite-background frame (the "object" runs
        into the scene: GrabCut stopped only at the frame)."""
        return border_sides(mask, max(1, int(round(self.border * min(mask.shape)))) + 2) > 0

    def choose(self, found: Sequence[tuple[float | None, np.ndarray]], scores: Sequence[float]) -> int:
        """The index of the kept candidate among :meth:`candidates`' ``found``, given their ``scores``
        (:func:`separation`).

        Candidates that reach the frame (:meth:`reaches_frame`) are passed over while any other is left.
        When the border seed's candidate is among those left and scores at least ``clean``, a box seed's
        candidate that is a part of it (``part_share``, ``part_area``) is passed over too. Of the rest, the
        border seed's is kept unless a box seed's scores more than ``prefer_border_by`` above it; else the
        best-scoring one (the first of equals). When every candidate reaches the frame, all are left, the
        border seed's included (with its margin and its parts rule).

        Example:
            >>> m = GrabCutMasker()
            >>> inner = np.zeros((100, 100), bool); inner[30:70, 30:70] = True
            >>> edge = np.zeros((100, 100), bool); edge[0:70, 30:70] = True
            >>> m.choose([(None, edge), (0.05, edge), (0.2, inner)], [0.9, 0.95, 0.5])  # the frame's passed over
            2
            >>> m.choose([(None, inner), (0.2, inner)], [0.5, 0.52]), m.choose([(None, inner), (0.2, inner)], [0.5, 0.6])
            (0, 1)
            >>> part = np.zeros((100, 100), bool); part[30:45, 30:70] = True  # inside the clean border candidate
            >>> m.choose([(None, inner), (0.34, part)], [0.85, 0.95]), m.choose([(None, inner), (0.34, part)], [0.7, 0.95])
            (0, 1)
        """
        if len(found) != len(scores) or not found:
            raise ValueError(f"choose needs one score per candidate and at least one, got {len(found)} and {len(scores)}")
        inside = [i for i, (_, m) in enumerate(found) if not self.reaches_frame(m)] or list(range(len(found)))
        border_left = found[0][0] is None and inside[0] == 0  # the border seed's candidate is among those left
        if self.clean is not None and border_left and scores[0] >= self.clean:
            whole = found[0][1]
            area = max(1, int(whole.sum()))

            def part_of_whole(m: np.ndarray) -> bool:
                n = max(1, int(m.sum()))
                return int((m & whole).sum()) >= self.part_share * n and n < self.part_area * area

            inside = [0] + [i for i in inside[1:] if not part_of_whole(found[i][1])]
        best = max(inside, key=lambda i: (scores[i], -i))
        if border_left and scores[best] <= scores[0] + self.prefer_border_by:
            return 0
        return best

    def segment(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        scale = min(1.0, self.max_side / max(h, w))
        small = cv2.resize(rgb, (max(8, round(w * scale)), max(8, round(h * scale))), interpolation=cv2.INTER_AREA) if scale < 1 else rgb
        found = self.candidates(small)
        if not found:
            return np.zeros((h, w), bool)
        lab = cv2.cvtColor(np.ascontiguousarray(small), cv2.COLOR_RGB2LAB)
        m = found[self.choose(found, [_separation(lab, m, self.ring) for _, m in found])][1]
        if scale < 1:
            m = cv2.resize(m.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) >= 0.5
        return m
