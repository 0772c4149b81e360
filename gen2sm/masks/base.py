r"""The object-mask interface for photos, and the checks every automatic mask must pass.

A :class:`Masker` turns an ``(H, W, 3)`` uint8 RGB photo into an ``(H, W)`` bool mask of the one
object to estimate a pose of (True = object). :func:`check_mask` then refuses the masks that would
give a meaningless pose, each with a one-line :class:`MaskRefused` that names the image and says
what to do:

* **no foreground**: nothing (or less than ``min_fraction`` of the image) was found;
* **nearly the whole image**: more than ``max_fraction`` of it (the background was not separated);
* **touching the border on several sides**: the object reaches ``max_border_sides + 1`` or more of
  the four image sides (it is cut off, or the "object" is the scene);
* **several similar-sized objects**: a second connected component at least ``max_second`` of the
  largest's area (which one is meant is unknown), farther from it than ``join`` of the image's
  shorter side — nearer components are parts of one object that the segmentation split (a thin
  handle lost, say) and are joined to it first.

Otherwise the largest connected component, with the parts joined to it, is kept (specks of the
segmentation dropped) and returned.
"""

from __future__ import annotations

import abc
from typing import Any

import cv2
import numpy as np

from gen2sm.pixels import to_uint8

__all__ = ["Masker", "MaskRefused", "check_mask", "border_sides", "iou", "as_rgb_uint8"]


class MaskRefused(ValueError):
    """An automatic mask that would give a meaningless pose (module docstring); the message says why."""


def as_rgb_uint8(image: Any) -> np.ndarray:
    """``(H, W, 3)`` uint8 from an ``(H, W, 3|4)`` uint8 or float-in-[0, 1] array (an alpha channel is dropped).

    Raises:
        ValueError: another shape.
    """
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[-1] not in (3, 4):
        raise ValueError(f"a masker takes an (H, W, 3) RGB image, got shape {a.shape}")
    a = a[..., :3]
    if a.dtype != np.uint8:
        a = to_uint8(a.astype(np.float64))
    return np.ascontiguousarray(a)


class Masker(abc.ABC):
    """Finds the object in a photo: ``masker(rgb) -> (H, W) bool`` (module docstring).

    Subclasses implement :meth:`segment`; :meth:`__call__` adds :func:`check_mask`.
    """

    #: the option of the ``masker`` config group (``masker=<name>``) that builds this masker
    name: str = "masker"

    @abc.abstractmethod
    def segment(self, rgb: np.ndarray) -> np.ndarray:
        """The raw ``(H, W)`` bool foreground of an ``(H, W, 3)`` uint8 image (before :func:`check_mask`)."""

    def __call__(self, image: Any, name: str = "the image") -> np.ndarray:
        """The checked object mask of ``image`` (``(H, W)`` bool, the original resolution).

        Raises:
            MaskRefused: a refused mask (module docstring).
        """
        rgb = as_rgb_uint8(image)
        raw = np.asarray(self.segment(rgb), dtype=bool)
        if raw.shape != rgb.shape[:2]:
            raise ValueError(f"{type(self).__name__}.segment returned a mask of shape {raw.shape} for an image of {rgb.shape[:2]}")
        return check_mask(raw, name, method=self.name)

    def identity(self) -> dict:
        """The settings that identify this masker (JSON-serialisable; recorded with the views it masks)."""
        return {"name": self.name}


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two ``(H, W)`` bool masks, in [0, 1] (0 for two empty masks).

    Example:
        >>> a = np.zeros((4, 4), bool); a[:2] = True
        >>> iou(a, a), iou(a, ~a), iou(a, np.ones((4, 4), bool))
        (1.0, 0.0, 0.5)
    """
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    return float((a & b).sum() / max(1, (a | b).sum()))


def border_sides(mask: np.ndarray, margin: int = 1) -> int:
    """How many of the four image sides ``mask`` comes within ``margin`` pixels of (0 to 4).

    Args:
        mask: ``(H, W)`` bool.
        margin: a side counts when a mask pixel lies in its outermost ``margin`` rows or columns (>= 1).

    Example:
        >>> m = np.zeros((10, 10), bool); m[0:4, 3:6] = True
        >>> border_sides(m), border_sides(m, margin=4)
        (1, 2)
    """
    if isinstance(margin, bool) or not isinstance(margin, (int, np.integer)) or margin < 1:
        raise ValueError(f"margin must be a positive number of pixels, got {margin!r}")
    m = np.asarray(mask, dtype=bool)
    return int(m[:margin].any()) + int(m[-margin:].any()) + int(m[:, :margin].any()) + int(m[:, -margin:].any())


def check_mask(mask: np.ndarray, name: str = "the image", *, method: str = "auto", min_fraction: float = 0.002,
               max_fraction: float = 0.9, max_border_sides: int = 1, max_second: float = 0.35, join: float = 0.08) -> np.ndarray:
    """The largest connected component of ``mask`` if it is a usable object mask, else :class:`MaskRefused`.

    Args:
        mask: ``(H, W)`` bool foreground.
        name: the image, for the messages.
        method: the masker, for the messages.
        min_fraction, max_fraction: the object's share of the image must lie in between.
        max_border_sides: the object may touch at most this many of the four image sides.
        max_second: a second component of at least this fraction of the largest's area is refused.
        join: components within this fraction of the shorter side of the largest are joined to it.

    Raises:
        MaskRefused: no foreground, nearly the whole image, the border touched on more than
            ``max_border_sides`` sides, or several similar-sized objects.
    """
    m = np.asarray(mask, dtype=bool)
    h, w = m.shape
    hint = "pass the object's mask (--ref-mask/--query-mask FILE, or mask= in Python), or a photo of the object on a plainer background"
    if m.sum() < max(1.0, min_fraction * h * w):
        raise MaskRefused(f"{name}: the {method} mask found no object (foreground {m.mean():.1%} of the image); {hint}")
    count, labels, stats, _ = cv2.connectedComponentsWithStats(m.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(-areas)
    largest = labels == (order[0] + 1)
    radius = max(1, int(round(join * min(h, w))))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    joined = {int(order[0]) + 1}
    while True:  # join the components near the object (parts of it the segmentation split off)
        near = set(np.unique(labels[cv2.dilate(largest.astype(np.uint8), kernel).astype(bool)]).tolist()) - {0} - joined
        if not near:
            break
        joined |= near
        largest = np.isin(labels, sorted(joined))
    rest = sorted((int(areas[i - 1]) for i in range(1, count) if i not in joined), reverse=True)
    if rest and rest[0] >= max_second * int(largest.sum()):
        raise MaskRefused(f"{name}: the {method} mask found several similar-sized objects (the two largest cover "
                          f"{largest.mean():.1%} and {rest[0] / (h * w):.1%} of the image); {hint}")
    share = float(largest.mean())
    if share > max_fraction:
        raise MaskRefused(f"{name}: the {method} mask covers {share:.0%} of the image (the background was not separated); {hint}")
    sides = border_sides(largest)
    if sides > max_border_sides:
        raise MaskRefused(f"{name}: the {method} mask touches {sides} sides of the image (the object is cut off, or the "
                          f"scene was taken for it); {hint}")
    return largest
