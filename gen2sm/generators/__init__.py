"""Generators of the intermediate views: the reference → views with their viewpoints.

* :class:`Generator`, :class:`GeneratorOutput` — the interface and its conventions (:mod:`.base`);
* :class:`BackboneGenerator` — the scoring backbone's own generations (``generator=backbone``, the default);
* :class:`FilesGenerator` — views made by any other tool, read from a folder (``generator=files``);
* ``Zero123PlusGenerator`` (``generator=zero123plus``) and ``SV3DGenerator`` (``generator=sv3d``) —
  imported on first use, so that importing gen2sm does not import diffusers' video models.
"""

from __future__ import annotations

from typing import Any

from gen2sm.generators.backbone import BackboneGenerator
from gen2sm.generators.base import (
    Generator,
    GeneratorOutput,
    declared_meta,
    frame_views,
)
from gen2sm.generators.files import FilesGenerator, write_views

__all__ = [
    "BackboneGenerator",
    "FilesGenerator",
    "Generator",
    "GeneratorOutput",
    "SV3DGenerator",
    "Zero123PlusGenerator",
    "declared_meta",
    "frame_views",
    "write_views",
]

_LAZY = {"Zero123PlusGenerator": "gen2sm.generators.zero123plus", "SV3DGenerator": "gen2sm.generators.sv3d"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'gen2sm.generators' has no attribute {name!r}")
