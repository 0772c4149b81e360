"""Load whichever backbone a weights folder holds: a Zero123-family model or a pixel-space model."""

from __future__ import annotations

import os
from typing import Any

from gen2sm.backbones.base import NovelViewBackbone
from gen2sm.backbones.zero123_io import is_pixel_folder

__all__ = ["load_backbone"]


def load_backbone(path: str | os.PathLike, **kwargs: Any) -> NovelViewBackbone:
    """The backbone of a local folder, by what its ``gen2sm.json`` declares.

    A folder whose ``gen2sm.json`` says ``"latent": "pixel"`` is a
    :class:`~gen2sm.backbones.pixel.PixelBackbone`; any other is a
    :class:`~gen2sm.backbones.zero123.Zero123Backbone` (pass ``flavor="stable_zero123"`` for
    Stable Zero123: the weights do not tell).

    Args:
        path: the folder (layouts in :mod:`gen2sm.backbones.zero123_io`).
        **kwargs: the ``from_pretrained`` arguments of that class (``dtype``, ``device``, ...).
    """
    if is_pixel_folder(path):
        from gen2sm.backbones.pixel import PixelBackbone

        return PixelBackbone.from_pretrained(path, **kwargs)
    from gen2sm.backbones.zero123 import Zero123Backbone

    return Zero123Backbone.from_pretrained(path, **kwargs)
