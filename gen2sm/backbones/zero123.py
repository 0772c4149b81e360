r"""Zero123, Zero123-XL and Stable Zero123 through diffusers/transformers components.

The model (``backbones.md`` §1, §3) is the Stable Diffusion 1 UNet with 8 input channels — the
noisy target latent, then the **unscaled** VAE posterior mode of the condition image
(``c_concat``) — whose cross-attention context is one 768-d token:
``projection(cat[CLIP image embedding, T])`` with ``projection = Linear(772 → 768)`` and the camera
embedding ``T``. It predicts :math:`\epsilon` under the scaled-linear schedule (0.00085 → 0.012, 1000
steps) at 256 px (a 32² latent).

Conventions implemented here, each pinned by a known-answer test:

* **CLIP input**: the tensor path of the original code — bicubic resize of the ``[-1, 1]`` image to
  the encoder's size (224) with ``align_corners=True`` and no antialiasing, then ``(x + 1) / 2`` and
  the CLIP mean/std; ``image_embeds`` (projected, not normalised) gets a token axis.
* **c_concat** = ``vae.encode(x).latent_dist.mode()`` (not scaled); the **target latent** =
  ``0.18215 * vae.encode(x).latent_dist.sample(generator)``.
* **camera embedding** (:func:`camera_embedding`), from gen2sm's delta condition → target in radians:
  Zero123 ``T = [-Δelevation, sin Δazimuth, cos Δazimuth, Δradius]`` (Δpolar = −Δelevation);
  Stable Zero123 replaces the last entry with the condition view's polar angle
  ``π/2 - elevation_condition``.
* **unconditional branch** = zero context (after the projection) and zero ``c_concat``; classifier-
  free guidance ``ε_u + s (ε_c - ε_u)``; the score uses the conditional prediction only (``s = 1``).
* **sampling**: DDIM 50 steps, timesteps 981…1, guidance 3.0, eta 1.0 (official), seeded; decoded
  ``clamp((x + 1) / 2, 0, 1)``.
* the noise schedule is **rebuilt from constants**; a folder whose scheduler config disagrees is
  refused (the diffusers conversion script can write ``beta 0.02..0.085``, ``backbones.md`` §2.2).

Loading (:meth:`Zero123Backbone.from_pretrained`) is per component from a local diffusers-format
folder — ``unet/`` (UNet2DConditionModel), ``vae/`` (AutoencoderKL), ``image_encoder/``
(CLIPVisionModelWithProjection) and the camera projection in either hub layout,
``cc_projection/`` (keys ``projection.*``, kxic/*) or ``clip_camera_projection/`` (keys ``proj.*``,
bennyguo/*, ashawkey/*), safetensors or ``.bin`` (read with ``weights_only=True``). A
``model_index.json`` is ignored: the community pipeline classes it names are not importable.

**Pixel-space pathway models** (gen2sm's own small model, :mod:`gen2sm.backbones.zero123_tiny`):
built with ``vae=None, image_encoder=None, projection=None`` and ``pathways`` (see
:mod:`gen2sm.backbones.pathways`), the same class runs a UNet whose "latent" is the image
``2 x - 1`` at ``unet.sample_size``, whose input is ``[x_t, condition image, ray maps]`` and whose
class label is the camera vector ``T``; its noise schedule and prediction type come from the folder's
scheduler config (v-prediction is converted to ε, ``ε = √ᾱ v + √(1-ᾱ) x_t``). The real models'
path is unchanged: no pathways, the rebuilt Zero123 schedule, ε-prediction.

**Other model families** (capabilities, ``backbones.md`` §4): the interface admits them without
changing the scores, which check :attr:`Capabilities.scores_arbitrary_pose`:

* *SV3D* (``pose_mode="orbit_sequence"``, 21 joint frames, EDM v-prediction at 576 px): a backbone
  would map a candidate to one frame of a synthetic orbit, convert v to ε (``to_epsilon``), and
  declare ``joint_views=21``; the two-side score would need placeholder frames for the other 20.
* *Zero123++ / SyncDreamer / Wonder3D* (``pose_mode="fixed_view_set"``, 6–16 joint views): a
  backbone publishes its fixed poses; scores would snap intermediate views to those slots or
  restrict candidates to them; Zero123++ also needs its seeded reference-attention noise.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from gen2sm.backbones.base import Capabilities, Condition, GeneratedViews, NovelViewBackbone
from gen2sm.backbones.pathways import RAY_FOV, check_pathways, input_channels, unet_input
from gen2sm.diffusion import BETA_END, BETA_START, NUM_TRAIN_TIMESTEPS, scaled_linear_alphas_cumprod

__all__ = [
    "Zero123Backbone",
    "camera_embedding",
    "clip_preprocess",
    "random_components",
    "SCALE_FACTOR",
    "CLIP_MEAN",
    "CLIP_STD",
    "FLAVORS",
    "PROJECTION_LAYOUTS",
]

SCALE_FACTOR = 0.18215
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
FLAVORS = ("zero123", "stable_zero123")
#: folder name -> key prefix of the camera projection in the two hub layouts
PROJECTION_LAYOUTS = {"cc_projection": "projection", "clip_camera_projection": "proj"}
LICENSES = {"zero123": "MIT (Zero-1-to-3 weights)", "stable_zero123": "sai-nc-community (non-commercial)"}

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


def clip_preprocess(x: torch.Tensor, size: int = 224) -> torch.Tensor:
    """The original Zero123 CLIP input: ``[-1, 1]`` images → normalised ``(B, 3, size, size)``.

    Bicubic resize with ``align_corners=True`` and no antialiasing (what kornia's resize does with
    ``antialias=False``), then ``(x + 1) / 2`` and the OpenAI CLIP mean/std. No centre crop.
    """
    x = F.interpolate(x, size=(size, size), mode="bicubic", align_corners=True)
    x = (x + 1.0) / 2.0
    mean = torch.tensor(CLIP_MEAN, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(CLIP_STD, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


class Zero123Backbone(NovelViewBackbone):
    """A Zero123-family model (see the module docstring for every convention).

    Build it with :meth:`from_pretrained` (a diffusers-format folder) or :meth:`from_components`.

    Args:
        unet: ``UNet2DConditionModel`` with 8 input and 4 output channels.
        vae: ``AutoencoderKL`` with 4 latent channels.
        image_encoder: ``CLIPVisionModelWithProjection``.
        projection: ``nn.Linear(projection_dim + 4, cross_attention_dim)``.
        flavor: ``"zero123"`` (Zero123, Zero123-XL) or ``"stable_zero123"``; it cannot be read
            from the weights.
        max_rows: rows per UNet call inside :meth:`predict_noise` (``None``: all at once).
        gradient_checkpointing: checkpoint the UNet blocks when gradients are needed (refinement).
        info: provenance recorded in :meth:`identity` (folder, EMA or not, ...).
    """

    def __init__(
        self,
        unet: Any,
        vae: Any,
        image_encoder: Any,
        projection: torch.nn.Linear,
        flavor: Flavor = "zero123",
        max_rows: int | None = None,
        gradient_checkpointing: bool = False,
        info: Mapping[str, Any] | None = None,
        pathways: Sequence[str] = (),
        scheduler_config: Mapping[str, Any] | None = None,
        ray_fov: float = RAY_FOV,
    ) -> None:
        super().__init__()
        if flavor not in FLAVORS:
            raise ValueError(f"flavor must be one of {FLAVORS}, got {flavor!r}")
        self.pathways = check_pathways(pathways)
        self.pixel = vae is None
        if self.pixel:
            if flavor != "zero123":
                raise ValueError("pixel-space pathway models use the zero123 camera vector; flavor must be 'zero123'")
            _check_pixel_components(unet, image_encoder, projection, self.pathways)
        else:
            if self.pathways:
                raise ValueError(f"camera pathways {list(self.pathways)} are only supported by pixel-space models (vae=None)")
            _check_components(unet, vae, image_encoder, projection)
        self.unet, self.vae, self.image_encoder, self.projection = unet, vae, image_encoder, projection
        self.flavor = flavor
        self.max_rows = max_rows
        self.ray_fov = float(ray_fov)
        self.info = dict(info or {})
        for m in (unet, vae, image_encoder, projection):
            if m is not None:
                m.requires_grad_(False)
                m.eval()
        if gradient_checkpointing:
            unet.enable_gradient_checkpointing()
        self.scheduler_config = None if scheduler_config is None else dict(scheduler_config)
        if self.scheduler_config is None:
            if self.pixel:
                raise ValueError("a pixel-space model needs its scheduler_config (the folder's scheduler/scheduler_config.json)")
            alphas, self.prediction_type = scaled_linear_alphas_cumprod(), "epsilon"
        else:
            from gen2sm.backbones.zero123_tiny import tiny_scheduler

            sched = tiny_scheduler(self.scheduler_config)
            alphas = sched.alphas_cumprod.to(torch.float64)
            self.prediction_type = str(sched.config.prediction_type)
            if self.prediction_type not in ("epsilon", "v_prediction"):
                raise ValueError(f"scheduler: prediction_type {self.prediction_type!r} is not supported (epsilon or v_prediction)")
        self.register_buffer("_alphas_cumprod", alphas, persistent=False)
        latent = int(unet.config.sample_size)
        channels = int(unet.config.out_channels) if self.pixel else 4
        self.capabilities = Capabilities(
            latent_shape=(channels, latent, latent),
            image_size=latent if self.pixel else latent * _vae_factor(vae),
            pose_signature="relative+condition_elevation" if flavor == "stable_zero123" or self.pixel else "relative",
            prediction_type=self.prediction_type,
            license=str(self.info.get("license", LICENSES[flavor])),
        )

    # -- construction ------------------------------------------------------------------------------
    @classmethod
    def from_components(cls, unet: Any, vae: Any, image_encoder: Any, projection: torch.nn.Linear, **kwargs: Any) -> Zero123Backbone:
        """Assemble from already built components (e.g. :func:`random_components`)."""
        return cls(unet, vae, image_encoder, projection, **kwargs)

    @classmethod
    def random(
        cls,
        size: str = "tiny",
        seed: int = 0,
        flavor: Flavor = "zero123",
        dtype: torch.dtype | str = torch.float32,
        device: torch.device | str = "cpu",
        **kwargs: Any,
    ) -> Zero123Backbone:
        """A randomly initialised model (:func:`random_components`): CPU smoke runs and timings."""
        dtype = _dtype(dtype)
        info = {"source": f"random:{size}:{seed}", "license": "n/a (random weights)"}
        return cls(*random_components(size, seed, dtype), flavor=flavor, info=info, **kwargs).to(_device(device))

    @classmethod
    def from_pretrained(
        cls,
        path: str | os.PathLike,
        flavor: Flavor = "zero123",
        dtype: torch.dtype | str = torch.float32,
        device: torch.device | str = "cpu",
        variant: str | None = None,
        **kwargs: Any,
    ) -> Zero123Backbone:
        """Load a diffusers-format Zero123 folder component by component (local files only).

        Args:
            path: the folder (``unet/``, ``vae/``, ``image_encoder/`` and ``cc_projection/`` or
                ``clip_camera_projection/``). A hub id is accepted only if a copy is cached.
            flavor: ``"zero123"`` or ``"stable_zero123"`` (must be given: weights do not tell).
            dtype: dtype of every component (e.g. ``torch.bfloat16`` on a GPU; names like
                ``"bf16"`` work too).
            device: device of every component; ``"auto"`` picks CUDA when available.
            variant: weight-file variant, e.g. ``"fp16"`` or ``"fp16_ema"``.
            **kwargs: ``max_rows``, ``gradient_checkpointing``.

        Raises:
            ValueError: missing folder or component, a scheduler that disagrees with the Zero123
                schedule, or shapes that do not fit together (the message names the component).
        """
        from gen2sm.backbones.zero123_io import load_zero123_components

        dtype = _dtype(dtype)
        unet, vae, image_encoder, projection, info = load_zero123_components(path, dtype=dtype, variant=variant)
        if vae is None:  # a pixel-space pathway model declares its pathways and schedule in the folder
            kwargs.setdefault("pathways", info.get("pathways", ()))
            kwargs.setdefault("scheduler_config", info.get("scheduler_config"))
            kwargs.setdefault("ray_fov", float(info.get("ray_fov", RAY_FOV)))
        model = cls(unet, vae, image_encoder, projection, flavor=flavor, info=info, **kwargs)
        return model.to(_device(device))

    def identity(self) -> dict[str, Any]:
        return {
            **super().identity(),
            "flavor": self.flavor,
            "source": str(self.info.get("source", "components")),
            "ema": self.info.get("ema"),
            "dtype": str(self.dtype).replace("torch.", ""),
            **({"pathways": list(self.pathways), "prediction_type": self.prediction_type} if self.pixel else {}),
        }

    # -- interface ---------------------------------------------------------------------------------
    @property
    def alphas_cumprod(self) -> torch.Tensor:
        return self._alphas_cumprod

    def _model_input(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (B, 3, H, W), got {tuple(images.shape)}")
        x = images.to(device=self.device, dtype=torch.float32)
        size = self.capabilities.image_size
        if x.shape[-2:] != (size, size):
            x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
        return (2.0 * x - 1.0).to(self.dtype)

    @torch.no_grad()
    def encode(self, images: torch.Tensor, meta: Sequence[Mapping[str, Any]] | None = None) -> Condition:
        """CLIP embedding ``clip`` ``(B, 1, D)`` and unscaled posterior mode ``concat`` ``(B, 4, h, w)``.

        Pixel-space models: ``concat`` is the image itself, ``2 x - 1`` at the model size, and no ``clip``.
        """
        x = self._model_input(images)
        if self.pixel:
            return Condition({"concat": x})
        pixel = clip_preprocess(x.float(), int(self.image_encoder.config.image_size)).to(self.dtype)
        clip = self.image_encoder(pixel_values=pixel).image_embeds[:, None, :]
        concat = self.vae.encode(x).latent_dist.mode()
        return Condition({"clip": clip, "concat": concat})

    @torch.no_grad()
    def encode_target(
        self,
        images: torch.Tensor,
        generator: torch.Generator | None = None,
        meta: Sequence[Mapping[str, Any]] | None = None,
    ) -> torch.Tensor:
        """``0.18215 *`` a posterior sample (seeded by ``generator``), float32 ``(B, 4, h, w)``."""
        x = self._model_input(images)
        if self.pixel:  # deterministic: the image is the latent
            return x.float()
        posterior = self.vae.encode(x).latent_dist
        sample = posterior.mean + posterior.std * _randn(posterior.mean.shape, generator, posterior.mean)
        return (SCALE_FACTOR * sample).float()

    def camera_embedding(
        self, d_elevation: torch.Tensor, d_azimuth: torch.Tensor, d_radius: torch.Tensor, cond_elevation: torch.Tensor | None = None
    ) -> torch.Tensor:
        """:func:`camera_embedding` with this model's flavor."""
        return camera_embedding(d_elevation, d_azimuth, d_radius, cond_elevation, self.flavor)

    def context(self, clip: torch.Tensor | None, embedding: torch.Tensor) -> torch.Tensor | None:
        """Cross-attention context ``projection(cat[clip, T])``, ``(B, 1, 768)``; ``None`` without CLIP."""
        if clip is None or self.projection is None:
            return None
        return self.projection(torch.cat([clip, embedding.to(clip.dtype)[:, None, :]], dim=-1))

    def _output(self, x_t: torch.Tensor, t: torch.Tensor, concat: torch.Tensor, context: torch.Tensor | None,
                embedding: torch.Tensor, unconditional: torch.Tensor | None = None,
                cond_elevation: torch.Tensor | None = None) -> torch.Tensor:
        """The UNet's raw output (ε or v, the model's prediction type) in the model dtype."""
        x_t = x_t.to(self.dtype)
        t = t.to(self.device)
        if self.pixel:
            inp, labels = unet_input(x_t, concat.to(self.dtype), embedding, self.pathways, self.ray_fov, unconditional,
                                     cond_elevation)
            return self.unet(inp, t, encoder_hidden_states=None, class_labels=labels).sample
        concat = concat.to(self.dtype)
        if unconditional is not None:
            keep = (~unconditional).to(self.dtype)
            concat = concat * keep.view(-1, 1, 1, 1)
            context = context * keep.view(-1, 1, 1)
        return self.unet(torch.cat([x_t, concat], dim=1), t, encoder_hidden_states=context).sample

    def _guided(self, x_t: torch.Tensor, t: torch.Tensor, concat: torch.Tensor, context: torch.Tensor | None,
                embedding: torch.Tensor, guidance: float, cond_elevation: torch.Tensor | None = None) -> torch.Tensor:
        """Conditional output (``guidance == 1``) or ``out_u + s (out_c - out_u)`` in one doubled batch.

        The unconditional branch has a zero context and a zero ``c_concat`` (pathway models: also
        zero ray maps and a zero class label).
        """
        if guidance == 1.0:
            return self._output(x_t, t, concat, context, embedding, None, cond_elevation)
        n = x_t.shape[0]
        uncond = torch.cat([torch.ones(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)]).to(self.device)
        both = self._output(
            torch.cat([x_t, x_t]),
            torch.cat([t, t]),
            torch.cat([concat, concat]),
            None if context is None else torch.cat([context, context]),
            torch.cat([embedding, embedding]),
            uncond,
            None if cond_elevation is None else torch.cat([cond_elevation, cond_elevation]),
        )
        out_u, out_c = both.chunk(2)
        return out_u + guidance * (out_c - out_u)

    def _cond_elevation(self, cond_elevation: torch.Tensor | None, n: int, sl: slice) -> torch.Tensor | None:
        """Rows ``sl`` of the condition elevations (radians) that a pathway model needs; checked."""
        if not self.pixel:
            return None
        if cond_elevation is None:
            raise ValueError(
                "this pathway model needs the absolute elevation of each condition view (cond_elevation, radians): "
                "its ray maps and warp are built in the true relative frame"
            )
        ce = torch.as_tensor(cond_elevation).float().reshape(-1).to(self.device)
        return ce.expand(n)[sl] if ce.numel() == 1 else ce[sl]

    def to_epsilon(self, output: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Noise from the model's output, float32: identity for ε, ``√ᾱ v + √(1-ᾱ) x_t`` for v."""
        if self.prediction_type == "epsilon":
            return output.float()
        ab = self.alphas_cumprod.to(output.device)[t.to(output.device)].float().view(-1, *([1] * (output.ndim - 1)))
        return ab.sqrt() * output.float() + (1.0 - ab).sqrt() * x_t.float()

    def predict_noise(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        cond: Condition,
        d_elevation: torch.Tensor,
        d_azimuth: torch.Tensor,
        d_radius: torch.Tensor,
        cond_elevation: torch.Tensor | None = None,
        guidance: float = 1.0,
    ) -> torch.Tensor:
        """Predicted noise, float32; differentiable in the deltas (the context path).

        ``guidance = 1`` (the score's setting) runs the conditional branch only; otherwise
        ``ε_u + guidance (ε_c - ε_u)`` with the zero unconditional branch.
        """
        emb = self.camera_embedding(d_elevation, d_azimuth, d_radius, cond_elevation).to(self.device)
        step = self.max_rows or x_t.shape[0]
        out = []
        clip = cond.tensors.get("clip")
        for i in range(0, x_t.shape[0], step):
            sl = slice(i, i + step)
            ctx = self.context(None if clip is None else clip[sl], emb[sl])
            raw = self._guided(x_t[sl], t[sl], cond["concat"][sl], ctx, emb[sl], guidance,
                               self._cond_elevation(cond_elevation, x_t.shape[0], sl))
            out.append(self.to_epsilon(raw, x_t[sl], t[sl]))
        return torch.cat(out, 0)

    def scheduler(self) -> Any:
        """A fresh DDIM scheduler with the Zero123 sampling settings (built from constants).

        Pathway models: the scheduler of their folder (:mod:`gen2sm.backbones.zero123_tiny`).
        """
        from diffusers import DDIMScheduler

        if self.scheduler_config is not None:
            from gen2sm.backbones.zero123_tiny import tiny_scheduler

            return tiny_scheduler(self.scheduler_config)

        return DDIMScheduler(
            num_train_timesteps=NUM_TRAIN_TIMESTEPS,
            beta_start=BETA_START,
            beta_end=BETA_END,
            beta_schedule="scaled_linear",
            clip_sample=False,
            set_alpha_to_one=False,
            steps_offset=1,
            prediction_type="epsilon",
            timestep_spacing="leading",
        )

    @torch.no_grad()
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
        """DDIM sampling with classifier-free guidance, decoded in chunks; images in [0, 1].

        Deterministic for a seeded ``generator`` (CPU generators work for any device).
        """
        n = len(cond)
        emb = self.camera_embedding(d_elevation, d_azimuth, d_radius, cond_elevation).to(self.device)
        images = []
        chunks = range(0, n, batch_size)
        for i in tqdm(chunks, desc="generate", disable=not progress, leave=False):
            sl = slice(i, min(i + batch_size, n))
            sched = self.scheduler()
            sched.set_timesteps(steps)
            clip = cond.tensors.get("clip")
            concat = cond["concat"][sl]
            ctx = self.context(None if clip is None else clip[sl], emb[sl])
            if initial_noise is not None:
                if initial_noise.shape != (n, *self.capabilities.latent_shape):
                    raise ValueError(f"initial_noise must have shape {(n, *self.capabilities.latent_shape)}, got {tuple(initial_noise.shape)}")
                latents = initial_noise[sl].to(device=self.device, dtype=self.dtype)
            else:
                latents = _randn((concat.shape[0], *self.capabilities.latent_shape), generator, concat).to(self.dtype)
            for t in sched.timesteps:
                tt = torch.full((latents.shape[0],), int(t), device=self.device, dtype=torch.long)
                out = self._guided(latents, tt, concat, ctx, emb[sl], guidance, self._cond_elevation(cond_elevation, n, sl))
                # At a zero-terminal-SNR step (ᾱ_t = 0, pathway models) DDIM's η-variance exceeds
                # 1 - ᾱ_prev and the step is NaN; that step is taken deterministically (η = 0).
                eta_t = 0.0 if float(self.alphas_cumprod[int(t)]) == 0.0 else eta
                noise = _randn(latents.shape, generator, latents.float()) if eta_t > 0 else None
                latents = sched.step(out.float(), int(t), latents.float(), eta=eta_t, variance_noise=noise).prev_sample
                latents = latents.to(self.dtype)
            decoded = latents if self.pixel else self.vae.decode(latents / SCALE_FACTOR).sample
            images.append(((decoded.float() + 1.0) / 2.0).clamp(0.0, 1.0).cpu())
        return GeneratedViews(torch.cat(images, 0), [{} for _ in range(n)])


def _randn(shape: Sequence[int], generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
    """Standard normal noise drawn on the generator's device, then moved (seeded on any device)."""
    gen_device = generator.device if generator is not None else like.device
    return torch.randn(tuple(shape), generator=generator, device=gen_device, dtype=torch.float32).to(
        device=like.device, dtype=like.dtype
    )


def _dtype(dtype: torch.dtype | str) -> torch.dtype:
    if isinstance(dtype, torch.dtype):
        return dtype
    names = {"float32": torch.float32, "fp32": torch.float32, "float16": torch.float16, "fp16": torch.float16,
             "bfloat16": torch.bfloat16, "bf16": torch.bfloat16}
    if str(dtype) not in names:
        raise ValueError(f"dtype must be one of {sorted(names)}, got {dtype!r}")
    return names[str(dtype)]


def _device(device: torch.device | str) -> torch.device:
    if str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def _vae_factor(vae: Any) -> int:
    return 2 ** (len(vae.config.block_out_channels) - 1)


def _check_components(unet: Any, vae: Any, image_encoder: Any, projection: torch.nn.Linear) -> None:
    """Raise a ValueError naming the component whose shape does not fit the others."""
    uc = unet.config
    if uc.in_channels != 8 or uc.out_channels != 4:
        raise ValueError(f"unet: Zero123 needs 8 input and 4 output channels, got {uc.in_channels} and {uc.out_channels}")
    if vae.config.latent_channels != 4:
        raise ValueError(f"vae: Zero123 needs 4 latent channels, got {vae.config.latent_channels}")
    factor = getattr(vae.config, "scaling_factor", SCALE_FACTOR)
    if abs(float(factor) - SCALE_FACTOR) > 1e-6:
        raise ValueError(f"vae: scaling_factor is {factor}, Zero123 uses {SCALE_FACTOR}")
    if not isinstance(projection, torch.nn.Linear):
        raise ValueError(f"projection must be an nn.Linear, got {type(projection).__name__}")
    clip_dim = int(image_encoder.config.projection_dim)
    if projection.in_features != clip_dim + 4:
        raise ValueError(
            f"camera projection: in_features {projection.in_features} != image_encoder projection_dim {clip_dim} + 4"
        )
    cross = uc.cross_attention_dim
    cross = cross[0] if isinstance(cross, (list, tuple)) else cross
    if projection.out_features != cross:
        raise ValueError(f"camera projection: out_features {projection.out_features} != unet cross_attention_dim {cross}")


def _check_pixel_components(unet: Any, image_encoder: Any, projection: Any, pathways: Sequence[str]) -> None:
    """Shape checks of a pixel-space pathway model (no VAE, no CLIP)."""
    if image_encoder is not None or projection is not None:
        raise ValueError("a pixel-space pathway model (vae=None) has no image_encoder and no camera projection")
    uc = unet.config
    want = input_channels(int(uc.out_channels), pathways)
    if uc.in_channels != want:
        raise ValueError(
            f"unet: a pixel-space model with pathways {list(pathways)} needs {want} input channels "
            f"(x_t {uc.out_channels} + condition {uc.out_channels}{' + rays 6' if 'camera_rays' in pathways else ''}"
            f"{' + warp 4' if 'camera_warp' in pathways else ''}), got {uc.in_channels}"
        )
    film = getattr(uc, "class_embed_type", None) == "projection" and getattr(uc, "projection_class_embeddings_input_dim", None) == 4
    if ("camera_film" in pathways) != film:
        raise ValueError(
            "unet: the 'camera_film' pathway needs class_embed_type='projection' with "
            "projection_class_embeddings_input_dim=4, and only with that pathway"
        )


def random_components(size: str = "tiny", seed: int = 0, dtype: torch.dtype = torch.float32) -> tuple[Any, Any, Any, torch.nn.Linear]:
    """Randomly initialised Zero123 components: ``"tiny"`` (tests, CPU benchmarks) or ``"real"``.

    ``"tiny"`` keeps every interface shape of the real model (8-channel UNet at a 32² latent, an
    8×-downsampling VAE at 256 px, a CLIP tower at 224 px with a 768-d projection, Linear(772, 768))
    with about 0.5 M parameters; ``"real"`` is the Zero123 architecture (859.5 M-parameter UNet,
    ``backbones.md`` §2.2), with the real cost — for timings, never for results.

    Returns:
        ``(unet, vae, image_encoder, projection)``, seeded, in ``dtype``.
    """
    from diffusers import AutoencoderKL, UNet2DConditionModel
    from transformers import CLIPVisionConfig, CLIPVisionModelWithProjection

    if size not in ("tiny", "real"):
        raise ValueError(f"size must be 'tiny' or 'real', got {size!r}")
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        if size == "tiny":
            unet = UNet2DConditionModel(
                sample_size=32, in_channels=8, out_channels=4, layers_per_block=1, block_out_channels=(16, 32),
                down_block_types=("CrossAttnDownBlock2D", "DownBlock2D"), up_block_types=("UpBlock2D", "CrossAttnUpBlock2D"),
                cross_attention_dim=768, attention_head_dim=4, norm_num_groups=8,
            )
            vae = AutoencoderKL(
                in_channels=3, out_channels=3, latent_channels=4, block_out_channels=(8, 16, 16, 16), layers_per_block=1,
                down_block_types=("DownEncoderBlock2D",) * 4, up_block_types=("UpDecoderBlock2D",) * 4,
                norm_num_groups=4, sample_size=256, scaling_factor=SCALE_FACTOR,
            )
            clip_cfg = CLIPVisionConfig(hidden_size=32, intermediate_size=37, projection_dim=768, num_hidden_layers=2,
                                        num_attention_heads=4, image_size=224, patch_size=32)
        else:
            unet = UNet2DConditionModel(
                sample_size=32, in_channels=8, out_channels=4, layers_per_block=2, block_out_channels=(320, 640, 1280, 1280),
                down_block_types=("CrossAttnDownBlock2D",) * 3 + ("DownBlock2D",),
                up_block_types=("UpBlock2D",) + ("CrossAttnUpBlock2D",) * 3,
                cross_attention_dim=768, attention_head_dim=8, use_linear_projection=False,
            )
            vae = AutoencoderKL(
                in_channels=3, out_channels=3, latent_channels=4, block_out_channels=(128, 256, 512, 512), layers_per_block=2,
                down_block_types=("DownEncoderBlock2D",) * 4, up_block_types=("UpDecoderBlock2D",) * 4,
                sample_size=256, scaling_factor=SCALE_FACTOR,
            )
            clip_cfg = CLIPVisionConfig(hidden_size=1024, intermediate_size=4096, projection_dim=768, num_hidden_layers=24,
                                        num_attention_heads=16, image_size=224, patch_size=14, hidden_act="quick_gelu")
        image_encoder = CLIPVisionModelWithProjection(clip_cfg)
        projection = torch.nn.Linear(clip_cfg.projection_dim + 4, 768)
        with torch.no_grad():  # the official identity initialisation, plus a little noise to make T matter
            projection.weight.zero_()
            projection.weight[:, :768].copy_(torch.eye(768))
            projection.weight[:, 768:].normal_(0.0, 0.5)
            projection.bias.zero_()
    if dtype != torch.float32:
        for m in (unet, vae, image_encoder, projection):
            m.to(dtype)
    return unet, vae, image_encoder, projection

