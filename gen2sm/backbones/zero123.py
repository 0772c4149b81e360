r"""Zero123, Zero123-XL and Stable Zero123 through diffusers/transformers components.

The model is the Stable Diffusion 1 UNet with 8 input channels — the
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
  refused (the diffusers conversion script can write ``beta 0.02..0.085``).

Loading (:meth:`Zero123Backbone.from_pretrained`) is per component from a local diffusers-format
folder — ``unet/`` (UNet2DConditionModel), ``vae/`` (AutoencoderKL), ``image_encoder/``
(CLIPVisionModelWithProjection) and the camera projection in either hub layout,
``cc_projection/`` (keys ``projection.*``, kxic/*) or ``clip_camera_projection/`` (keys ``proj.*``,
bennyguo/*, ashawkey/*), safetensors or ``.bin`` (read with ``weights_only=True``). A
``model_index.json`` is ignored: the community pipeline classes it names are not importable.

**Speed** (:class:`Zero123Backbone`'s ``single_token_attention``, ``share_prefix``, ``channels_last``,
``compile``): exact savings in the UNet forward — every cross-attention over the one context token
is a bias, and the camera-independent prefix of rows that share ``(x_t, t, c_concat)`` is computed
once (:mod:`gen2sm.backbones.unet_savings`) — and the GPU options; with the defaults on a CPU the
UNet call is diffusers' own, bit for bit. Rows per call for a memory budget:
:func:`gen2sm.backbones.memory.rows_for_budget`.

gen2sm's own **pixel-space** models are a class of their own, :class:`gen2sm.backbones.pixel.PixelBackbone`;
both run their UNet through the shared guidance and DDIM loop of :mod:`gen2sm.backbones.sampling`.
Folder layouts, constants and component checks live in :mod:`gen2sm.backbones.zero123_io`.

**Other model families** (:class:`~gen2sm.backbones.base.Capabilities`): the interface admits them without
changing the scores, which check :attr:`Capabilities.scores_arbitrary_pose`:

* *SV3D* (``pose_mode="orbit_sequence"``, 21 joint frames, EDM v-prediction at 576 px): a backbone
  would map a candidate to one frame of a synthetic orbit, convert v to ε (``to_epsilon``), and
  declare ``joint_views=21``; the two-side score would need placeholder frames for the other 20.
* *Zero123++ / SyncDreamer / Wonder3D* (``pose_mode="fixed_view_set"``, 6–16 joint views): a
  backbone publishes its fixed poses; scores would snap intermediate views to those slots or
  restrict candidates to them; Zero123++ also needs its seeded reference-attention noise.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F

from gen2sm.backbones.base import Capabilities, Condition, resolve_device, resolve_dtype
from gen2sm.backbones.camera import FLAVORS, Flavor, camera_embedding
from gen2sm.backbones.sampling import UNetBackbone, guided_output, randn
from gen2sm.backbones.unet_savings import check_supported, dedupe_rows, unet_forward
from gen2sm.backbones.zero123_io import (
    CLIP_MEAN,
    CLIP_STD,
    LICENSES,
    PROJECTION_LAYOUTS,
    SCALE_FACTOR,
    check_components,
    is_pixel_folder,
    load_zero123_components,
    vae_factor,
)
from gen2sm.diffusion import ddim_scheduler, scaled_linear_alphas_cumprod, to_epsilon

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
    "COMPILE_KEYS",
    "COMPILE_MODES",
]

#: the keys a backbone's ``compile`` dict may set: ``torch.compile``'s keyword arguments, and gen2sm's
#: ``grad`` (compile the calls that need gradients too; default ``False``: they run eager, see
#: :class:`Zero123Backbone`)
COMPILE_KEYS = ("mode", "fullgraph", "dynamic", "backend", "options", "grad")
#: the ``torch.compile`` modes (``"reduce-overhead"`` adds CUDA graphs: see :class:`Zero123Backbone`)
COMPILE_MODES = (None, "default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")


def _plain_unet(unet: Any, sample: torch.Tensor, t: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
    """The diffusers UNet call, as a function (what ``compile`` compiles on the path without savings)."""
    return unet(sample, t, encoder_hidden_states=context).sample


def _compile_options(compile: bool | Mapping[str, Any]) -> dict[str, Any] | None:
    """``compile`` → the ``torch.compile`` keyword arguments, or ``None`` (off)."""
    if compile is False or compile is None:
        return None
    if compile is True:
        return {}
    if not isinstance(compile, Mapping):
        raise ValueError(f"compile must be a bool or a dict of torch.compile options {COMPILE_KEYS}, got {compile!r}")
    bad = sorted(set(compile) - set(COMPILE_KEYS))
    if bad:
        raise ValueError(f"compile options {bad} are not torch.compile options gen2sm passes on; use some of {COMPILE_KEYS}")
    if compile.get("mode") not in COMPILE_MODES:
        raise ValueError(f"compile mode must be one of {COMPILE_MODES}, got {compile.get('mode')!r}")
    if not isinstance(compile.get("grad", False), bool):
        raise ValueError(f"compile grad must be True or False, got {compile['grad']!r}")
    return dict(compile)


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


class Zero123Backbone(UNetBackbone):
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
        single_token_attention: compute every cross-attention as the bias it is over Zero123's one
            context token (:mod:`gen2sm.backbones.unet_savings`, (a)): ``True``, ``False`` or
            ``"auto"`` (the default: on when the model is on CUDA, off on a CPU, where it does not pay).
        share_prefix: compute the camera-independent prefix of the UNet once per unique
            ``(x_t, t, c_concat)`` of a call (:mod:`gen2sm.backbones.unet_savings`, (b); exact
            deduplication, or the ``groups`` of :meth:`predict_noise`). Default off.
        channels_last: the UNet's weights and inputs in ``torch.channels_last`` memory format (a GPU
            speed-up for convolutions; default off).
        compile: ``torch.compile`` the UNet call: ``True`` (torch's defaults) or a dict of
            :data:`COMPILE_KEYS` (e.g. ``{"mode": "max-autotune"}``). ``mode="reduce-overhead"``
            also records CUDA graphs: they apply because the score sends fixed chunk shapes
            (``chunk_rows`` / ``grad_chunk_rows`` rows, one graph per distinct shape; a last, smaller
            chunk records one more). Compilation happens at the first call of each shape (minutes
            for the real UNet). Calls that need gradients (refinement) run eager unless the dict
            says ``"grad": True``: inductor's gradient of the compiled UNet with respect to the
            context is not exact on every platform (the eager and aot_eager backends are;
            ``tests/backbones/test_unet_savings.py``), so compiled gradients must be checked on the
            GPU first (``benchmarks/gpu_timing.py`` records that check). Default off.

    With the defaults on a CPU the UNet is called exactly as diffusers' ``unet(...)`` (bit-identical
    results); any saving routes through :func:`gen2sm.backbones.unet_savings.unet_forward`, equal
    within float rounding (``1e-5`` relative in the tests). Attention runs through diffusers'
    default processor ``AttnProcessor2_0``, i.e. ``torch.nn.functional.scaled_dot_product_attention``
    (flash / memory-efficient kernels on CUDA). In bfloat16 the UNet runs in bf16 and
    :meth:`predict_noise` returns float32 (:func:`gen2sm.diffusion.to_epsilon`); the scores' residual
    and its square are float32 (``pred.float() - eps.float()`` and
    :func:`gen2sm.scores.denoising.mse_row_loss`).
    """

    #: the latent is a VAE latent, not the image
    pixel = False
    #: Zero123 predicts the noise
    prediction_type = "epsilon"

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
        single_token_attention: bool | str = "auto",
        share_prefix: bool = False,
        channels_last: bool = False,
        compile: bool | Mapping[str, Any] = False,
    ) -> None:
        super().__init__()
        if flavor not in FLAVORS:
            raise ValueError(f"flavor must be one of {FLAVORS}, got {flavor!r}")
        check_components(unet, vae, image_encoder, projection)
        self.unet, self.vae, self.image_encoder, self.projection = unet, vae, image_encoder, projection
        self.flavor = flavor
        self.max_rows = max_rows
        self.info = dict(info or {})
        for m in (unet, vae, image_encoder, projection):
            m.requires_grad_(False)
            m.eval()
        if gradient_checkpointing:
            unet.enable_gradient_checkpointing()
        self.register_buffer("_alphas_cumprod", scaled_linear_alphas_cumprod(), persistent=False)
        latent = int(unet.config.sample_size)
        self.capabilities = Capabilities(
            latent_shape=(4, latent, latent),
            image_size=latent * vae_factor(vae),
            pose_signature="relative+condition_elevation" if flavor == "stable_zero123" else "relative",
            prediction_type=self.prediction_type,
            license=str(self.info.get("license", LICENSES[flavor])),
        )
        self.configure(single_token_attention=single_token_attention, share_prefix=share_prefix,
                       channels_last=channels_last, compile=compile)

    # -- UNet savings and the GPU path ---------------------------------------------------------------
    def configure(
        self,
        *,
        single_token_attention: bool | str | None = None,
        share_prefix: bool | None = None,
        channels_last: bool | None = None,
        compile: bool | Mapping[str, Any] | None = None,
    ) -> Zero123Backbone:
        """Set the UNet options of the constructor (``None``: keep the current value); returns ``self``.

        Raises:
            ValueError: a value of the wrong kind, or a saving the UNet's layout does not allow
                (:func:`gen2sm.backbones.unet_savings.check_supported`).
        """
        cur = getattr(self, "_unet_options", {"single_token_attention": "auto", "share_prefix": False,
                                               "channels_last": False, "compile": False})
        opts = dict(cur)
        for k, v in (("single_token_attention", single_token_attention), ("share_prefix", share_prefix),
                     ("channels_last", channels_last), ("compile", compile)):
            if v is not None:
                opts[k] = v
        single = opts["single_token_attention"]
        if single not in (True, False, "auto"):
            raise ValueError(f"single_token_attention must be True, False or 'auto', got {single!r}")
        for k in ("share_prefix", "channels_last"):
            if not isinstance(opts[k], bool):
                raise ValueError(f"{k} must be True or False, got {opts[k]!r}")
        compile_opts = _compile_options(opts["compile"])
        if single is True or opts["share_prefix"]:
            check_supported(self.unet, single_token=single is True, share_prefix=opts["share_prefix"])
        try:
            check_supported(self.unet, single_token=True)
            auto_ok = True
        except ValueError:
            auto_ok = False
        if opts["channels_last"] != cur["channels_last"]:
            self.unet.to(memory_format=torch.channels_last if opts["channels_last"] else torch.contiguous_format)
        self._unet_options = opts
        self._single_auto_ok = auto_ok
        self._compile_opts = compile_opts
        self._compiled: dict[str, Any] = {}
        return self

    @property
    def unet_options(self) -> dict[str, Any]:
        """The UNet options as given (``single_token_attention`` may be ``"auto"``); see :meth:`savings`."""
        return dict(self._unet_options)

    def savings(self) -> dict[str, bool]:
        """The savings in effect now: ``single_token_attention`` (``"auto"`` resolved for the current
        device), ``share_prefix``, ``channels_last``, ``compile``."""
        single = self._unet_options["single_token_attention"]
        if single == "auto":
            single = self._single_auto_ok and self.device.type == "cuda"
        return {"single_token_attention": bool(single), "share_prefix": self._unet_options["share_prefix"],
                "channels_last": self._unet_options["channels_last"], "compile": self._compile_opts is not None}

    def _unet_fn(self, kind: str, grad: bool = False) -> Any:
        """The UNet function of a path (``"plain"`` or ``"savings"``), compiled on first use when asked
        (a call that needs gradients runs eager unless ``compile`` says ``"grad": True``)."""
        fn = _plain_unet if kind == "plain" else unet_forward
        opts = self._compile_opts
        if opts is None or (grad and not opts.get("grad", False)):
            return fn
        if kind not in self._compiled:
            self._compiled[kind] = torch.compile(fn, **{k: v for k, v in opts.items() if k != "grad"})
        return self._compiled[kind]

    def _unet_call(self, sample: torch.Tensor, t: torch.Tensor, context: torch.Tensor, groups: torch.Tensor | None,
                   unconditional: torch.Tensor | None, on: Mapping[str, bool]) -> torch.Tensor:
        """The UNet output ``(B, 4, h, w)`` with the savings ``on`` (:meth:`savings`)."""
        if on["channels_last"]:
            sample = sample.contiguous(memory_format=torch.channels_last)
        grad = torch.is_grad_enabled() and (context.requires_grad or sample.requires_grad)
        if on["single_token_attention"] or on["share_prefix"]:
            share = None
            if on["share_prefix"]:
                if groups is not None:
                    groups = groups.to(sample.device)
                    if unconditional is not None:  # the guidance branches never share (c_concat differs)
                        groups = groups * 2 + unconditional.to(device=sample.device, dtype=torch.int64)
                share = dedupe_rows(sample, t, groups)
            out = self._unet_fn("savings", grad)(self.unet, sample, t, context, single_token=on["single_token_attention"],
                                                 share=share, check=False)
        else:
            out = self._unet_fn("plain", grad)(self.unet, sample, t, context)
        if self._compile_opts is not None and self._compile_opts.get("mode") == "reduce-overhead":
            out = out.clone()  # a CUDA graph's output is overwritten by its next replay (predict_noise keeps several chunks)
        return out.contiguous() if on["channels_last"] else out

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
        dtype = resolve_dtype(dtype)
        info = {"source": f"random:{size}:{seed}", "license": "n/a (random weights)"}
        return cls(*random_components(size, seed, dtype), flavor=flavor, info=info, **kwargs).to(resolve_device(device))

    @classmethod
    def from_pretrained(
        cls,
        path: str | os.PathLike,
        flavor: Flavor = "zero123",
        dtype: torch.dtype | str = torch.float32,
        device: torch.device | str = "auto",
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
            device: device of every component; ``"auto"`` (the default) picks CUDA when available.
            variant: weight-file variant, e.g. ``"fp16"`` or ``"fp16_ema"``.
            **kwargs: ``max_rows``, ``gradient_checkpointing`` and the UNet options
                (``single_token_attention``, ``share_prefix``, ``channels_last``, ``compile``).

        Raises:
            ValueError: missing folder or component, a scheduler that disagrees with the Zero123
                schedule, or shapes that do not fit together (the message names the component).
        """
        if is_pixel_folder(path):
            raise ValueError(
                f"'{path}' holds a pixel-space model of gen2sm's own (its gen2sm.json says so): load it with "
                "gen2sm.backbones.pixel.PixelBackbone.from_pretrained, or gen2sm.backbones.auto.load_backbone for either kind"
            )
        dtype = resolve_dtype(dtype)
        unet, vae, image_encoder, projection, info = load_zero123_components(path, dtype=dtype, variant=variant)
        model = cls(unet, vae, image_encoder, projection, flavor=flavor, info=info, **kwargs)
        return model.to(resolve_device(device))

    def identity(self) -> dict[str, Any]:
        return {
            **super().identity(),
            "flavor": self.flavor,
            "source": str(self.info.get("source", "components")),
            "ema": self.info.get("ema"),
            "dtype": str(self.dtype).replace("torch.", ""),
        }

    # -- interface ---------------------------------------------------------------------------------
    @torch.no_grad()
    def encode(self, images: torch.Tensor, meta: Sequence[Mapping[str, Any]] | None = None) -> Condition:
        """CLIP embedding ``clip`` ``(B, 1, D)`` and unscaled posterior mode ``concat`` ``(B, 4, h, w)``."""
        x = self._model_input(images)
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
        posterior = self.vae.encode(x).latent_dist
        mean = posterior.mean
        sample = mean + posterior.std * randn(mean.shape, generator, mean.device, mean.dtype)
        return (SCALE_FACTOR * sample).float()

    def camera_embedding(
        self, d_elevation: torch.Tensor, d_azimuth: torch.Tensor, d_radius: torch.Tensor, cond_elevation: torch.Tensor | None = None
    ) -> torch.Tensor:
        """:func:`camera_embedding` with this model's flavor."""
        return camera_embedding(d_elevation, d_azimuth, d_radius, cond_elevation, self.flavor)

    def context(self, clip: torch.Tensor, embedding: torch.Tensor) -> torch.Tensor:
        """Cross-attention context ``projection(cat[clip, T])``, ``(B, 1, 768)``."""
        return self.projection(torch.cat([clip, embedding.to(clip.dtype)[:, None, :]], dim=-1))

    def _output(self, x_t: torch.Tensor, t: torch.Tensor, inputs: Mapping[str, Any], unconditional: torch.Tensor | None) -> torch.Tensor:
        """The UNet's raw output (ε) in the model dtype; ``inputs``: ``concat`` and ``context`` rows.

        The unconditional rows get a zero context (after the projection) and a zero ``c_concat``.
        """
        x_t = x_t.to(self.dtype)
        concat, context = inputs["concat"].to(self.dtype), inputs["context"]
        if unconditional is not None:
            keep = (~unconditional).to(self.dtype)
            concat = concat * keep.view(-1, 1, 1, 1)
            context = context * keep.view(-1, 1, 1)
        on = self.savings()
        if not any(on.values()):  # the defaults on a CPU: diffusers' own call, bit for bit
            return self.unet(torch.cat([x_t, concat], dim=1), t.to(self.device), encoder_hidden_states=context).sample
        return self._unet_call(torch.cat([x_t, concat], dim=1), t.to(self.device), context, inputs.get("groups"), unconditional, on)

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
        *,
        groups: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Predicted noise ``(B, 4, h, w)`` float32; differentiable in the deltas (:meth:`UNetBackbone.predict_noise`).

        Args:
            groups: optional ``(B,)`` int64: rows with the same value have the same ``x_t``, ``t``
                and condition ``concat`` (e.g. one target, condition and noise sample scored at
                several candidate viewpoints). With ``share_prefix`` they share the UNet's
                camera-independent prefix without searching for duplicates (verified: a wrong
                index raises ``ValueError``); ignored otherwise. ``None``: found by exact comparison.
        """
        if groups is None:
            return super().predict_noise(x_t, t, cond, d_elevation, d_azimuth, d_radius, cond_elevation, guidance)
        n = x_t.shape[0]
        if tuple(groups.shape) != (n,) or groups.dtype not in (torch.int64, torch.int32):
            raise ValueError(f"groups must be an int64 tensor of shape ({n},), got {groups.dtype} {tuple(groups.shape)}")
        rows = self._rows(cond, n, d_elevation, d_azimuth, d_radius, cond_elevation)
        step = self.max_rows or n
        out = []
        for i in range(0, n, step):
            sl = slice(i, i + step)
            raw = guided_output(self._output, x_t[sl], t[sl], {**rows(sl), "groups": groups[sl].to(torch.int64)}, guidance)
            out.append(to_epsilon(raw, x_t[sl], t[sl], self.alphas_cumprod, self.prediction_type))
        return torch.cat(out, 0)

    def _rows(self, cond: Condition, n: int, d_elevation: torch.Tensor, d_azimuth: torch.Tensor, d_radius: torch.Tensor,
              cond_elevation: torch.Tensor | None):
        """``concat`` and the context ``projection(cat[clip, T])`` of rows; differentiable in the deltas (through ``T``)."""
        emb = self.camera_embedding(d_elevation, d_azimuth, d_radius, cond_elevation).to(self.device)
        return lambda sl: {"concat": cond["concat"][sl], "context": self.context(cond["clip"][sl], emb[sl])}

    def _decode(self, latents: torch.Tensor) -> torch.Tensor:
        """The VAE decoder of the unscaled latents."""
        return self.vae.decode(latents / SCALE_FACTOR).sample

    def scheduler(self) -> Any:
        """A fresh DDIM scheduler with the Zero123 sampling settings (:data:`gen2sm.diffusion.ZERO123_DDIM_CONFIG`)."""
        return ddim_scheduler()


def random_components(size: str = "tiny", seed: int = 0, dtype: torch.dtype = torch.float32) -> tuple[Any, Any, Any, torch.nn.Linear]:
    """Randomly initialised Zero123 components: ``"tiny"`` (tests, CPU benchmarks) or ``"real"``.

    ``"tiny"`` keeps every interface shape of the real model (8-channel UNet at a 32² latent, an
    8×-downsampling VAE at 256 px, a CLIP tower at 224 px with a 768-d projection, Linear(772, 768))
    with about 0.5 M parameters; ``"real"`` is the Zero123 architecture (859.5 M-parameter UNet,
    the published UNet config), with the real cost — for timings, never for results.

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

