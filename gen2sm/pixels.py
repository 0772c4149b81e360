"""Pixel rules: which pixel is the object, how images move between float and 8 bits, the default camera.

Conventions (everywhere in gen2sm):

* an **8-bit** image or mask holds ``uint8`` levels 0..255; a **float** image holds ``level / 255``
  in [0, 1]; a **bool** mask is True on the object;
* the background of a prepared image is **white** (255 in every channel, 1.0 in float);
* thresholds are strict (``>``): a value **above** one is on the side its docstring names.

Each rule is defined here. Where one place needs another value on purpose, it has its own
constant below whose name and docstring say why it differs from the shared one; no value is an
approximation of another (``ALPHA_THRESHOLD / 255`` is not ``FLOAT_MASK_THRESHOLD``, and the two
rules disagree on 8-bit levels 126 and 127).

Conversions keep the dtype they are given: :func:`to_uint8` of a float32 array computes in float32,
of a float64 array in float64 (the two can differ by one level where ``x * 255`` falls on a half).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

__all__ = [
    "ALPHA_THRESHOLD",
    "FLOAT_MASK_THRESHOLD",
    "GENERATED_BACKGROUND_TOLERANCE",
    "ONE2345_WHITE_THRESHOLD",
    "SPLAT_FOREGROUND_DARKNESS",
    "UINT16_TO_UINT8",
    "WHITE_THRESHOLD",
    "ZERO123_FOCAL",
    "ZERO123_FOV",
    "is_white",
    "levels_to_uint8",
    "mask_to_uint8",
    "to_float",
    "to_uint8",
]

#: 8-bit level: a pixel with **every** channel above it (251..255) is white, the background; a pixel
#: with some channel at or below it is the object. The rule of :func:`gen2sm.images.load_view` for an
#: image on a white background and of :func:`gen2sm.masks.plain_background` for a border;
#: renders keep their object pixels at or below it (:data:`gen2sm.data.synthetic.MAX_OBJECT_VALUE`),
#: so it recovers their masks exactly.
WHITE_THRESHOLD: int = 250

#: 8-bit level: the white rule of the One-2-3-45 elevation estimator, which keeps a feature match only
#: where both its endpoints have some channel at or below 245. :mod:`gen2sm.elevation.one2345`
#: reproduces that estimator, so its matchers (:meth:`gen2sm.matching.base.Matcher.match_foreground`,
#: the flow matcher's samples) keep this value rather than :data:`WHITE_THRESHOLD`: a pixel at
#: 246..250 in every channel is the object for ``load_view`` but background for the matches.
ONE2345_WHITE_THRESHOLD: int = 245

#: 8-bit alpha or mask level: above it (126..255) is the object. The rule of
#: :func:`gen2sm.images.load_view` for an alpha channel and for an 8-bit mask file or array.
ALPHA_THRESHOLD: int = 125

#: Float mask or alpha in [0, 1]: above it is the object. Used for float masks given to
#: :func:`gen2sm.images.load_view`, a generator's float alpha (:func:`gen2sm.generators.base.frame_views`)
#: and area-resized masks. Not ``ALPHA_THRESHOLD / 255``: an 8-bit alpha read as ``level / 255`` and
#: held to this keeps 128..255 on the object, where :data:`ALPHA_THRESHOLD` keeps 126..255.
FLOAT_MASK_THRESHOLD: float = 0.5

#: 8-bit levels: the largest channel difference from a generated view's flat background colour
#: (white, or Zero123++'s grey 127) still counted as background when the view is matted
#: (:func:`gen2sm.generators.base.matte`). A distance on both sides of any colour rather than a
#: threshold below white, and wider than :data:`WHITE_THRESHOLD`'s margin of 5 levels, because a
#: generator's decoded background is flat only approximately.
GENERATED_BACKGROUND_TOLERANCE: float = 12.0

#: [0, 1] units: a condition pixel of a ``camera_splat`` model is the object where some channel is
#: darker than white by more than this (:func:`gen2sm.backbones.pathways.foreground_mask`). It is
#: applied to float condition images resized to the model's side (blended edges, not 8-bit levels),
#: and the splat's depth is taken on exactly these pixels: the shipped model was trained with this
#: value, so it stays as it is rather than following :data:`WHITE_THRESHOLD`.
SPLAT_FOREGROUND_DARKNESS: float = 0.03

#: Scale of a 16-bit level to an 8-bit one (``65535 -> 255``), for :func:`levels_to_uint8`.
UINT16_TO_UINT8: float = 255.0 / 65535.0

#: Zero123's focal length as a fraction of the image side: ``f = 280`` px for its 256 px views
#: (a 35 mm lens on a 32 mm sensor). The One-2-3-45 elevation estimator assumes it for the generated
#: views when they come with no intrinsics (:class:`gen2sm.elevation.one2345.One2345Elevation`).
ZERO123_FOCAL: float = 280.0 / 256.0

#: Degrees: the default field of view of the synthetic renders and the oracle backbone, Zero123's
#: camera (:data:`ZERO123_FOCAL`, exactly ``2 atan(128 / 280)``, 49.13°) rounded to 0.1°. The renders
#: are made with the rounded value, so it stays rounded.
ZERO123_FOV: float = 49.1


def is_white(image_u8: Any, threshold: int = WHITE_THRESHOLD) -> np.ndarray:
    """``(H, W)`` bool: pixels of an ``(H, W, 3)`` 8-bit image with every channel above ``threshold``.

    Example:
        >>> is_white(np.array([[[251, 251, 251], [250, 255, 255]]], np.uint8)).tolist()
        [[True, False]]
    """
    return (np.asarray(image_u8) > threshold).all(axis=-1)


def to_uint8(image: Any, *, rounding: str = "nearest") -> Any:
    """8-bit levels of a float image in [0, 1]: ``clip(x, 0, 1) * 255``, then rounded, as ``uint8``.

    Any layout; a tensor gives a tensor (on its device), anything else a numpy array. The product is
    computed in the input's own float dtype (float32 stays float32).

    Args:
        image: float array or tensor, nominally in [0, 1]; values outside are clipped.
        rounding: ``"nearest"`` (half to even, as :func:`numpy.round` and :func:`torch.round`:
            ``0.5 / 255`` gives 0, ``1.5 / 255`` gives 2), or ``"down"`` (truncation, the seeded
            textured backgrounds of :func:`gen2sm.data.backgrounds.textured_background`, whose pixels
            the mask benchmark's recorded results were measured on).

    Example:
        >>> to_uint8(np.array([0.0, 0.6 / 255, 1.4 / 255, 1.0, 2.0])).tolist()
        [0, 1, 1, 255, 255]
        >>> to_uint8(np.array([0.6 / 255, 254.9 / 255]), rounding="down").tolist()
        [0, 254]
    """
    if rounding not in ("nearest", "down"):
        raise ValueError(f"rounding must be 'nearest' or 'down', got {rounding!r}")
    if isinstance(image, torch.Tensor):
        scaled = image.clamp(0, 1) * 255
        return (scaled.round() if rounding == "nearest" else scaled).to(torch.uint8)
    scaled = np.clip(np.asarray(image), 0.0, 1.0) * 255.0
    return (scaled.round() if rounding == "nearest" else scaled).astype(np.uint8)


def to_float(image: Any, dtype: Any = None, *, reciprocal: bool = False) -> Any:
    """A float image in [0, 1] of 8-bit levels: ``level / 255``.

    Any layout; a tensor gives a tensor, anything else a numpy array.

    Args:
        image: ``uint8`` (or other integer) levels 0..255.
        dtype: the float dtype (a numpy dtype for arrays, a torch dtype for tensors); default float32.
        reciprocal: multiply by the float32 reciprocal of 255 instead of dividing (float32 numpy
            arrays only). Faster, and one unit in the last place away from ``level / 255`` for about
            half the levels (0 and 255 stay exact); the score and generation images of a
            :class:`gen2sm.images.View` are made this way, every other conversion divides.

    Example:
        >>> to_float(np.array([0, 51, 255], np.uint8)).tolist()
        [0.0, 0.20000000298023224, 1.0]
    """
    if isinstance(image, torch.Tensor):
        if reciprocal:
            raise ValueError("reciprocal=True is for numpy arrays")
        return image.to(torch.float32 if dtype is None else dtype) / 255.0
    if reciprocal:
        if dtype not in (None, np.float32):
            raise ValueError(f"reciprocal=True gives float32, got dtype {dtype}")
        return np.asarray(image, dtype=np.float32) * np.float32(1.0 / 255.0)
    return np.asarray(image, dtype=np.float32 if dtype is None else dtype) / 255.0


def levels_to_uint8(values: Any, scale: float = 1.0) -> np.ndarray:
    """``uint8`` of numeric levels: ``rint(values * scale)`` (half to even), then clipped to 0..255.

    Rounds before clipping, for integer and 16-bit data (``scale`` :data:`UINT16_TO_UINT8`) as well
    as float images (``scale`` 255, where it equals :func:`to_uint8` of the values).

    Example:
        >>> levels_to_uint8(np.array([-3.0, 12.5, 13.5, 300.0])).tolist()
        [0, 12, 14, 255]
        >>> levels_to_uint8(np.array([0, 32896, 65535]), UINT16_TO_UINT8).tolist()
        [0, 128, 255]
    """
    return np.clip(np.rint(values * scale), 0, 255).astype(np.uint8)


def mask_to_uint8(mask: Any) -> np.ndarray:
    """An 8-bit mask image of a bool mask: 255 on the object, 0 elsewhere (the form mask files take).

    Example:
        >>> mask_to_uint8(np.array([True, False])).tolist()
        [255, 0]
    """
    return np.asarray(mask, dtype=bool).astype(np.uint8) * np.uint8(255)
