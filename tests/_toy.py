"""An analytic, exact, autograd-differentiable stand-in backbone for fast unit tests.

The "latent" of a view is a smooth function of its viewpoint: the camera direction (a unit vector,
so the loss is a bowl in the chord distance), the radius offset, spread over a 2x2 "image" with
fixed per-pixel weights. The condition is the view's viewpoint from its metadata, like the oracle;
``predict_noise`` is the exact posterior mean for the target viewpoint = condition + delta.
"""

from __future__ import annotations

import numpy as np
import torch

from gen2sm.backbones.base import Capabilities, Condition, GeneratedViews, NovelViewBackbone
from gen2sm.diffusion import scaled_linear_alphas_cumprod
from gen2sm.images import load_view

WEIGHTS = torch.tensor([[1.0, 0.7], [0.4, -0.6]], dtype=torch.float64)


def features(elevation_deg: torch.Tensor, azimuth_deg: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """``(B, 4, 2, 2)`` float32 latent of viewpoints (differentiable)."""
    el, az = torch.deg2rad(elevation_deg.double()), torch.deg2rad(azimuth_deg.double())
    f = torch.stack([torch.cos(el) * torch.cos(az), torch.cos(el) * torch.sin(az), torch.sin(el), radius.double() - 1.8], -1)
    return (f[:, :, None, None] * WEIGHTS.to(f.device)).float()


def _viewpoint(meta) -> list[float]:
    vp = meta.get("looked_at_viewpoint") or meta["viewpoint"]
    return [float(vp["elevation"]), float(vp["azimuth"]), float(meta.get("viewpoint", vp).get("radius", 1.8))]


class ToyBackbone(NovelViewBackbone):
    """See the module docstring. ``calls`` records every predict_noise batch for spying."""

    def __init__(self, pose_mode: str = "relative_continuous", image_size: int = 16) -> None:
        super().__init__()
        self.capabilities = Capabilities(latent_shape=(4, 2, 2), image_size=image_size, pose_mode=pose_mode, test_only=True)
        self.register_buffer("_ab", scaled_linear_alphas_cumprod(), persistent=False)
        self.calls: list[dict] = []
        self.generated: list[dict] = []

    @property
    def alphas_cumprod(self) -> torch.Tensor:
        return self._ab

    def encode(self, images, meta=None):
        return Condition({"viewpoint": torch.tensor([_viewpoint(m) for m in meta], dtype=torch.float64)})

    def encode_target(self, images, generator=None, meta=None):
        vp = torch.tensor([_viewpoint(m) for m in meta], dtype=torch.float64)
        return features(vp[:, 0], vp[:, 1], vp[:, 2])

    def predict_noise(self, x_t, t, cond, d_elevation, d_azimuth, d_radius, cond_elevation=None):
        vp = cond["viewpoint"]
        x0 = features(
            vp[:, 0] + torch.rad2deg(d_elevation.double()),
            vp[:, 1] + torch.rad2deg(d_azimuth.double()),
            vp[:, 2] + d_radius.double(),
        )
        self.calls.append(
            {"rows": x_t.shape[0], "t": t.clone(), "x_t": x_t.detach().clone(), "cond_elevation": None if cond_elevation is None else cond_elevation.detach().clone()}
        )
        ab = self.alphas_cumprod[t].float().view(-1, 1, 1, 1)
        return (x_t.float() - ab.sqrt() * x0) / (1.0 - ab).sqrt()

    def generate(self, cond, d_elevation, d_azimuth, d_radius, *, cond_elevation=None, steps=50, guidance=3.0, eta=1.0,
                 generator=None, batch_size=32, progress=False, initial_noise=None):
        vp = cond["viewpoint"]
        el = (vp[:, 0] + torch.rad2deg(d_elevation.double())).tolist()
        az = (vp[:, 1] + torch.rad2deg(d_azimuth.double())).tolist()
        r = (vp[:, 2] + d_radius.double()).tolist()
        self.generated.append({"d_elevation": d_elevation.clone(), "d_azimuth": d_azimuth.clone(), "steps": steps,
                               "guidance": guidance, "eta": eta, "cond_elevation": cond_elevation})
        n = len(el)
        images = torch.ones(n, 3, self.capabilities.image_size, self.capabilities.image_size)
        meta = [{"viewpoint": {"elevation": e, "azimuth": a % 360.0, "radius": rr}} for e, a, rr in zip(el, az, r)]
        return GeneratedViews(images, meta)


def toy_view(elevation: float, azimuth: float, radius: float = 1.8, known_elevation: float | None = None, name="toy"):
    """A View of a plain square with a true viewpoint in its metadata."""
    img = np.full((32, 32, 3), 255, np.uint8)
    img[8:24, 10:22] = (200, 40, 40)
    return load_view(img, elevation=known_elevation, meta={"viewpoint": {"elevation": elevation, "azimuth": azimuth, "radius": radius}}, name=name)




class Quadratic:
    """``a (el - e0)^2 + b d(az, a0)^2 + c (dr - d0)^2`` with a recording of every call.

    ``n_terms`` terms share the loss equally (each term is ``loss / n_terms``), so term subsets
    behave like the intermediate views of a real objective.
    """

    def __init__(self, e0=47.0, a0=100.0, d0=0.0, a=1e-4, b=1e-4, c=1.0, n_terms=4, constant=False):
        self.e0, self.a0, self.d0, self.a, self.b, self.c = e0, a0, d0, a, b, c
        self.n_terms, self.constant = n_terms, constant
        self.calls: list[dict] = []
        self.rows = 0

    def __call__(self, elevation, azimuth, d_radius=None, terms=None):
        el = torch.as_tensor(elevation, dtype=torch.float64)
        az = torch.as_tensor(azimuth, dtype=torch.float64)
        dr = torch.zeros_like(el) if d_radius is None else torch.as_tensor(d_radius, dtype=torch.float64)
        if isinstance(terms, slice):
            n_used = len(range(self.n_terms)[terms])
        else:
            n_used = self.n_terms if terms is None else len(terms)
        self.calls.append({"elevation": el.detach().clone(), "azimuth": az.detach().clone(), "terms": terms})
        self.rows += el.numel() * n_used
        if self.constant:
            return torch.zeros_like(el) + 0.0 * el
        d = torch.remainder(az - self.a0 + 180.0, 360.0) - 180.0
        full = self.a * (el - self.e0) ** 2 + self.b * d**2 + self.c * (dr - self.d0) ** 2
        return full * n_used / self.n_terms


def single_start_trust(**kwargs):
    """A :class:`gen2sm.search.TrustRegionRefine` with one start, every term, a 2° first step and the
    cautious model restart (``reset_cos=0.5``): the plain setting the search tests vary one knob of
    (the class's defaults are ``search=grid_trust``'s)."""
    import math

    from gen2sm.search import TrustRegionRefine

    settings = {"iterations": 8, "step": 2.0, "starts": 1, "term_stride": 1, "alternative_ratio": math.inf, "reset_cos": 0.5}
    return TrustRegionRefine(**{**settings, **kwargs})
