r"""Zero123's camera vector: the only form in which the Zero123 family sees a relative viewpoint.

Every backbone receives gen2sm's relative viewpoint (deltas condition → target in radians, and the
condition's elevation; :mod:`gen2sm.backbones.base`). The Zero123 UNet consumes it packed into a
4-vector ``T`` (:func:`camera_embedding`), and gen2sm's own pixel-space model takes the same vector
as its FiLM label. The vector is computed here, in one place, from the viewpoint — and never
unpacked again: whatever else needs the geometry (ray maps, warps) takes the viewpoint itself.
"""

from __future__ import annotations

import math
from typing import Literal

import torch

__all__ = ["FLAVORS", "Flavor", "camera_embedding"]

#: the camera-vector variants: Zero123 (also Zero123-XL) and Stable Zero123
FLAVORS = ("zero123", "stable_zero123")

Flavor = Literal["zero123", "stable_zero123"]


def camera_embedding(
    d_elevation: torch.Tensor,
    d_azimuth: torch.Tensor,
    d_radius: torch.Tensor,
    cond_elevation: torch.Tensor | None = None,
    flavor: Flavor = "zero123",
) -> torch.Tensor:
    r"""Zero123's 4-d camera embedding ``T`` of a delta condition → target.

    Args:
        d_elevation: target minus condition elevation, radians, ``(B,)``. Zero123's first entry is
            the polar delta, :math:`\Delta\theta_{polar} = -\Delta\mathrm{elevation}`.
        d_azimuth: target minus condition azimuth, radians, ``(B,)``.
        d_radius: target minus condition camera distance, ``(B,)`` (ignored by Stable Zero123).
        cond_elevation: absolute elevation of the condition view, radians, ``(B,)``; required by
            Stable Zero123, whose last entry is the condition's polar angle ``π/2 - elevation``.
        flavor: ``"zero123"`` (also Zero123-XL) or ``"stable_zero123"``.

    Returns:
        ``(B, 4)`` float32: ``[-Δel, sin Δaz, cos Δaz, Δr]`` or ``[-Δel, sin Δaz, cos Δaz, π/2 - el_c]``.

    Example:
        >>> camera_embedding(torch.tensor([0.1]), torch.tensor([math.pi / 2]), torch.tensor([0.0]))
        tensor([[-1.0000e-01,  1.0000e+00, -4.3711e-08,  0.0000e+00]])
    """
    if flavor not in FLAVORS:
        raise ValueError(f"flavor must be one of {FLAVORS}, got {flavor!r}")
    de, da = d_elevation.float(), d_azimuth.float()
    if flavor == "stable_zero123":
        if cond_elevation is None:
            raise ValueError("Stable Zero123 needs the absolute elevation of the condition view (cond_elevation)")
        last = math.pi / 2 - cond_elevation.float()
    else:
        last = d_radius.float()
    de, da, last = torch.broadcast_tensors(de, da, last)
    return torch.stack([-de, torch.sin(da), torch.cos(da), last], dim=-1)
