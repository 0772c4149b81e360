r"""Object masks for photos that have neither an alpha channel nor a white background.

``base.py`` (the :class:`Masker` interface, the refusal checks :func:`check_mask`,
:class:`MaskRefused`) and one file per masker: ``grabcut.py`` (OpenCV GrabCut seeded from the
image border, no weights: the default) and ``rembg.py`` (a learned remover through the ``rembg``
package, its model file on your machine). Each is an option of the ``masker`` config group
(``gen2sm/configs/masker/``: ``masker=grabcut``, ``masker=rembg masker.model_path=FILE``), which
:func:`build_masker` builds by name (:data:`MASKERS`).

**Which mask an image gets** (:func:`automatic_masker`, for :func:`gen2sm.images.load_view`): the
given mask; else, for ``mask="auto"`` (``--ref-mask auto``) or a :class:`Masker`, that masker's;
else the alpha channel; else, on a white background (:func:`plain_background`), the pixels that are
not white (as for renders); else the automatic mask. The automatic masker is the configured one
(``masker=``) when an image is loaded through :class:`gen2sm.Gen2SM` or the command line, and
:class:`GrabCutMasker` with its defaults otherwise.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gen2sm.masks.base import Masker, MaskRefused, as_rgb_uint8, border_sides, check_mask, iou
from gen2sm.masks.grabcut import GrabCutMasker
from gen2sm.masks.rembg import RembgMasker
from gen2sm.pixels import WHITE_THRESHOLD
from gen2sm.registry import build, options

__all__ = ["Masker", "MaskRefused", "check_mask", "border_sides", "iou", "GrabCutMasker", "RembgMasker", "build_masker", "plain_background",
           "automatic_masker", "MASKERS"]

#: the maskers' names: the options of the ``masker`` config group
MASKERS = tuple(options("masker"))


def build_masker(masker: Masker | str = "grabcut", **kwargs: Any) -> Masker:
    """A masker from its name (an option of the ``masker`` config group, :data:`MASKERS`) and the
    arguments that change its settings there, or the masker itself.

    Raises:
        ValueError: an unknown name.

    Example:
        >>> build_masker("grabcut", iterations=3).identity()["iterations"]
        3
    """
    if isinstance(masker, Masker):
        return masker
    if masker not in MASKERS:
        raise ValueError(f"unknown masker {masker!r}; known: {', '.join(MASKERS)} (or pass a gen2sm.masks.Masker)")
    return build("masker", masker, Masker, **kwargs)


def automatic_masker(mask: Any, has_alpha: bool, rgb: np.ndarray, masker: Masker | None = None,
                     white_threshold: int = WHITE_THRESHOLD) -> Masker | None:
    """The masker that makes an image's mask, or ``None`` when the mask comes from elsewhere (module docstring).

    Args:
        mask: :func:`gen2sm.images.load_view`'s ``mask``: ``"auto"``, a :class:`Masker`, a mask, or ``None``.
        has_alpha: whether the image has an alpha channel.
        rgb: the ``(H, W, 3)`` image (its border decides whether its background is white).
        masker: the automatic masker (the configured one); ``None``: :class:`GrabCutMasker` with its defaults.
        white_threshold: see :func:`plain_background`.

    Returns:
        ``mask`` itself when it is a :class:`Masker`; ``masker`` for ``mask="auto"``, and for no mask
        on an image with no alpha whose background is not white; else ``None`` (the given mask, the
        alpha channel or the non-white pixels are the mask).

    Raises:
        ValueError: a ``masker`` that is not a :class:`Masker`.

    Example:
        >>> automatic_masker("auto", False, np.zeros((8, 8, 3), np.uint8)).name
        'grabcut'
        >>> automatic_masker(None, False, np.full((8, 8, 3), 255, np.uint8)) is None
        True
    """
    if masker is not None and not isinstance(masker, Masker):
        raise ValueError(f"masker must be a gen2sm.masks.Masker or None, got {type(masker).__name__}")
    if isinstance(mask, Masker):
        return mask
    auto = isinstance(mask, str) and mask == "auto"
    if auto or (mask is None and not has_alpha and not plain_background(rgb, white_threshold)):
        return masker if masker is not None else GrabCutMasker()
    return None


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
