r"""Object masks for photos that have neither an alpha channel nor a white background.

``base.py`` (the :class:`Masker` interface, the refusal checks :func:`check_mask`,
:class:`MaskRefused`) and one file per masker: ``grabcut.py`` (OpenCV GrabCut seeded from the
image border, no weights: the default) and ``rembg.py`` (a learned remover through the ``rembg``
package, its model file on your machine). :func:`build_masker` makes one from its name;
:func:`plain_background` tells whether an image's background is already white (then the
non-white pixels are the mask, as for renders).

:func:`gen2sm.images.load_view` uses them for ``mask="auto"`` (``--ref-mask auto``), and by default
for an image with no alpha whose border is not white.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gen2sm.masks.base import Masker, MaskRefused, as_rgb_uint8, border_sides, check_mask, iou
from gen2sm.masks.grabcut import GrabCutMasker
from gen2sm.masks.rembg import RembgMasker
from gen2sm.pixels import WHITE_THRESHOLD

__all__ = ["Masker", "MaskRefused", "check_mask", "border_sides", "iou", "GrabCutMasker", "RembgMasker", "build_masker", "plain_background",
           "MASKERS"]

#: the maskers by name
MASKERS = {"grabcut": GrabCutMasker, "rembg": RembgMasker}


def build_masker(masker: Masker | str = "grabcut", **kwargs: Any) -> Masker:
    """A masker from its name (:data:`MASKERS`) and arguments, or the masker itself.

    Raises:
        ValueError: an unknown name.
    """
    if isinstance(masker, Masker):
        return masker
    if masker not in MASKERS:
        raise ValueError(f"unknown masker {masker!r}; known: {', '.join(MASKERS)} (or pass a gen2sm.masks.Masker)")
    return MASKERS[masker](**kwargs)


def plain_background(image: Any, white_threshold: int = WHITE_THRESHOLD, min_white: float = 0.5, border: int = 2) -> bool:
    """Whether an image's background is white: at least ``min_white`` of its ``border``-pixel frame is white.

    White means every channel above ``white_threshold`` (:data:`~gen2sm.pixels.WHITE_THRESHOLD`, the
    rule :func:`gen2sm.images.load_view` uses to find the object in a render). Half the frame is enough, so an object that reaches the
    border of a render (over up to half of it) still counts as on white; a photo's border is almost
    never white.

    Example:
        >>> plain_background(np.full((8, 8, 3), 255, np.uint8)), plain_background(np.zeros((8, 8, 3), np.uint8))
        (True, False)
    """
    rgb = as_rgb_uint8(image)
    b = max(1, min(int(border), min(rgb.shape[:2]) // 2))
    frame = np.concatenate([rgb[:b].reshape(-1, 3), rgb[-b:].reshape(-1, 3), rgb[:, :b].reshape(-1, 3), rgb[:, -b:].reshape(-1, 3)])
    return bool(((frame > white_threshold).all(-1)).mean() >= min_white)
