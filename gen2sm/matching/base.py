"""The matcher interface: corresponding pixels between two images of the same object.

Conventions: images are ``(3, H, W)`` float tensors in [0, 1] (the object on white, as everywhere in
gen2sm) or ``(H, W, 3)`` uint8 arrays; keypoints are **pixel coordinates** ``(x, y)`` of the input
image (OpenCV convention: the centre of the top-left pixel is ``(0, 0)``), float64.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from typing import Any

import numpy as np
import torch

from gen2sm import pixels
from gen2sm.registry import options

__all__ = ["MATCHERS", "Matcher", "Matches", "to_uint8", "foreground", "on_mask"]

#: the matchers' names: the options of the ``matcher`` config group (``gen2sm/configs/matcher/``), which
#: :func:`gen2sm.matching.build_matcher` builds (the ``matcher`` setting of the elevation estimator and the initializer)
MATCHERS = tuple(options("matcher"))


@dataclasses.dataclass
class Matches:
    """Matched keypoints of an image pair.

    Attributes:
        points0: ``(K, 2)`` float64 pixel coordinates ``(x, y)`` in the first image.
        points1: ``(K, 2)`` float64 pixel coordinates in the second image.
        confidence: ``(K,)`` float64 in [0, 1].
        info: what the matcher says about the pair, JSON-serialisable (e.g. :class:`~gen2sm.matching.FlowMatcher`'s
            ``flow_coverage``); kept by :meth:`select` and :meth:`swapped`, recorded by the initializers.
    """

    points0: np.ndarray
    points1: np.ndarray
    confidence: np.ndarray
    info: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def empty(cls, info: dict | None = None) -> Matches:
        """No matches (with the matcher's ``info``)."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), dict(info or {}))

    def __post_init__(self) -> None:
        self.points0 = np.asarray(self.points0, dtype=np.float64).reshape(-1, 2)
        self.points1 = np.asarray(self.points1, dtype=np.float64).reshape(-1, 2)
        self.confidence = np.asarray(self.confidence, dtype=np.float64).reshape(-1)
        if not (len(self.points0) == len(self.points1) == len(self.confidence)):
            raise ValueError(
                f"matches disagree in length: {len(self.points0)}, {len(self.points1)} and {len(self.confidence)}"
            )

    def __len__(self) -> int:
        return len(self.points0)

    def select(self, keep: np.ndarray) -> Matches:
        """The matches where the boolean ``keep`` is true."""
        return Matches(self.points0[keep], self.points1[keep], self.confidence[keep], dict(self.info))

    def swapped(self) -> Matches:
        """The same matches from the second image to the first."""
        return Matches(self.points1, self.points0, self.confidence, dict(self.info))


def to_uint8(image: Any) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 array from a ``(3, H, W)`` float tensor in [0, 1] or an ``(H, W, 3)`` uint8 array.

    Raises:
        ValueError: any other shape or dtype.
    """
    if isinstance(image, torch.Tensor):
        t = image.detach().float().cpu()
        if t.ndim != 3 or t.shape[0] != 3:
            raise ValueError(f"image tensors must be (3, H, W) in [0, 1], got shape {tuple(t.shape)}")
        return np.ascontiguousarray(pixels.to_uint8(t.permute(1, 2, 0).numpy()))
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[-1] != 3 or a.dtype != np.uint8:
        raise ValueError(f"image arrays must be (H, W, 3) uint8, got shape {a.shape} and dtype {a.dtype}")
    return np.ascontiguousarray(a)


def on_mask(mask: Any, points: np.ndarray) -> np.ndarray:
    """Whether each ``(x, y)`` pixel point ``(N, 2)`` lies on ``mask`` ``(H, W)`` (rounded to the nearest pixel, clipped
    into the image): ``(N,)`` bool."""
    mask = np.asarray(mask, dtype=bool)
    h, w = mask.shape[:2]
    xi = np.clip(np.rint(points[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.rint(points[:, 1]).astype(int), 0, h - 1)
    return mask[yi, xi]


def foreground(image_u8: np.ndarray, threshold: int = pixels.ONE2345_WHITE_THRESHOLD) -> np.ndarray:
    """``(H, W)`` bool: pixels that are not white (some channel ``<= threshold``), as One-2-3-45 keeps matches
    (:data:`gen2sm.pixels.ONE2345_WHITE_THRESHOLD`, not the loader's :data:`gen2sm.pixels.WHITE_THRESHOLD`)."""
    return ~pixels.is_white(image_u8, threshold)


class Matcher(ABC):
    """Interface of a feature matcher (module docstring for the conventions)."""

    #: the option of the ``matcher`` config group that builds this matcher (:func:`gen2sm.matching.build_matcher`)
    name: str = "matcher"

    @abstractmethod
    def match(self, image0: Any, image1: Any) -> Matches:
        """Matches between two images (``(3, H, W)`` float in [0, 1] or ``(H, W, 3)`` uint8)."""

    def match_foreground(self, image0: Any, image1: Any, threshold: int = pixels.ONE2345_WHITE_THRESHOLD) -> Matches:
        """:meth:`match`, keeping only matches whose two endpoints are on the object (not white)."""
        a, b = to_uint8(image0), to_uint8(image1)
        m = self.match(a, b)
        if not len(m):
            return m
        return m.select(on_mask(foreground(a, threshold), m.points0) & on_mask(foreground(b, threshold), m.points1))

    def identity(self) -> dict:
        """The settings that identify this matcher (JSON-serialisable; recorded in results)."""
        return {"name": self.name}
