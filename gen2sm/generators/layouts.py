"""Viewpoint layouts of the intermediate views: Fibonacci (the paper's), Zero123++'s six, SV3D's orbit.

Each function returns ``(elevation, azimuth)``, ``(N,)`` float64 degrees in the convention of
:mod:`gen2sm.generators.base`: the **absolute** elevation of the view camera and its azimuth
relative to the reference (the generator's input) camera, in [0, 360). :func:`layout` reads one by
name, which is how :class:`gen2sm.generators.BackboneGenerator` generates the scoring backbone's own
views at another model's viewpoints (``generator.layout=zero123plus_v1.2``), to measure what a view
set is worth apart from who draws it.

Sources:

* **Zero123++** — README of SUDO-AI-3D/zero123plus and its issues SUDO-AI-3D/zero123plus#8, #68 and
  #73: azimuths 30°, 90°, …, 330° relative to the input for the six tiles, row-major; absolute
  elevations 30°/−20° alternating in v1.1 and 20°/−10° in v1.2 (the input's elevation is *not* an
  input: the model infers it).
* **SV3D_p** — Stability-AI/generative-models ``scripts/sampling/simple_video_sample.py`` and
  Stability-AI/generative-models#379 (author): 21 frames, the input is the **last** frame (20);
  default azimuths ``linspace(0, 360, 22)[1:] mod 360`` (17.14°, …, 342.86°, then 0° for frame 20),
  relative to frame 20;
  per-frame elevations absolute (the polar angle given to the model is ``90° − elevation``). gen2sm's
  default orbit keeps the reference's elevation on every frame.

**Azimuth direction**: in both models the camera moves along its own +x as the azimuth grows
(counter-clockwise seen from +z, gen2sm's convention), so their published azimuths are gen2sm
azimuths as they are. Zero123++: its teaser image (SUDO-AI-3D/zero123plus
``resources/teaser-low.jpg``), and TencentARC/InstantMesh ``src/utils/camera_util.py``, which
reconstructs a mesh from the six v1.2 views with cameras at ``spherical_camera_pose(azimuths=30, 90,
…, 330, elevations=20/−10)`` — gen2sm's camera centre ``r (cos el cos az, cos el sin az, sin el)``,
z up. SV3D: Stability-AI/generative-models ``scripts/demo/sv3d_helpers.py``, whose ``plot_3D``
draws the orbit with the same formula, and that repository's demo GIF (``assets/sv3d.gif``).
"""

from __future__ import annotations

import torch

from gen2sm import geometry
from gen2sm._checks import check_elevation, check_positive_int

__all__ = ["LAYOUTS", "SV3D_FRAMES", "ZERO123PLUS_VERSIONS", "fibonacci", "layout", "sv3d_orbit", "zero123plus_viewpoints"]

#: Zero123++ views 0–5: azimuth relative to the input (degrees), the same in both versions
ZERO123PLUS_AZIMUTHS = (30.0, 90.0, 150.0, 210.0, 270.0, 330.0)
#: Zero123++ views 0–5: absolute elevations (degrees) per version (README; SUDO-AI-3D/zero123plus#8, #68, #73)
ZERO123PLUS_ELEVATIONS = {
    "v1.1": (30.0, -20.0, 30.0, -20.0, 30.0, -20.0),
    "v1.2": (20.0, -10.0, 20.0, -10.0, 20.0, -10.0),
}
ZERO123PLUS_VERSIONS = tuple(ZERO123PLUS_ELEVATIONS)
#: frames of an SV3D orbit; the input is the last one
SV3D_FRAMES = 21
#: the named layouts of :func:`layout`
LAYOUTS = ("fibonacci", "zero123plus_v1.1", "zero123plus_v1.2", "sv3d_orbit")


def zero123plus_viewpoints(version: str = "v1.2") -> tuple[torch.Tensor, torch.Tensor]:
    """The six viewpoints of a Zero123++ output, tiles in row-major order.

    Example:
        >>> el, az = zero123plus_viewpoints("v1.2")
        >>> el.tolist()[:2], az.tolist()[:2]
        ([20.0, -10.0], [30.0, 90.0])
    """
    if version not in ZERO123PLUS_ELEVATIONS:
        raise ValueError(f"Zero123++ version must be one of {ZERO123PLUS_VERSIONS}, got {version!r}")
    return (torch.tensor(ZERO123PLUS_ELEVATIONS[version], dtype=torch.float64),
            torch.tensor(ZERO123PLUS_AZIMUTHS, dtype=torch.float64))


def sv3d_orbit(elevation: float | list, frames: int = SV3D_FRAMES) -> tuple[torch.Tensor, torch.Tensor]:
    """SV3D_p's default orbit: ``frames`` azimuths ``linspace(0, 360, frames + 1)[1:] mod 360``, the last 0° (the input).

    Args:
        elevation: one absolute elevation for every frame (degrees), or one per frame.
        frames: number of frames (SV3D: 21).

    Example:
        >>> el, az = sv3d_orbit(10.0)
        >>> round(float(az[0]), 2), float(az[-1]), float(el[5])
        (17.14, 0.0, 10.0)
    """
    frames = check_positive_int(frames, "frames", integral_floats=False)
    az = torch.remainder(torch.linspace(0.0, 360.0, frames + 1, dtype=torch.float64)[1:], 360.0)
    el = torch.as_tensor(elevation, dtype=torch.float64).reshape(-1)
    if el.numel() == 1:
        el = el.expand(frames).clone()
    if el.numel() != frames:
        raise ValueError(f"give one elevation or one per frame ({frames}), got {el.numel()}")
    for e in el.tolist():
        check_elevation(e, "orbit elevation")
    return el, az


def fibonacci(n_views: int, band: tuple[float, float] = (0.0, 90.0)) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's ``n_views`` Fibonacci-hemisphere viewpoints (:func:`gen2sm.geometry.fibonacci_viewpoints`)."""
    return geometry.fibonacci_viewpoints(n_views, band)


def layout(name: str, reference_elevation: float, n_views: int = 64, band: tuple[float, float] = (0.0, 90.0)) -> tuple[torch.Tensor, torch.Tensor]:
    """The viewpoints of a named layout (:data:`LAYOUTS`) for a reference at ``reference_elevation`` (degrees).

    ``n_views`` and ``band`` apply to ``"fibonacci"`` only; ``"sv3d_orbit"`` stays at the reference's elevation.
    """
    if name == "fibonacci":
        return fibonacci(n_views, band)
    if name.startswith("zero123plus_"):
        return zero123plus_viewpoints(name[len("zero123plus_"):])
    if name == "sv3d_orbit":
        return sv3d_orbit(reference_elevation)
    raise ValueError(f"layout must be one of {LAYOUTS}, got {name!r}")
