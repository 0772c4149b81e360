r"""The oracle backbone: the exact denoiser of a known mesh, in pixel space. **Test-only.**

A perfect novel-view model of a known object would output the object seen from the target
viewpoint. The oracle is that model, so the whole estimation pipeline can be proven end to end
before any learned backbone is trusted:

* the "latent" of an image is the image itself at ``resolution`` pixels, mapped to
  ``latent_scale * (2 x - 1)`` (area downsampling of the 256-px model input);
* a condition is the **true viewpoint** of the condition image, read from its metadata
  (``View.meta["looked_at_viewpoint"]``, which :func:`gen2sm.images.load_view` derives from the true
  camera pose of a synthetic render, plus the radius of ``View.meta["viewpoint"]``; generated views
  carry it from the oracle). This is knowledge a real model cannot have — it is what makes the
  oracle an oracle;
* for a target viewpoint ``v = condition viewpoint + delta`` the clean target :math:`x_0^*` is a
  render prepared exactly like a query (:func:`gen2sm.images.load_view`: mask, look-at warp, resize,
  then area downsampling), and the predicted noise is the exact posterior mean
  :math:`\hat\epsilon = (x_t - \sqrt{\bar\alpha_t}\,x_0^*)/\sqrt{1-\bar\alpha_t}`;
* ``generate`` returns such prepared renders.

**Viewpoints are those of the looked-at cameras**, as in the method: a prepared image is a
look-at warp towards its bbox centre, and the pipeline reads an estimated viewpoint as that of the
warped camera (:func:`gen2sm.geometry.relative_rotation` then undoes the warp). So the oracle's image
"at ``v``" is the render from the camera position ``u`` whose *warped* camera has viewpoint ``v``.
``u`` is solved by a fixed-point iteration on the silhouette box predicted from projected vertices
(no rendering), then checked on the render itself and corrected if it is off by more than ``tol``
degrees. The residual is then zero at the true candidate up to ``tol``, and what error remains with a
perfect search is the method's own: the look-at warp adds a small roll that the no-roll viewpoint
cannot represent (below a degree for centred objects; ``benchmarks/oracle_accuracy.py``).

:math:`x_0^*` is differentiable in the delta through central finite differences of renders
(``fd_step`` degrees, ``fd_step_radius`` units), so gradient refinement works. Renders are cached.
Targets beyond the pole (elevation above 90°) are folded to the same camera position,
``(180° - θ, φ + 180°)``, seen without roll.

**Controlled degradation (a simulation, labelled as one).** With ``degradation = s > 0`` the oracle
stops being perfect in a documented way that grows with the viewpoint change, so the paper's
mechanism can be tested under stated assumptions: for a condition → target change of ``δ`` degrees
(the angle between the two camera directions) it predicts, instead of :math:`x_0^*`,

.. math:: \tilde x_0 = (1 - w)\,\big[(1 - w)\,x_0^* + w\,G_\sigma(x_0^*)\big] + w\,x_0^{cond},
          \qquad w = \min(1,\ s\,\delta / 180°),

the target blurred (Gaussian, ``σ = degradation_blur`` pixels of the ``resolution`` grid) and blended
toward the condition view itself in proportion to ``δ``; ``generate`` returns the same degraded
images. ``s = 1`` turns a 180° change into a copy of the condition. It models a generator that
hedges toward its input for far views, which is what the two-side score is claimed to be robust to;
it does not model a real model's failure modes (hallucinated parts, wrong textures).

``latent_scale`` sets the loss scale. The official refinement learning rate (1400° per unit
gradient) was tuned to Zero123's flat loss summed over the intermediate views of a step; pixel
residuals are far steeper. The curvature of the summed loss grows with the number of views ``N``
and with ``latent_scale**2``, so the default 0.05 is calibrated for ``N = 64`` (the paper preset) and
about ``0.4 / sqrt(N)`` keeps the same step for other ``N`` (``benchmarks/oracle_accuracy.py``).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any

import torch

from gen2sm.backbones.base import Capabilities, Condition, GeneratedViews, NovelViewBackbone
from gen2sm.diffusion import epsilon_from_x0, scaled_linear_alphas_cumprod
from gen2sm.pixels import ZERO123_FOV

__all__ = ["OracleBackbone"]


def _fold(elevation: float, azimuth: float) -> tuple[float, float]:
    """Same camera position with elevation in [-90, 90]."""
    e = (elevation + 180.0) % 360.0 - 180.0  # (-180, 180]
    if e > 90.0:
        return 180.0 - e, (azimuth + 180.0) % 360.0
    if e < -90.0:
        return -180.0 - e, (azimuth + 180.0) % 360.0
    return e, azimuth % 360.0


class OracleBackbone(NovelViewBackbone):
    """Exact pixel-space denoiser of a known mesh (see the module docstring).

    Args:
        mesh: a mesh name (``"duck"``, ``"procedural:<seed>"``), a mesh file path, or a
            ``trimesh`` mesh or scene — see :func:`gen2sm.data.synthetic.load_mesh`.
        resolution: side of the pixel-space "latent".
        render_size: side of the renders before preparation (the query renders' size).
        fov: field of view of the renders in degrees, used when the condition has no K.
        lighting: ``"lit"`` or ``"flat"`` (must match the query renders).
        image_size: side of the prepared images (256 for the Zero123 family).
        latent_scale: factor on the ``[-1, 1]`` pixels (sets the loss scale).
        fd_step: finite-difference step for the angles, degrees.
        fd_step_radius: finite-difference step for the radius.
        tol: accepted error of a render's looked-at viewpoint, degrees (see the module docstring).
        cache_size: renders kept in memory.
        degradation: strength ``s >= 0`` of the simulated generation error (module docstring); 0 is
            the exact oracle.
        degradation_blur: blur ``σ`` in ``resolution`` pixels at full degradation.
    """

    def __init__(
        self,
        mesh: Any,
        resolution: int = 32,
        render_size: int = 128,
        fov: float = ZERO123_FOV,
        lighting: str = "lit",
        image_size: int = 256,
        latent_scale: float = 0.05,
        fd_step: float = 1.0,
        fd_step_radius: float = 0.02,
        tol: float = 0.25,
        cache_size: int = 50_000,
        degradation: float = 0.0,
        degradation_blur: float = 2.0,
    ) -> None:
        super().__init__()
        from gen2sm.data.synthetic import Renderer, load_mesh

        if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 4:
            raise ValueError(f"resolution must be an integer >= 4, got {resolution!r}")
        if image_size % resolution:
            raise ValueError(f"image_size ({image_size}) must be a multiple of resolution ({resolution})")
        if latent_scale <= 0 or fd_step <= 0 or fd_step_radius <= 0:
            raise ValueError("latent_scale, fd_step and fd_step_radius must be positive")
        if not (math.isfinite(degradation) and degradation >= 0) or not (math.isfinite(degradation_blur) and degradation_blur > 0):
            raise ValueError(f"degradation must be >= 0 and degradation_blur > 0, got {degradation} and {degradation_blur}")
        self.degradation, self.degradation_blur = float(degradation), float(degradation_blur)
        self.mesh_spec = mesh if isinstance(mesh, str) else getattr(mesh, "metadata", {}).get("name", "mesh")
        self._renderer = Renderer(load_mesh(mesh) if isinstance(mesh, str) else mesh, size=render_size, fov=fov, lighting=lighting)
        self.resolution, self.render_size, self.fov, self.lighting = resolution, render_size, float(fov), lighting
        self.image_size, self.latent_scale = image_size, float(latent_scale)
        self.fd_step, self.fd_step_radius, self.tol = float(fd_step), float(fd_step_radius), float(tol)
        self.capabilities = Capabilities(
            latent_shape=(3, resolution, resolution),
            image_size=image_size,
            license="n/a (renders a known mesh)",
            test_only=True,
        )
        self.register_buffer("_alphas_cumprod", scaled_linear_alphas_cumprod(), persistent=False)
        self._cache: OrderedDict[tuple[float, float, float], torch.Tensor] = OrderedDict()
        self._cache_size = int(cache_size)
        self.renders = 0  #: renders performed (cache misses)

    @property
    def renderer(self) -> Any:
        """The :class:`gen2sm.data.synthetic.Renderer` of the oracle's mesh (to render matching views)."""
        return self._renderer

    # -- interface ---------------------------------------------------------------------------------
    @property
    def alphas_cumprod(self) -> torch.Tensor:
        return self._alphas_cumprod

    def identity(self) -> dict[str, Any]:
        return {
            **super().identity(),
            "mesh": str(self.mesh_spec),
            "resolution": self.resolution,
            "render_size": self.render_size,
            "lighting": self.lighting,
            "latent_scale": self.latent_scale,
            **({"degradation": self.degradation, "degradation_blur": self.degradation_blur} if self.degradation else {}),
        }

    def encode(self, images: torch.Tensor, meta: Sequence[Mapping[str, Any]] | None = None) -> Condition:
        """The true looked-at viewpoints ``(B, 3)`` = (elevation°, azimuth°, radius) from ``meta``."""
        n = images.shape[0]
        if meta is None or len(meta) != n:
            raise ValueError(
                "the oracle backbone needs each condition image's true viewpoint in its metadata "
                "(View.meta['looked_at_viewpoint']); it is a test-only backbone for synthetic renders"
            )
        rows = []
        for m in meta:
            looked_at = m.get("looked_at_viewpoint") if isinstance(m, Mapping) else None
            position = m.get("viewpoint") if isinstance(m, Mapping) else None
            if not looked_at or not position:
                raise ValueError(
                    "the oracle backbone needs the true viewpoint of every condition image, but View.meta has no "
                    "'looked_at_viewpoint'/'viewpoint'; load synthetic renders (or PNGs written by "
                    "gen2sm.data.synthetic.save_render) with load_view, or the views of a dataset whose poses are known "
                    "in a z-up frame (gen2sm.data.datasets.load_pair_view, as gen2sm eval does)"
                )
            rows.append([float(looked_at["elevation"]), float(looked_at["azimuth"]), float(position.get("radius", 1.8))])
        return Condition({"viewpoint": torch.tensor(rows, dtype=torch.float64, device=self.device)})

    def encode_target(
        self,
        images: torch.Tensor,
        generator: torch.Generator | None = None,
        meta: Sequence[Mapping[str, Any]] | None = None,
    ) -> torch.Tensor:
        """Pixel latents ``(B, 3, res, res)``: area-downsampled images mapped to the latent scale."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (B, 3, H, W), got {tuple(images.shape)}")
        s, r = images.shape[-1], self.resolution
        if images.shape[-2] != s or s % r:
            raise ValueError(f"images must be square with a side that is a multiple of {r}, got {tuple(images.shape[-2:])}")
        f = s // r
        # area downsampling, in numpy: torch's small-tensor overhead dominates here
        x = images.detach().float().cpu().numpy().reshape(images.shape[0], 3, r, f, r, f).mean(axis=(3, 5))
        return torch.from_numpy(self.latent_scale * (2.0 * x - 1.0)).float().to(self.device)

    def predict_noise(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        cond: Condition,
        d_elevation: torch.Tensor,
        d_azimuth: torch.Tensor,
        d_radius: torch.Tensor,
        cond_elevation: torch.Tensor | None = None,
    ) -> torch.Tensor:
        vp = cond["viewpoint"]
        target_el = vp[:, 0].to(d_elevation) + torch.rad2deg(d_elevation)
        target_az = vp[:, 1].to(d_azimuth) + torch.rad2deg(d_azimuth)
        target_r = vp[:, 2].to(d_radius) + d_radius
        x0 = _RenderTargets.apply(self, target_el, target_az, target_r).to(x_t.device)
        if self.degradation:
            x0 = self.degrade(x0, vp[:, 0].to(d_elevation), target_el, torch.rad2deg(d_azimuth), self._targets(
                vp[:, 0].cpu(), vp[:, 1].cpu(), vp[:, 2].cpu()).to(x_t.device))
        return epsilon_from_x0(x_t, x0, t, self.alphas_cumprod)

    def degradation_weight(self, cond_elevation: torch.Tensor, target_elevation: torch.Tensor, d_azimuth: torch.Tensor) -> torch.Tensor:
        """``w = min(1, s δ / 180°)`` with ``δ`` the angle between the camera directions (degrees in)."""
        e1, e2, da = (torch.deg2rad(x.double()) for x in (cond_elevation, target_elevation, d_azimuth))
        cos_delta = torch.sin(e1) * torch.sin(e2) + torch.cos(e1) * torch.cos(e2) * torch.cos(da)
        delta = torch.rad2deg(torch.arccos(cos_delta.clamp(-1.0 + 1e-12, 1.0 - 1e-12)))
        return (self.degradation * delta / 180.0).clamp(max=1.0).float()

    def degrade(self, x0: torch.Tensor, cond_elevation: torch.Tensor, target_elevation: torch.Tensor,
                d_azimuth: torch.Tensor, x_cond: torch.Tensor) -> torch.Tensor:
        """The simulated generation error of the module docstring; differentiable in the angles.

        ``x0`` and ``x_cond`` are ``(B, 3, S, S)`` latents or images; the blur scales with ``S / resolution``.
        """
        import kornia

        w = self.degradation_weight(cond_elevation, target_elevation, d_azimuth).to(x0.device).view(-1, 1, 1, 1)
        sigma = self.degradation_blur * x0.shape[-1] / self.resolution
        k = 2 * int(math.ceil(3 * sigma)) + 1
        blurred = kornia.filters.gaussian_blur2d(x0, (k, k), (sigma, sigma), border_type="replicate")
        return (1 - w) * ((1 - w) * x0 + w * blurred) + w * x_cond.to(x0)

    def generate(
        self,
        cond: Condition,
        d_elevation: torch.Tensor,
        d_azimuth: torch.Tensor,
        d_radius: torch.Tensor,
        *,
        cond_elevation: torch.Tensor | None = None,
        steps: int = 50,
        guidance: float = 3.0,
        eta: float = 1.0,
        generator: torch.Generator | None = None,
        batch_size: int = 32,
        progress: bool = False,
        initial_noise: torch.Tensor | None = None,
    ) -> GeneratedViews:
        """Prepared renders at the target (looked-at) viewpoints; sampler settings are ignored."""
        vp = cond["viewpoint"].cpu()
        el = (vp[:, 0] + torch.rad2deg(d_elevation.detach().double().cpu())).tolist()
        az = (vp[:, 1] + torch.rad2deg(d_azimuth.detach().double().cpu())).tolist()
        r = (vp[:, 2] + d_radius.detach().double().cpu()).tolist()
        images, meta = [], []
        for i, (e, a, rr) in enumerate(zip(el, az, r)):
            image, _, position, K = self._solve(e, a, rr)
            if self.degradation:
                cond_image = self._solve(float(vp[i, 0]), float(vp[i, 1]), float(vp[i, 2]))[0]
                image = self.degrade(image[None], vp[i : i + 1, 0], torch.tensor([e]), torch.tensor([a - float(vp[i, 1])]),
                                     cond_image[None])[0].clamp(0.0, 1.0)
            images.append(image)
            # The oracle's image "at v" is defined as the solved render for v, so the view is at v.
            fe, fa = _fold(e, a)
            meta.append(
                {
                    "looked_at_viewpoint": {"elevation": fe, "azimuth": fa},
                    "viewpoint": {"elevation": position[0], "azimuth": position[1], "radius": rr},
                    "K": K,  # the prepared image's intrinsics (what a matcher-based estimator may use)
                }
            )
        return GeneratedViews(torch.stack(images), meta)

    # -- rendering ---------------------------------------------------------------------------------
    def _looked_at(self, bbox: Sequence[int], elevation: float, azimuth: float) -> tuple[float, float]:
        from gen2sm import geometry

        rect = geometry.look_at_rotation(bbox, self._renderer.K)
        el, az = geometry.rotation_to_viewpoint(rect @ geometry.viewpoint_to_rotation(elevation, azimuth))
        return float(el), float(az)

    def _prepared(self, elevation: float, azimuth: float, radius: float) -> tuple[torch.Tensor, tuple[float, float], list]:
        """Render from a camera position and prepare it exactly as :func:`load_view` prepares a query.

        Returns the ``(3, image_size, image_size)`` image, the looked-at viewpoint and the prepared
        image's pixel intrinsics (the looked-at camera's, scaled to ``image_size``) as nested lists.
        """
        from gen2sm import geometry
        from gen2sm.images import look_at_warp_and_camera, score_image

        render = self._renderer.render(elevation, azimuth, radius)
        self.renders += 1
        look = look_at_warp_and_camera(render.image, render.mask, render.K, size=self.image_size)
        el, az = geometry.rotation_to_viewpoint(look.rect @ torch.from_numpy(render.pose[:3, :3]))
        return score_image(look.warp, self.image_size), (float(el), float(az)), look.K.tolist()

    def _solve(
        self, elevation: float, azimuth: float, radius: float
    ) -> tuple[torch.Tensor, tuple[float, float], tuple[float, float], list]:
        """The prepared render whose looked-at viewpoint is ``(elevation, azimuth)``.

        Returns ``(image (3, S, S), achieved looked-at viewpoint, camera position viewpoint, K (3x3 lists))``.
        """
        target = _fold(elevation, azimuth)

        def offset(w: tuple[float, float]) -> tuple[float, float]:
            return w[0] - target[0], (w[1] - target[1] + 180.0) % 360.0 - 180.0

        def small(d: tuple[float, float], tol: float) -> bool:
            return abs(d[0]) < tol and abs(d[1]) * math.cos(math.radians(target[0])) < tol

        u = target
        for _ in range(6):  # cheap: predicted silhouette boxes, no rendering
            d = offset(self._looked_at(self._renderer.silhouette_bbox(*u, radius), *u))
            if small(d, 1e-2):
                break
            u = _fold(u[0] - d[0], u[1] - d[1])
        for attempt in range(3):  # check on the render itself
            image, w, K = self._prepared(*u, radius)
            d = offset(w)
            if small(d, self.tol) or attempt == 2:
                break
            u = _fold(u[0] - d[0], u[1] - d[1])
        return image, w, u, K

    def target_latent(self, elevation: float, azimuth: float, radius: float) -> torch.Tensor:
        """Cached clean target latent ``(3, res, res)`` float32 at a looked-at viewpoint."""
        e, a = _fold(float(elevation), float(azimuth))
        key = (round(e, 5), round(a, 5) % 360.0, round(float(radius), 5))
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        x = self.encode_target(self._solve(key[0], key[1], key[2])[0][None])[0].cpu()
        self._cache[key] = x
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return x

    def _targets(self, el: torch.Tensor, az: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        return torch.stack([self.target_latent(e, a, rr) for e, a, rr in zip(el.tolist(), az.tolist(), r.tolist())])


class _RenderTargets(torch.autograd.Function):
    """``x0*(elevation°, azimuth°, radius)`` with central-difference gradients."""

    @staticmethod
    def forward(ctx: Any, oracle: OracleBackbone, el: torch.Tensor, az: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        ctx.oracle = oracle
        ctx.save_for_backward(el.detach(), az.detach(), r.detach())
        return oracle._targets(el.detach().cpu(), az.detach().cpu(), r.detach().cpu())

    @staticmethod
    def backward(ctx: Any, grad_out: torch.Tensor) -> tuple[Any, ...]:
        oracle: OracleBackbone = ctx.oracle
        el, az, r = (x.cpu() for x in ctx.saved_tensors)
        g = grad_out.float().cpu()
        grads: list[torch.Tensor | None] = [None, None, None]
        steps = (oracle.fd_step, oracle.fd_step, oracle.fd_step_radius)
        for i, h in enumerate(steps):
            if not ctx.needs_input_grad[i + 1]:
                continue
            plus, minus = [el, az, r], [el, az, r]
            plus[i], minus[i] = plus[i] + h, minus[i] - h
            d = (oracle._targets(*plus) - oracle._targets(*minus)) / (2.0 * h)
            grads[i] = (g * d).flatten(1).sum(1).to(ctx.saved_tensors[i].dtype).to(ctx.saved_tensors[i].device)
        return (None, *grads)
