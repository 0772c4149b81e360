r"""Photo-like backgrounds for synthetic renders: what a masker must separate an object from.

:func:`textured_background` makes an ``(S, S, 3)`` uint8 background without alpha, seeded:

* ``"noise"`` — smooth colour noise (cubic-upsampled random values between two random colours);
* ``"stripes"`` — stripes of two random colours at a random angle and frequency;
* ``"photo"`` — a random square crop of a photograph that ships with matplotlib
  (``grace_hopper.jpg`` in its sample data: a portrait, so the background holds a salient subject
  of its own — the hard case).

:func:`composite` puts a render's object on one (the render's mask decides, pixel for pixel).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from gen2sm.pixels import to_uint8

__all__ = ["BACKGROUNDS", "textured_background", "composite"]

#: the kinds :func:`textured_background` makes
BACKGROUNDS = ("noise", "stripes", "photo")


def _photo() -> np.ndarray:
    import matplotlib
    from PIL import Image

    path = os.path.join(matplotlib.get_data_path(), "sample_data", "grace_hopper.jpg")
    return np.asarray(Image.open(path).convert("RGB"))


def textured_background(kind: str, rng: np.random.Generator, size: int) -> np.ndarray:
    """An ``(size, size, 3)`` uint8 background of ``kind`` (module docstring), drawn from ``rng``.

    Raises:
        ValueError: an unknown kind or a size under 16.
    """
    import cv2

    if kind not in BACKGROUNDS:
        raise ValueError(f"unknown background {kind!r}; known: {', '.join(BACKGROUNDS)}")
    if int(size) < 16:
        raise ValueError(f"size must be at least 16, got {size}")
    size = int(size)
    if kind == "noise":
        n = cv2.resize(rng.random((size // 8, size // 8, 3)), (size, size), interpolation=cv2.INTER_CUBIC)
        lo, hi = rng.random((2, 3))
        # truncated, not rounded: the seeded backgrounds stay those the recorded mask results were measured on
        return to_uint8(lo + (hi - lo) * n, rounding="down")
    if kind == "stripes":
        yy, xx = np.mgrid[:size, :size]
        f, a = rng.uniform(0.05, 0.3), rng.uniform(0, np.pi)
        on = (np.sin(f * (xx * np.cos(a) + yy * np.sin(a))) > 0)[..., None]
        c = rng.integers(0, 255, (2, 3))
        return np.where(on, c[0], c[1]).astype(np.uint8)
    photo = _photo()
    h, w = photo.shape[:2]
    side = int(rng.integers(min(h, w) // 2, min(h, w)))
    y, x = int(rng.integers(0, h - side + 1)), int(rng.integers(0, w - side + 1))
    return cv2.resize(photo[y:y + side, x:x + side], (size, size), interpolation=cv2.INTER_AREA)


def composite(render: Any, background: np.ndarray) -> np.ndarray:
    """The render's object on ``background``: ``(H, W, 3)`` uint8, no alpha (the render's ``image`` and ``mask``).

    Raises:
        ValueError: a background of another size.
    """
    image, mask = np.asarray(render.image), np.asarray(render.mask, dtype=bool)
    if background.shape != image.shape:
        raise ValueError(f"the background is {background.shape}, the render {image.shape}")
    return np.where(mask[..., None], image, background).astype(np.uint8)
