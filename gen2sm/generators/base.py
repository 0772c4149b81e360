"""The generator interface: the reference turned into intermediate views **with their viewpoints**.

The two-side score needs from its intermediate views only their images and their viewpoints; who
made them does not matter. A :class:`Generator` makes them: the scoring backbone itself at any
viewpoints (:class:`gen2sm.generators.BackboneGenerator`, the default and the official method),
a multi-view model at its fixed viewpoints (Zero123++, SV3D) or any other tool through files.

Conventions of :class:`GeneratorOutput` (those of :class:`gen2sm.PoseEstimate`):

* ``elevation``: the view camera's **absolute** elevation, degrees (above the object's horizontal
  plane; the reference's elevation is on the same scale);
* ``azimuth``: the view camera's azimuth **relative to the reference camera's**, degrees,
  counter-clockwise seen from +z (:mod:`gen2sm.geometry`); the reference is at azimuth 0;
* both are those of the **looked-at** camera of the framed image, as for a query: a view framed by
  :func:`frame_views` has its declared viewpoint turned by the look-at rotation of the framing;
* ``images``: ``(N, 3, S, S)`` float32 in [0, 1], the object on white, framed as the scorer frames a
  query (:func:`gen2sm.images.load_view`: object centred, the bbox filling ``1/(1 + 2 margin)`` of
  the side), ``S`` the scorer's image size, on the CPU;
* ``meta``: one JSON-serialisable dict per view. For a reference whose true viewpoint is known (a
  synthetic render), :func:`declared_meta` writes the views' declared viewpoints in the frame of the
  reference's true one, which is how the test-only oracle scorer reads any generator's views
  (it never needs the images' own metadata).

:meth:`Generator.generate` takes the scoring backbone as well as the reference and its elevation
(``generate(backbone, view, elevation)``): the backbone's image size sets the framing, and the
default generator draws with the backbone itself, so no generator needs a second copy of the scorer.
The two-side score holds its generator (``TwoSideScore(generator=...)``, the config's
``score.generator: ${generator}``), because it is the one role that consumes the views.

A generator also states its :attr:`Generator.license` (the weights' licence, shown in results) and
its :meth:`Generator.identity`, recorded in a reference state: a state made by one generator is
refused by a score configured with another.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from gen2sm import geometry
from gen2sm._checks import check_finite
from gen2sm.pixels import FLOAT_MASK_THRESHOLD, GENERATED_BACKGROUND_TOLERANCE, to_uint8

__all__ = ["Generator", "GeneratorOutput", "declared_meta", "fov_intrinsics", "frame_views", "matte"]


@dataclasses.dataclass
class GeneratorOutput:
    """Intermediate views of a reference and their viewpoints (module docstring for the conventions).

    Attributes:
        images: ``(N, 3, S, S)`` float32 in [0, 1], object on white, the scorer's framing, CPU.
        elevation: ``(N,)`` float64 absolute elevations of the views' (looked-at) cameras, degrees.
        azimuth: ``(N,)`` float64 azimuths relative to the reference, degrees in [0, 360).
        meta: one JSON-serialisable dict per view.
    """

    images: torch.Tensor
    elevation: torch.Tensor
    azimuth: torch.Tensor
    meta: list[dict]

    def __post_init__(self) -> None:
        self.elevation = torch.as_tensor(self.elevation, dtype=torch.float64).reshape(-1)
        self.azimuth = torch.remainder(torch.as_tensor(self.azimuth, dtype=torch.float64).reshape(-1), 360.0)
        n = self.elevation.numel()
        if n == 0:
            raise ValueError("a generator returned no intermediate views")
        if self.images.ndim != 4 or self.images.shape[1] != 3 or self.images.shape[0] != n or self.azimuth.numel() != n:
            raise ValueError(
                f"a generator's output must hold (N, 3, S, S) images and N elevations and azimuths, got images "
                f"{tuple(self.images.shape)}, {n} elevations and {self.azimuth.numel()} azimuths"
            )
        if len(self.meta) != n:
            raise ValueError(f"a generator's output needs one meta dict per view, got {len(self.meta)} for {n} views")
        check_finite(self.elevation, "elevation of the intermediate views")
        check_finite(self.azimuth, "azimuth of the intermediate views")
        if bool((self.elevation.abs() > 90.0).any()):
            raise ValueError(f"elevations of the intermediate views must be within [-90, 90] degrees, got {self.elevation.tolist()}")

    def __len__(self) -> int:
        return int(self.elevation.numel())

    def viewpoints(self) -> list[dict[str, float]]:
        """``[{"elevation": …, "azimuth": …}, …]`` in degrees, one per view (``gen2sm prepare --json``)."""
        return [{"elevation": float(e), "azimuth": float(a)} for e, a in zip(self.elevation.tolist(), self.azimuth.tolist())]


class Generator(ABC):
    """Interface of a generator of intermediate views.

    Subclasses implement :meth:`generate` and set :attr:`license`; :meth:`identity` records their
    settings (extend it with everything that changes the views).
    """

    #: the licence of the weights (or tool) that make the views, shown in results
    license: str = "unknown"

    @abstractmethod
    def generate(self, backbone: Any, view: Any, elevation: float, progress: bool = False) -> GeneratorOutput:
        """The intermediate views of the reference ``view`` at absolute ``elevation`` (degrees).

        Args:
            backbone: the scoring backbone (:class:`gen2sm.backbones.base.NovelViewBackbone`): its
                image size sets the framing; :class:`~gen2sm.generators.BackboneGenerator` generates with it.
            view: the reference :class:`gen2sm.images.View`.
            elevation: the reference camera's absolute elevation, degrees (given or estimated).
            progress: show a progress bar over long work.
        """

    def license_with(self, backbone: Any) -> str:
        """The licence of the views when ``backbone`` scores them (:attr:`license`; a generator that draws
        with the scoring backbone itself returns the backbone's)."""
        return str(self.license)

    def identity(self) -> dict[str, Any]:
        """JSON-serialisable description of what makes the views (class and settings)."""
        return {"class": f"{type(self).__module__}.{type(self).__qualname__}"}


def fov_intrinsics(fov: float, width: int, height: int | None = None) -> np.ndarray:
    """``(3, 3)`` pinhole intrinsics of a camera with horizontal field of view ``fov`` degrees.

    ``f = (W / 2) / tan(fov / 2)``, square pixels, the principal point at the image centre.

    Example:
        >>> round(float(fov_intrinsics(90.0, 200)[0, 0]), 6)
        100.0
    """
    if not (0.0 < float(fov) < 180.0):
        raise ValueError(f"fov must be in (0, 180) degrees, got {fov}")
    height = width if height is None else height
    f = (width / 2.0) / math.tan(math.radians(float(fov)) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def matte(image: np.ndarray, background: Sequence[float] | float,
          tolerance: float = GENERATED_BACKGROUND_TOLERANCE) -> np.ndarray:
    """The object mask of an image on a flat background: pixels farther than ``tolerance`` from it.

    Args:
        image: ``(H, W, 3)`` uint8.
        background: the background colour, 8-bit levels (one value for a grey, or RGB).
        tolerance: largest channel difference (8-bit levels) still counted as background
            (:data:`gen2sm.pixels.GENERATED_BACKGROUND_TOLERANCE` by default).

    Returns:
        ``(H, W)`` bool, True on the object.
    """
    bg = np.broadcast_to(np.asarray(background, dtype=np.float32).reshape(-1), (3,))
    return (np.abs(image.astype(np.float32) - bg).max(axis=-1) > float(tolerance))


def frame_views(
    images: torch.Tensor | np.ndarray,
    elevation: Any,
    azimuth: Any,
    *,
    fov: float,
    size: int,
    background: Sequence[float] | float = 255.0,
    alpha: torch.Tensor | np.ndarray | None = None,
    tolerance: float = GENERATED_BACKGROUND_TOLERANCE,
    margin: float = 0.05,
    min_object_fraction: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Matte generated views, composite them on white and frame them as the scorer frames a query.

    Each image is matted (its ``alpha``, else the pixels that differ from the flat ``background``,
    :func:`matte`), composited on white and look-at warped towards its mask's bbox centre
    (:func:`gen2sm.images.look_at_warp_and_camera` with the pinhole camera of ``fov``), then resized to
    ``size`` — exactly :func:`gen2sm.images.load_view`'s score input. The declared viewpoint of the
    generator's camera (which looks at the object's centre) is turned by the look-at rotation ``rect``,
    giving the looked-at camera's viewpoint, ``rotation_to_viewpoint(rect @ R(elevation, azimuth))``.

    A matte that finds no object (or only ``min_object_fraction`` of the pixels), or the whole image,
    is replaced by the whole frame: pure noise (a random model) is framed as it is, never refused.

    Args:
        images: ``(N, 3, H, W)`` float in [0, 1] (tensor or array).
        elevation: ``(N,)`` absolute elevations of the generator's cameras, degrees.
        azimuth: ``(N,)`` azimuths relative to the reference, degrees.
        fov: the generator's field of view, degrees.
        size: the scorer's image side (``backbone.capabilities.image_size``).
        background: the generator's background colour, 8-bit levels.
        alpha: optional ``(N, H, W)`` alpha in [0, 1] (thresholded at 0.5,
            :data:`gen2sm.pixels.FLOAT_MASK_THRESHOLD`), instead of matting.
        tolerance: see :func:`matte`.
        margin: the look-at margin (the query's: 0.05).
        min_object_fraction: smallest fraction of pixels a matte must keep to be used.

    Returns:
        ``(images (N, 3, size, size) float32, elevation (N,) float64, azimuth (N,) float64)``, the
        viewpoints those of the looked-at cameras, azimuth in [0, 360).
    """
    from gen2sm.images import look_at_warp_and_camera, score_image

    x = torch.as_tensor(images).detach().float().cpu()
    if x.ndim != 4 or x.shape[1] != 3:
        raise ValueError(f"images must have shape (N, 3, H, W), got {tuple(x.shape)}")
    el = torch.as_tensor(elevation, dtype=torch.float64).reshape(-1)
    az = torch.as_tensor(azimuth, dtype=torch.float64).reshape(-1)
    n, _, h, w = x.shape
    if el.numel() != n or az.numel() != n:
        raise ValueError(f"one elevation and azimuth per image are needed, got {el.numel()} and {az.numel()} for {n} images")
    K = fov_intrinsics(fov, w, h)
    out, out_el, out_az = [], [], []
    for i in range(n):
        rgb = to_uint8(x[i].permute(1, 2, 0).numpy())
        if alpha is not None:
            m = torch.as_tensor(alpha[i]).detach().float().cpu().numpy() > FLOAT_MASK_THRESHOLD
        else:
            m = matte(rgb, background, tolerance)
        if m.mean() < min_object_fraction or m.all():
            m = np.ones((h, w), dtype=bool)
        look = look_at_warp_and_camera(rgb, m, K, margin=margin, size=size)
        out.append(score_image(look.warp, size))
        e, a = geometry.rotation_to_viewpoint(look.rect @ geometry.viewpoint_to_rotation(float(el[i]), float(az[i])))
        out_el.append(float(e))
        out_az.append(float(a))
    return torch.stack(out), torch.tensor(out_el, dtype=torch.float64), torch.tensor(out_az, dtype=torch.float64) % 360.0


def declared_meta(reference: Any, elevation: Any, azimuth: Any) -> list[dict]:
    """Per-view metadata that places declared viewpoints in the frame of the reference's true one.

    For a reference whose true (looked-at) viewpoint is known (``reference.meta["looked_at_viewpoint"]``,
    synthetic renders and posed datasets), view ``i`` gets ``{"looked_at_viewpoint": {"elevation":
    elevation[i], "azimuth": reference azimuth + azimuth[i]}, "viewpoint": {..., "radius": reference
    radius}, "declared": True}`` — what the test-only oracle scorer reads as the views' true viewpoints.
    For any other reference the dicts are ``{"declared": True}``.

    Args:
        reference: the reference :class:`gen2sm.images.View`.
        elevation: ``(N,)`` absolute elevations, degrees.
        azimuth: ``(N,)`` azimuths relative to the reference, degrees.
    """
    el = torch.as_tensor(elevation, dtype=torch.float64).reshape(-1).tolist()
    az = torch.as_tensor(azimuth, dtype=torch.float64).reshape(-1).tolist()
    meta = getattr(reference, "meta", None) or {}
    looked_at = meta.get("looked_at_viewpoint") if isinstance(meta, Mapping) else None
    if not looked_at:
        return [{"declared": True} for _ in el]
    radius = float((meta.get("viewpoint") or {}).get("radius", 1.8))
    ref_az = float(looked_at["azimuth"])
    return [
        {
            "looked_at_viewpoint": {"elevation": e, "azimuth": (ref_az + a) % 360.0},
            "viewpoint": {"elevation": e, "azimuth": (ref_az + a) % 360.0, "radius": radius},
            "declared": True,
        }
        for e, a in zip(el, az)
    ]
