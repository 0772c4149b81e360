r"""``generator=zero123plus``: Zero123++ (v1.1, v1.2) — six views of the reference at fixed viewpoints.

gen2sm runs Zero123++ with its **own** pipeline over diffusers' and transformers' stock components
(the published pipeline is a ``custom_pipeline`` that cannot be imported from a local folder):
``UNet2DConditionModel`` with a reference-attention processor of gen2sm's (:class:`ReferenceAttnProcessor`),
``AutoencoderKL``, ``CLIPTextModel`` + ``CLIPTokenizer``, ``CLIPVisionModelWithProjection``, the PIL
``CLIPImageProcessor`` (:func:`clip_image_processor`) and ``EulerAncestralDiscreteScheduler``.
Sources: [Z1] SUDO-AI-3D/zero123plus @7d0315c (README, ``diffusers-support/pipeline.py``,
``gradio_app.py``; ``#N`` is its issue SUDO-AI-3D/zero123plus#N), [Z2]/[Z3] the v1.1/v1.2 Hub
folders, [Z5] TencentARC/InstantMesh's Zero123++ training code.

Conventions (each pinned by a known-answer test in ``tests/generators/test_zero123plus.py``):

* **input** ([Z1] ``to_rgb_image``, README): the reference :class:`~gen2sm.images.View` (``image`` on
  white, ``mask``) is composited on **grey 127** with its mask, as [Z1] pastes an RGBA input on grey
  127 (:func:`composite_on_grey`); the square image is quantised to 8 bits and resized once, straight to
  each feature extractor's size (the README asks for square inputs ≥ 320 px; ``feature_extractor_vae``
  resizes any input to 512 anyway).
* **condition latent** ([Z1] ``encode_condition_image``, #66): ``vae.encode(fe_vae(img)).latent_dist.sample()``,
  **not** multiplied by the VAE scaling factor, where fe_vae is ``feature_extractor_vae`` (bilinear
  resize to 512, ``(x − 0.5) / 0.8``, :func:`vae_normalise`, [Z2]/[Z3] preprocessor config). The
  unconditional reference is the VAE sample of the **all-zero normalised** image (mid-grey) [Z1].
* **global conditioning** ([Z1] ``__call__``): ``text_encoder("")`` hidden states ``(1, 77, D)`` plus
  ``ramping_coefficients[77, 1] ⊙`` the CLIP ``image_embeds`` ``(1, 1, D)`` (:func:`ramp_conditioning`;
  the 77 coefficients are read from ``model_index.json``, different per version [Z2][Z3]); the
  unconditional branch is ``text_encoder("")`` only, without the image term (StableDiffusionPipeline's
  empty negative prompt).
* **reference attention** ([Z1] ``RefOnlyNoisedUNet``, ``ReferenceOnlyAttnProc``): on every UNet call
  the condition latent is noised at the **same** step as the target, ``(x + σ ε) / √(σ² + 1)`` (what
  ``add_noise`` then ``scale_model_input`` of the Euler scheduler compute, ``= √ᾱ x + √(1−ᾱ) ε``), a
  first UNet pass over it (same t, same prompt embeds) stores the input of every self-attention
  (``attn1``) layer, and the main pass appends those tokens to its own keys/values along the sequence
  axis (queries stay the target's); cross-attention (``attn2``) is unchanged, the reference pass's
  output discarded. **Deviation from [Z1]**: [Z1] draws the reference noise (and the condition's VAE
  sample) from the global RNG (``torch.randn_like``); gen2sm draws every random number from the
  pipeline's own seeded ``torch.Generator`` (on the CPU, then moved), so a run is reproducible on its own.
* **target latent space** ([Z1] ``scale_latents``/``unscale_latents``/``unscale_image``, #66, #86):
  ``z = (0.18215 · z_vae − 0.22) · 0.75`` (:func:`scale_latents`); decoding inverts it
  (:func:`unscale_latents`), multiplies the VAE output by ``1.6`` (:func:`unscale_image`) and maps
  ``[-1, 1]`` to ``[0, 1]``, clamped (:func:`to_unit`, diffusers' ``VaeImageProcessor.postprocess``).
* **sampler** ([Z1] README, ``__call__`` defaults): ``EulerAncestralDiscreteScheduler`` from the folder's
  ``scheduler/`` config (linear betas 0.00085–0.012, ``v_prediction``, [Z3]) with the README's override
  ``timestep_spacing="trailing"``; classifier-free guidance ``u + s (c − u)`` on the batch
  ``[uncond, cond]`` with ``s = 4.0``; 28 steps; initial latent ``randn · init_noise_sigma``.
* **output** ([Z1] ``__call__`` ``width=640, height=960``, ``gradio_app.py`` crop order; [Z5] rearrange):
  one image of **3 rows × 2 columns** of tiles (``320`` px at the real size), split **row-major**
  into views 0–5 (:func:`split_tiles`), grey background.
* **viewpoints** ([Z1] README, #8, #68, #73; :func:`gen2sm.generators.layouts.zero123plus_viewpoints`):
  azimuths 30, 90, …, 330° relative to the input, absolute elevations 30/−20 (v1.1) or 20/−10 (v1.2);
  field of view 49.13° = 2·atan(16/35) (v1.1, #68) or 30° (v1.2, README). The reference's elevation
  is **not** an input of the model (it infers it, #8), but the views' elevations are absolute, as the
  two-side score needs them.
* **framing**: each tile is matted against grey 127 and framed like a query
  (:func:`gen2sm.generators.base.frame_views` with the version's pinhole camera), its declared viewpoint
  turned by the framing's look-at rotation; ``meta`` is :func:`~gen2sm.generators.base.declared_meta`.

Licence: the weights are CC-BY-NC-4.0 ([Z1] README; the v1.1 Hub card says ``openrail``, so both
versions are treated as non-commercial); the code is Apache-2.0.

Precision: latents, noise, the scheduler, guidance and the ramp arithmetic are float32; each component
runs in the ``dtype`` it was built or loaded with (given explicitly to every one of them), inputs cast
to it explicitly and outputs back to float32. A float16 SD VAE can overflow (its config sets
``force_upcast``): prefer ``float32`` or ``bfloat16``.
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gen2sm._checks import check_elevation, check_positive_int
from gen2sm.backbones.zero123_io import CLIP_MEAN, CLIP_STD  # fe_clip's ([Z2]/[Z3] preprocessor config)
from gen2sm.generators.base import (
    Generator,
    GeneratorOutput,
    declared_meta,
    frame_views,
)
from gen2sm.generators.layouts import ZERO123PLUS_VERSIONS, zero123plus_viewpoints

__all__ = [
    "COMPONENTS",
    "GREY",
    "LICENSE",
    "ZERO123PLUS_FOV",
    "ReferenceAttnProcessor",
    "Zero123PlusReference",
    "Zero123PlusGenerator",
    "Zero123PlusPipeline",
    "clip_image_processor",
    "composite_on_grey",
    "install_reference_attention",
    "ramp_conditioning",
    "random_components",
    "scale_latents",
    "split_tiles",
    "to_unit",
    "unscale_image",
    "unscale_latents",
    "vae_normalise",
]

#: horizontal field of view of the generated views, degrees: v1.1 2·atan(16/35) (#68), v1.2 30 (README)
ZERO123PLUS_FOV = {"v1.1": math.degrees(2.0 * math.atan(16.0 / 35.0)), "v1.2": 30.0}
#: the grey of the input background and of the output views, 8-bit level ([Z1] ``to_rgb_image``, README)
GREY = 127
#: SD VAE scaling factor (0.18215, [Z3] vae config) and Zero123++'s latent shift and scale ([Z1], #66, #86)
VAE_SCALING, LATENT_SHIFT, LATENT_SCALE = 0.18215, 0.22, 0.75
#: the VAE image's scale: fe_vae's (x − 0.5)/0.8 in, ``× 0.8 / 0.5 = × 1.6`` out ([Z1] ``unscale_image``)
FE_VAE_MEAN, FE_VAE_STD, IMAGE_SCALE = 0.5, 0.8, 0.8 / 0.5
#: output mosaic: rows × columns of tiles, row-major ([Z1] gradio_app.py, [Z5])
ROWS, COLS = 3, 2
#: the weights' licence ([Z1] README; the v1.1 Hub card says openrail)
LICENSE = "CC-BY-NC-4.0 (weights, zero123plus README; the v1.1 Hub card says openrail); code Apache-2.0"
#: the folder's components in the published diffusers layout ([Z2], [Z3])
COMPONENTS = ("unet", "vae", "text_encoder", "tokenizer", "vision_encoder", "feature_extractor_clip",
              "feature_extractor_vae", "scheduler")
#: the published preprocessor configs (CLIPImageProcessor keys; resample 2 = bilinear, 3 = bicubic)
FE_VAE_CONFIG = {"size": {"shortest_edge": 512}, "crop_size": {"height": 512, "width": 512}, "resample": 2,
                 "image_mean": [FE_VAE_MEAN] * 3, "image_std": [FE_VAE_STD] * 3}
FE_CLIP_CONFIG = {"size": {"shortest_edge": 224}, "crop_size": {"height": 224, "width": 224}, "resample": 3,
                  "image_mean": list(CLIP_MEAN), "image_std": list(CLIP_STD)}
#: the first two ramping coefficients of each published version ([Z2], [Z3]), to recognise a folder
_RAMP_STARTS = {"v1.1": (0.0, 0.2060), "v1.2": (0.00302, 0.2205)}
_HOW_TO_GET = ("download it with `huggingface-cli download sudo-ai/zero123plus-{v} --local-dir DIR` "
               "and pass generator.path=DIR (and generator.version={v})")


# -- the small named conventions ----------------------------------------------------------------------
def scale_latents(z_vae: torch.Tensor, scaling_factor: float = VAE_SCALING) -> torch.Tensor:
    r"""Zero123++'s target latent from a raw VAE latent: :math:`z = (0.18215\,z_{vae} - 0.22) \cdot 0.75`.

    Source: [Z1] ``pipeline.py`` (``latents * scaling_factor`` then ``scale_latents``), #66, #86.

    Args:
        z_vae: ``(*, 4, h, w)`` unscaled VAE latent.
        scaling_factor: the VAE's ``scaling_factor`` (0.18215).

    Example:
        >>> round(float(scale_latents(torch.tensor(0.0))), 6)
        -0.165
    """
    return (scaling_factor * z_vae - LATENT_SHIFT) * LATENT_SCALE


def unscale_latents(z: torch.Tensor, scaling_factor: float = VAE_SCALING) -> torch.Tensor:
    r"""The inverse of :func:`scale_latents`: :math:`z_{vae} = (z / 0.75 + 0.22) / 0.18215` ([Z1] ``unscale_latents``).

    Example:
        >>> round(float(0.18215 * unscale_latents(torch.tensor(0.585))), 6)
        1.0
    """
    return (z / LATENT_SCALE + LATENT_SHIFT) / scaling_factor


def unscale_image(x: torch.Tensor) -> torch.Tensor:
    """The VAE decoder's output to a ``[-1, 1]`` image: ``× 0.8 / 0.5 = × 1.6`` ([Z1] ``unscale_image``, #66)."""
    return x * IMAGE_SCALE


def to_unit(x: torch.Tensor) -> torch.Tensor:
    """``[-1, 1]`` → ``[0, 1]``, clamped: ``clamp((x + 1) / 2, 0, 1)`` (diffusers ``VaeImageProcessor.postprocess``)."""
    return ((x + 1.0) / 2.0).clamp(0.0, 1.0)


def vae_normalise(x: torch.Tensor) -> torch.Tensor:
    """fe_vae's normalisation of a ``[0, 1]`` image: ``(x − 0.5) / 0.8`` ([Z2]/[Z3] feature_extractor_vae config).

    Example:
        >>> vae_normalise(torch.tensor([0.5, 1.0])).tolist()
        [0.0, 0.625]
    """
    return (x - FE_VAE_MEAN) / FE_VAE_STD


def ramp_conditioning(text: torch.Tensor, image_embeds: torch.Tensor, ramp: torch.Tensor) -> torch.Tensor:
    r"""The conditional prompt embeds: ``text + ramp[:, None] ⊙ image_embeds[:, None, :]`` ([Z1] ``__call__``).

    Args:
        text: ``(B, L, D)`` hidden states of ``text_encoder("")`` (L = 77).
        image_embeds: ``(B, D)`` CLIP vision ``image_embeds`` (projected, not normalised).
        ramp: ``(L,)`` the ``ramping_coefficients`` of ``model_index.json``.

    Returns:
        ``(B, L, D)``: token ``k`` is ``text[:, k] + ramp[k] · image_embeds``.
    """
    if text.ndim != 3 or image_embeds.ndim != 2 or ramp.ndim != 1 or ramp.shape[0] != text.shape[1] \
            or image_embeds.shape[-1] != text.shape[-1]:
        raise ValueError(f"ramp_conditioning needs text (B, L, D), image_embeds (B, D) and ramp (L,), got "
                         f"{tuple(text.shape)}, {tuple(image_embeds.shape)} and {tuple(ramp.shape)}")
    return text + ramp.to(text)[None, :, None] * image_embeds.to(text)[:, None, :]


def composite_on_grey(image: torch.Tensor, mask: torch.Tensor, grey: int = GREY) -> torch.Tensor:
    """The object pasted on grey ``grey / 255`` by its mask, as [Z1] ``to_rgb_image`` pastes an RGBA input on grey 127.

    Args:
        image: ``(3, H, W)`` float in [0, 1] (a :class:`~gen2sm.images.View`'s ``image``, object on white).
        mask: ``(H, W)`` bool, True on the object.

    Returns:
        ``(3, H, W)`` float32: ``image`` on the object, ``grey / 255`` elsewhere.
    """
    if image.ndim != 3 or image.shape[0] != 3 or tuple(mask.shape) != tuple(image.shape[1:]):
        raise ValueError(f"composite_on_grey needs image (3, H, W) and mask (H, W), got {tuple(image.shape)} and {tuple(mask.shape)}")
    bg = torch.full_like(image, grey / 255.0, dtype=torch.float32)
    return torch.where(mask.bool()[None], image.float(), bg)


def split_tiles(mosaic: torch.Tensor, rows: int = ROWS, cols: int = COLS) -> torch.Tensor:
    """Split a ``rows × cols`` mosaic into its tiles, **row-major** ([Z1] gradio_app.py crop order; [Z5]).

    Args:
        mosaic: ``(C, rows·T, cols·T)``.

    Returns:
        ``(rows·cols, C, T, T)``; tile ``i`` is row ``i // cols``, column ``i % cols``.
    """
    c, h, w = mosaic.shape
    if h % rows or w % cols or h // rows != w // cols:
        raise ValueError(f"a {rows}x{cols} mosaic of square tiles must be (C, {rows}T, {cols}T), got {tuple(mosaic.shape)}")
    t = h // rows
    return mosaic.reshape(c, rows, t, cols, t).permute(1, 3, 0, 2, 4).reshape(rows * cols, c, t, t)


# -- reference attention ------------------------------------------------------------------------------
class Zero123PlusReference:
    """What the reference-attention processors of one UNet share: the mode and the stored tokens.

    ``mode``: ``None`` (plain attention), ``"write"`` (store each ``attn1`` layer's input) or ``"read"``
    (append the stored tokens to the keys/values, consuming them).
    """

    def __init__(self) -> None:
        self.mode: str | None = None
        self.store: dict[str, torch.Tensor] = {}


class ReferenceAttnProcessor:
    """A self-attention processor that writes or reads reference tokens ([Z1] ``ReferenceOnlyAttnProc``).

    In ``"write"`` mode it stores the layer's input hidden states ``(B, N_ref, C)`` (the key/value
    context of a self-attention, i.e. the normalised block input) under its name; in ``"read"`` mode
    the context of the wrapped processor becomes ``cat([hidden_states, stored], dim=1)`` — the keys and
    values see the target's and the reference's tokens, the queries are the target's only. The wrapped
    (stock) processor does the attention itself.

    Args:
        processor: the layer's own processor (e.g. diffusers' ``AttnProcessor2_0``).
        name: the layer's processor name (``unet.attn_processors`` key).
        state: the :class:`Zero123PlusReference` shared by the UNet's processors.
    """

    def __init__(self, processor: Any, name: str, state: Zero123PlusReference) -> None:
        self.processor, self.name, self.state = processor, name, state

    def __call__(self, attn: Any, hidden_states: torch.Tensor, encoder_hidden_states: torch.Tensor | None = None,
                 attention_mask: torch.Tensor | None = None, temb: torch.Tensor | None = None, *args: Any, **kwargs: Any) -> torch.Tensor:
        context = hidden_states if encoder_hidden_states is None else encoder_hidden_states
        if self.state.mode == "write":
            self.state.store[self.name] = context
        elif self.state.mode == "read":
            if self.name not in self.state.store:
                raise RuntimeError(f"reference attention: no reference tokens stored for {self.name} (run the reference pass first)")
            ref = self.state.store.pop(self.name)
            if ref.shape[0] != context.shape[0] or ref.shape[-1] != context.shape[-1]:
                raise RuntimeError(f"reference attention at {self.name}: reference tokens {tuple(ref.shape)} do not fit "
                                   f"the target's {tuple(context.shape)} (batch and channels must agree)")
            encoder_hidden_states = torch.cat([context, ref.to(context.dtype)], dim=1)
        return self.processor(attn, hidden_states, encoder_hidden_states, attention_mask, temb, *args, **kwargs)


def install_reference_attention(unet: Any) -> Zero123PlusReference:
    """Wrap every self-attention (``*attn1.processor``) of ``unet`` in a :class:`ReferenceAttnProcessor`.

    Cross-attention processors (``attn2``) are kept as they are (the same objects) [Z1]. Installing twice
    is refused.

    Returns:
        The :class:`Zero123PlusReference` the processors share.
    """
    procs = dict(unet.attn_processors)
    if any(isinstance(p, ReferenceAttnProcessor) for p in procs.values()):
        raise ValueError("this UNet already has reference-attention processors")
    state = Zero123PlusReference()
    new = {name: ReferenceAttnProcessor(p, name, state) if name.endswith("attn1.processor") else p for name, p in procs.items()}
    if not any(isinstance(p, ReferenceAttnProcessor) for p in new.values()):
        raise ValueError("the UNet has no self-attention (attn1) layers to give reference attention")
    unet.set_attn_processor(new)
    return state


# -- image inputs -------------------------------------------------------------------------------------
def _size_of(value: Any, key: str) -> int:
    if isinstance(value, Mapping):
        value = value.get("shortest_edge", value.get("height"))
    if isinstance(value, bool) or not isinstance(value, (int, float)) or int(value) < 1:
        raise ValueError(f"a feature extractor config needs a positive '{key}', got {value!r}")
    return int(value)


def _image_input(config: Mapping[str, Any] | None, default: Mapping[str, Any]) -> dict[str, Any]:
    """``{"size", "crop", "resample", "mean", "std"}`` of a CLIPImageProcessor config (published keys)."""
    cfg = {**default, **dict(config or {})}
    size = _size_of(cfg["size"], "size")
    crop = _size_of(cfg.get("crop_size", size), "crop_size")
    return {"size": size, "crop": min(crop, size), "resample": int(cfg["resample"]),
            "mean": tuple(float(v) for v in cfg["image_mean"]), "std": tuple(float(v) for v in cfg["image_std"])}


def clip_image_processor(spec: Mapping[str, Any]) -> Any:
    """transformers' PIL ``CLIPImageProcessor`` for a spec of :func:`_image_input`, as [Z1] calls its feature extractors.

    ``CLIPImageProcessorPil`` where transformers has it (5.x, whose ``CLIPImageProcessor`` resizes
    with torchvision instead), else ``CLIPImageProcessor`` (4.x, PIL): resize the shortest edge to
    ``size`` with PIL ``resample``, centre crop ``crop``, ``/ 255``, ``(x − mean) / std``, every step
    on (the published configs turn all of them on).
    """
    import transformers

    cls = getattr(transformers, "CLIPImageProcessorPil", None) or transformers.CLIPImageProcessor
    return cls(do_resize=True, size={"shortest_edge": spec["size"]}, resample=spec["resample"], do_center_crop=True,
               crop_size={"height": spec["crop"], "width": spec["crop"]}, do_rescale=True, rescale_factor=1.0 / 255.0,
               do_normalize=True, image_mean=list(spec["mean"]), image_std=list(spec["std"]), do_convert_rgb=True)


def _preprocess(image8: np.ndarray, processor: Any) -> torch.Tensor:
    """``processor`` (:func:`clip_image_processor`) on an ``(S, S, 3)`` uint8 image: ``(1, 3, crop, crop)`` float32."""
    pixels = processor(images=image8, return_tensors="pt", input_data_format="channels_last").pixel_values
    return pixels.float()


def _refill(image: np.ndarray, mask: np.ndarray, fill: float, grey: int = GREY) -> np.ndarray:
    """The grey-composited square ``image`` re-padded so that the mask's bbox fills ``fill`` of the side, centred."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return image
    x1, x2, y1, y2 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    side = max(round(int(max(x2 - x1, y2 - y1)) / fill), 1)
    out = np.full((side, side, 3), grey, dtype=np.uint8)
    crop = image[y1:y2, x1:x2]
    oy, ox = (side - crop.shape[0]) // 2, (side - crop.shape[1]) // 2
    if oy < 0 or ox < 0:
        raise ValueError(f"input_fill={fill} leaves no room for the object")
    out[oy:oy + crop.shape[0], ox:ox + crop.shape[1]] = crop
    return out


# -- the pipeline -------------------------------------------------------------------------------------
class Zero123PlusPipeline:
    """gen2sm's Zero123++ pipeline over stock components (module docstring for every convention).

    Installs :class:`ReferenceAttnProcessor` on the UNet's self-attention layers.

    Args:
        unet: ``UNet2DConditionModel``, 4 in/out channels, ``cross_attention_dim`` = the text width.
        vae: ``AutoencoderKL`` with 4 latent channels.
        text_encoder: ``CLIPTextModel``; its hidden width is the cross-attention width.
        tokenizer: ``CLIPTokenizer`` whose ``model_max_length`` is the ramp's length (77).
        vision_encoder: ``CLIPVisionModelWithProjection`` with ``projection_dim`` = the text width.
        scheduler: an ``EulerAncestralDiscreteScheduler`` (its config is copied for every run).
        ramping_coefficients: ``(L,)`` the ramp of ``model_index.json``.
        feature_extractor_vae: fe_vae's CLIPImageProcessor config (dict); ``None``: the published one
            (512 px bilinear, mean 0.5, std 0.8).
        feature_extractor_clip: fe_clip's config; ``None``: the published one (224 px bicubic, CLIP mean/std).
    """

    def __init__(self, unet: Any, vae: Any, text_encoder: Any, tokenizer: Any, vision_encoder: Any, scheduler: Any,
                 ramping_coefficients: Sequence[float] | torch.Tensor,
                 feature_extractor_vae: Mapping[str, Any] | None = None,
                 feature_extractor_clip: Mapping[str, Any] | None = None) -> None:
        self.unet, self.vae, self.text_encoder, self.tokenizer = unet, vae, text_encoder, tokenizer
        self.vision_encoder, self.scheduler = vision_encoder, scheduler
        self.ramp = torch.as_tensor(ramping_coefficients, dtype=torch.float32).reshape(-1).clone()
        self.fe_vae = _image_input(feature_extractor_vae, FE_VAE_CONFIG)
        self.fe_clip = _image_input(feature_extractor_clip, FE_CLIP_CONFIG)
        self.processors = (clip_image_processor(self.fe_vae), clip_image_processor(self.fe_clip))
        self._check()
        for m in (unet, vae, text_encoder, vision_encoder):
            m.requires_grad_(False)
            m.eval()
        self.reference = install_reference_attention(unet)

    def _check(self) -> None:
        """Shapes that must fit together; one ValueError naming the component."""
        width = int(self.text_encoder.config.hidden_size)
        problems = []
        if int(self.unet.config.in_channels) != 4 or int(self.unet.config.out_channels) != 4:
            problems.append(f"unet must have 4 input and output channels, has {self.unet.config.in_channels}/{self.unet.config.out_channels}")
        if int(self.unet.config.cross_attention_dim) != width:
            problems.append(f"unet cross_attention_dim {self.unet.config.cross_attention_dim} != text_encoder hidden_size {width}")
        if int(self.vision_encoder.config.projection_dim) != width:
            problems.append(f"vision_encoder projection_dim {self.vision_encoder.config.projection_dim} != text_encoder hidden_size {width}")
        if int(self.vae.config.latent_channels) != 4:
            problems.append(f"vae must have 4 latent channels, has {self.vae.config.latent_channels}")
        if self.ramp.numel() != int(self.tokenizer.model_max_length):
            problems.append(f"ramping_coefficients has {self.ramp.numel()} values, the tokenizer makes {self.tokenizer.model_max_length} tokens")
        if self.fe_clip["crop"] != int(self.vision_encoder.config.image_size):
            problems.append(f"feature_extractor_clip crops {self.fe_clip['crop']} px, the vision_encoder takes {self.vision_encoder.config.image_size}")
        if problems:
            raise ValueError("Zero123++ components do not fit together: " + "; ".join(problems))

    @property
    def device(self) -> torch.device:
        return self.unet.device

    @property
    def vae_factor(self) -> int:
        """Pixels per latent cell: ``2 ** (len(block_out_channels) − 1)`` (8 for the SD VAE)."""
        return 2 ** (len(self.vae.config.block_out_channels) - 1)

    def _randn(self, shape: Sequence[int], generator: torch.Generator) -> torch.Tensor:
        """Float32 standard normal noise from ``generator`` (on its device), then moved to the UNet's device."""
        return torch.randn(tuple(shape), generator=generator, device=generator.device, dtype=torch.float32).to(self.device)

    # -- conditioning ------------------------------------------------------------------------------
    def preprocess(self, image8: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """fe_vae and fe_clip inputs of a square ``(S, S, 3)`` uint8 image: ``(1, 3, Sv, Sv)``, ``(1, 3, Sc, Sc)`` float32, CPU."""
        return _preprocess(image8, self.processors[0]), _preprocess(image8, self.processors[1])

    @torch.no_grad()
    def encode_condition(self, pixels: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """The **unscaled** condition latent: a VAE posterior sample of fe_vae-normalised pixels ([Z1], #66).

        Args:
            pixels: ``(B, 3, Sv, Sv)`` fe_vae output (``(x − 0.5) / 0.8``).
            generator: the run's generator (the sample's noise; [Z1] uses the global RNG).

        Returns:
            ``(B, 4, Sv/f, Sv/f)`` float32, ``mean + std · ε`` of ``latent_dist`` (not × scaling_factor).
        """
        posterior = self.vae.encode(pixels.to(device=self.device, dtype=self.vae.dtype)).latent_dist
        mean, std = posterior.mean.float(), posterior.std.float()
        return mean + std * self._randn(mean.shape, generator)

    @torch.no_grad()
    def text_embeds(self) -> torch.Tensor:
        """``text_encoder("")`` last hidden states ``(1, L, D)`` float32 (padded to ``model_max_length``)."""
        ids = self.tokenizer([""], padding="max_length", max_length=int(self.tokenizer.model_max_length),
                             truncation=True, return_tensors="pt").input_ids
        return self.text_encoder(ids.to(self.device))[0].float()

    @torch.no_grad()
    def prompt_embeds(self, clip_pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(uncond, cond)`` prompt embeds, each ``(1, L, D)`` float32 ([Z1] ``__call__``).

        ``uncond = text_encoder("")``; ``cond = uncond + ramp ⊙ image_embeds`` (:func:`ramp_conditioning`).
        """
        text = self.text_embeds()
        image = self.vision_encoder(pixel_values=clip_pixels.to(device=self.device, dtype=self.vision_encoder.dtype)).image_embeds
        return text, ramp_conditioning(text, image.float(), self.ramp.to(self.device))

    # -- denoising ---------------------------------------------------------------------------------
    def unet_with_reference(self, x: torch.Tensor, t: torch.Tensor, embeds: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
        """One Zero123++ UNet call: the reference pass over ``reference`` (stores the ``attn1`` inputs), then the
        main pass over ``x`` whose self-attentions also attend to them ([Z1] ``RefOnlyNoisedUNet.forward``).

        Args:
            x: ``(B, 4, h, w)`` the scaled model input of the target.
            t: the scheduler timestep (same for both passes).
            embeds: ``(B, L, D)`` prompt embeds (same for both passes).
            reference: ``(B, 4, h', w')`` the noised, scaled condition latent (any ``h' × w'``).

        Returns:
            ``(B, 4, h, w)`` float32, the main pass's output (the reference pass's is discarded).
        """
        dt = self.unet.dtype
        embeds = embeds.to(device=self.device, dtype=dt)
        state = self.reference
        try:
            state.mode, state.store = "write", {}
            self.unet(reference.to(device=self.device, dtype=dt), t, encoder_hidden_states=embeds)
            state.mode = "read"
            out = self.unet(x.to(device=self.device, dtype=dt), t, encoder_hidden_states=embeds).sample
            if state.store:
                raise RuntimeError(f"reference attention: tokens of {sorted(state.store)} were not read")
        finally:
            state.mode, state.store = None, {}
        return out.float()

    def make_scheduler(self, steps: int, timestep_spacing: str | None) -> Any:
        """A fresh scheduler of the same class and config (``timestep_spacing`` overridden unless ``None``), set to ``steps``."""
        config = dict(self.scheduler.config)
        if timestep_spacing is not None:
            config["timestep_spacing"] = timestep_spacing
        scheduler = type(self.scheduler).from_config(config)
        scheduler.set_timesteps(int(steps), device=self.device)
        return scheduler

    @torch.no_grad()
    def __call__(self, image8: np.ndarray, *, tile_size: int, steps: int = 28, guidance: float = 4.0,
                 generator: torch.Generator | None = None, timestep_spacing: str | None = "trailing",
                 progress: bool = False) -> torch.Tensor:
        """The output mosaic of a square grey-background ``(S, S, 3)`` uint8 input.

        Random draws, all from ``generator`` (CPU, default seed 0), in order: the condition's VAE sample,
        the unconditional reference's (when guided), the initial latent, then per step the reference
        noise and the scheduler's ancestral noise.

        Returns:
            ``(3, 3·tile_size, 2·tile_size)`` float32 in [0, 1] on the CPU.
        """
        from tqdm.auto import tqdm

        generator = torch.Generator().manual_seed(0) if generator is None else generator
        f = self.vae_factor
        height, width = ROWS * int(tile_size), COLS * int(tile_size)
        if height % f or width % f:
            raise ValueError(f"tile_size {tile_size} must be a multiple of the VAE factor {f}")
        guided = float(guidance) > 1.0
        vae_pixels, clip_pixels = self.preprocess(image8)
        ref = self.encode_condition(vae_pixels, generator)
        if guided:  # the unconditional reference: the all-zero *normalised* image [Z1]
            ref = torch.cat([self.encode_condition(torch.zeros_like(vae_pixels), generator), ref])
        uncond, cond = self.prompt_embeds(clip_pixels)
        embeds = torch.cat([uncond, cond]) if guided else cond
        scheduler = self.make_scheduler(steps, timestep_spacing)
        latents = self._randn((1, 4, height // f, width // f), generator) * float(scheduler.init_noise_sigma)
        for i, t in enumerate(tqdm(scheduler.timesteps, desc="zero123plus", disable=not progress, leave=False)):
            sigma = float(scheduler.sigmas[i])
            noisy_ref = (ref + sigma * self._randn(ref.shape, generator)) / math.sqrt(sigma * sigma + 1.0)
            x = torch.cat([latents, latents]) if guided else latents
            x = scheduler.scale_model_input(x, t)
            out = self.unet_with_reference(x, t, embeds, noisy_ref)
            if guided:
                u, c = out.chunk(2)
                out = u + float(guidance) * (c - u)
            latents = scheduler.step(out, t, latents, generator=generator).prev_sample.float()
        scaling = float(getattr(self.vae.config, "scaling_factor", VAE_SCALING))
        decoded = self.vae.decode(unscale_latents(latents, scaling).to(self.vae.dtype)).sample.float()
        return to_unit(unscale_image(decoded))[0].cpu()


# -- the generator ------------------------------------------------------------------------------------
class Zero123PlusGenerator(Generator):
    """Zero123++'s six views of the reference, framed like queries, at their (looked-at) viewpoints.

    Build it with :meth:`from_pretrained` (a local folder in the published layout) or :meth:`random`
    (tiny random components: tests, CPU smoke runs). Conventions and sources: the module docstring.

    Args:
        unet, vae, text_encoder, tokenizer, vision_encoder, scheduler, ramping_coefficients: the
            components (:class:`Zero123PlusPipeline`), in their dtype and device.
        version: ``"v1.1"`` or ``"v1.2"``: the viewpoint table and field of view of the views.
        feature_extractor_vae, feature_extractor_clip: the preprocessor configs (dicts with
            CLIPImageProcessor keys); ``None``: the published ones.
        steps: sampler steps ([Z1] default 28; the README's demo uses 75).
        guidance: classifier-free guidance scale ([Z1] default 4.0; ``<= 1`` runs unguided).
        seed: seed of every random draw of a generation.
        timestep_spacing: the scheduler's spacing; ``"trailing"`` as the README sets, ``None`` keeps the folder's.
        tile_size: side of one output tile in pixels ([Z1] 320: a 640 × 960 mosaic).
        input_fill: ``None`` (default) feeds the reference as the scorer frames it (its bbox fills
            ``1 / (1 + 2·margin)`` of the side); a fraction, e.g. 0.75 as [Z1] gradio_app.py's "Rescale"
            option, re-pads it on grey so that the bbox fills that fraction.
        info: provenance recorded in :meth:`identity` (``source``, ``license``).
    """

    def __init__(
        self,
        unet: Any,
        vae: Any,
        text_encoder: Any,
        tokenizer: Any,
        vision_encoder: Any,
        scheduler: Any,
        ramping_coefficients: Sequence[float] | torch.Tensor,
        version: str = "v1.2",
        feature_extractor_vae: Mapping[str, Any] | None = None,
        feature_extractor_clip: Mapping[str, Any] | None = None,
        steps: int = 28,
        guidance: float = 4.0,
        seed: int = 0,
        timestep_spacing: str | None = "trailing",
        tile_size: int = 320,
        input_fill: float | None = None,
        info: Mapping[str, Any] | None = None,
    ) -> None:
        if version not in ZERO123PLUS_VERSIONS:
            raise ValueError(f"Zero123++ version must be one of {ZERO123PLUS_VERSIONS}, got {version!r}")
        if timestep_spacing not in (None, "linspace", "leading", "trailing"):
            raise ValueError(f"timestep_spacing must be linspace, leading, trailing or null, got {timestep_spacing!r}")
        if input_fill is not None and not (0.0 < float(input_fill) <= 1.0):
            raise ValueError(f"input_fill must be in (0, 1] or null, got {input_fill}")
        if isinstance(guidance, bool) or not isinstance(guidance, (int, float)) or not math.isfinite(float(guidance)):
            raise ValueError(f"guidance must be a finite number, got {guidance!r}")
        self.pipeline = Zero123PlusPipeline(unet, vae, text_encoder, tokenizer, vision_encoder, scheduler,
                                            ramping_coefficients, feature_extractor_vae, feature_extractor_clip)
        self.version = version
        self.steps = check_positive_int(steps, "steps", integral_floats=False)
        self.guidance = float(guidance)
        self.seed = int(seed)
        self.timestep_spacing = timestep_spacing
        self.tile_size = check_positive_int(tile_size, "tile_size", integral_floats=False)
        if self.tile_size % self.pipeline.vae_factor:
            raise ValueError(f"tile_size {tile_size} must be a multiple of the VAE factor {self.pipeline.vae_factor}")
        self.input_fill = None if input_fill is None else float(input_fill)
        self.info = dict(info or {})

    # -- construction ------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, version: str = "v1.2", dtype: torch.dtype | str = "float32",
                        device: torch.device | str = "auto", **kwargs: Any) -> Zero123PlusGenerator:
        """Load a LOCAL folder in the published diffusers layout ([Z2], [Z3]), component by component.

        The folder holds ``model_index.json`` (with the 77 ``ramping_coefficients``) and ``unet/``, ``vae/``,
        ``text_encoder/``, ``tokenizer/``, ``vision_encoder/``, ``feature_extractor_clip/``,
        ``feature_extractor_vae/``, ``scheduler/``. Nothing is downloaded; the ``custom_pipeline`` class
        ``model_index.json`` names is not used. A folder whose ramp starts like the *other* published
        version's is refused (the two versions' viewpoints differ).

        Args:
            path: the folder (e.g. ``huggingface-cli download sudo-ai/zero123plus-v1.2 --local-dir DIR``).
            version: ``"v1.1"`` or ``"v1.2"`` (the weights do not say; the ramp is checked against it).
            dtype: dtype given to every component (``"float32"``, ``"bf16"``, …).
            device: device of every component; ``"auto"``: CUDA when available.
            **kwargs: :class:`Zero123PlusGenerator` settings (``steps``, ``guidance``, ``seed``, …).

        Raises:
            ValueError: a missing or incomplete folder (one message naming everything missing and how to
                get the weights), a ramp of the other version, or components that do not fit together.
        """
        from diffusers import (
            AutoencoderKL,
            EulerAncestralDiscreteScheduler,
            UNet2DConditionModel,
        )
        from transformers import (
            CLIPTextModel,
            CLIPTokenizer,
            CLIPVisionModelWithProjection,
        )

        from gen2sm.backbones.base import resolve_device, resolve_dtype

        if version not in ZERO123PLUS_VERSIONS:
            raise ValueError(f"Zero123++ version must be one of {ZERO123PLUS_VERSIONS}, got {version!r}")
        torch_dtype, dev = resolve_dtype(dtype), resolve_device(device)
        root = Path(path)
        ramp, fe_vae, fe_clip = _check_folder(root, version)
        unet = UNet2DConditionModel.from_pretrained(root / "unet", torch_dtype=torch_dtype, local_files_only=True)
        vae = AutoencoderKL.from_pretrained(root / "vae", torch_dtype=torch_dtype, local_files_only=True)
        text_encoder = CLIPTextModel.from_pretrained(root / "text_encoder", dtype=torch_dtype, local_files_only=True)
        tokenizer = CLIPTokenizer.from_pretrained(root / "tokenizer", local_files_only=True)
        vision_encoder = CLIPVisionModelWithProjection.from_pretrained(root / "vision_encoder", dtype=torch_dtype, local_files_only=True)
        scheduler = EulerAncestralDiscreteScheduler.from_pretrained(root / "scheduler", local_files_only=True)
        for m in (unet, vae, text_encoder, vision_encoder):  # loaded in torch_dtype; only the device moves
            m.to(dev)
        info = {"source": str(root), "license": LICENSE, "dtype": str(torch_dtype).replace("torch.", ""), **kwargs.pop("info", {})}
        return cls(unet, vae, text_encoder, tokenizer, vision_encoder, scheduler, ramp, version=version,
                   feature_extractor_vae=fe_vae, feature_extractor_clip=fe_clip, info=info, **kwargs)

    @classmethod
    def random(cls, size: str = "tiny", seed: int = 0, version: str = "v1.2", dtype: torch.dtype | str = "float32",
               device: torch.device | str = "cpu", **kwargs: Any) -> Zero123PlusGenerator:
        """Tiny randomly initialised components with the real interface shapes (:func:`random_components`).

        32-px tiles (a 64 × 96 mosaic), a 64-px condition image, a 32-px CLIP vision tower, a 77-token
        CLIP text model built offline; its views are noise (framed as the whole tile). ``seed`` seeds both
        the weights and the generation (change the generator's ``seed`` attribute for other draws).
        """
        from gen2sm.backbones.base import resolve_device, resolve_dtype

        torch_dtype, dev = resolve_dtype(dtype), resolve_device(device)
        parts = random_components(size, seed, torch_dtype)
        for name in ("unet", "vae", "text_encoder", "vision_encoder"):  # built in torch_dtype; only the device moves
            parts[name].to(dev)
        info = {"source": f"random:{size}:{seed}", "license": "n/a (random weights)",
                "dtype": str(torch_dtype).replace("torch.", ""), **kwargs.pop("info", {})}
        kwargs.setdefault("seed", seed)
        tile = parts.pop("tile_size")
        kwargs.setdefault("tile_size", tile)
        return cls(**parts, version=version, info=info, **kwargs)

    # -- description -------------------------------------------------------------------------------
    @property
    def license(self) -> str:  # type: ignore[override]
        return str(self.info.get("license", LICENSE))

    @property
    def fov(self) -> float:
        """Horizontal field of view of the views, degrees (:data:`ZERO123PLUS_FOV`)."""
        return ZERO123PLUS_FOV[self.version]

    def identity(self) -> dict[str, Any]:
        out = {**super().identity(), "version": self.version, "source": str(self.info.get("source", "components")),
               "steps": self.steps, "guidance": self.guidance, "seed": self.seed,
               "dtype": str(self.pipeline.unet.dtype).replace("torch.", ""),
               "timestep_spacing": self.timestep_spacing, "tile_size": self.tile_size}
        if self.input_fill is not None:
            out["input_fill"] = self.input_fill
        return out

    def viewpoints(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The declared ``(elevation, azimuth)`` ``(6,)`` float64 degrees of the tiles (:func:`zero123plus_viewpoints`)."""
        return zero123plus_viewpoints(self.version)

    # -- generation --------------------------------------------------------------------------------
    def input_image(self, view: Any) -> np.ndarray:
        """The model input of a reference view: ``(S, S, 3)`` uint8, the object on grey 127 (:func:`composite_on_grey`)."""
        grey = composite_on_grey(view.image, view.mask)
        image8 = (grey.clamp(0, 1).permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
        if self.input_fill is not None:
            image8 = _refill(image8, view.mask.numpy().astype(bool), self.input_fill)
        return image8

    def tiles(self, view: Any, progress: bool = False) -> torch.Tensor:
        """The six raw tiles ``(6, 3, T, T)`` float32 in [0, 1], grey background, views 0–5 row-major."""
        mosaic = self.pipeline(self.input_image(view), tile_size=self.tile_size, steps=self.steps, guidance=self.guidance,
                               generator=torch.Generator().manual_seed(self.seed), timestep_spacing=self.timestep_spacing,
                               progress=progress)
        return split_tiles(mosaic)

    def generate(self, backbone: Any, view: Any, elevation: float | None, progress: bool = False) -> GeneratorOutput:
        """Zero123++'s views of ``view``, framed for ``backbone`` (module docstring).

        Args:
            backbone: the scoring backbone; ``backbone.capabilities.image_size`` sets the views' size.
            view: the reference :class:`~gen2sm.images.View`.
            elevation: the reference's absolute elevation, degrees. Required (the views' elevations are
                absolute and the score compares them with it), though the model itself does not take it.
            progress: a progress bar over the sampler steps.

        Returns:
            6 views, their looked-at viewpoints (the declared table turned by each tile's framing) and
            :func:`declared_meta` plus ``tile`` and ``declared_viewpoint`` per view.

        Raises:
            ValueError: no elevation, or one outside [-90, 90].
        """
        if elevation is None:
            raise ValueError("Zero123++ needs the reference's absolute elevation: give --ref-elevation or use elevation=one2345")
        check_elevation(elevation, "reference elevation")
        el, az = self.viewpoints()
        images, f_el, f_az = frame_views(self.tiles(view, progress), el, az, fov=self.fov,
                                         size=int(backbone.capabilities.image_size), background=float(GREY))
        meta = declared_meta(view, f_el, f_az)
        for i, m in enumerate(meta):
            m.update({"tile": i, "declared_viewpoint": {"elevation": float(el[i]), "azimuth": float(az[i])}})
        return GeneratorOutput(images.float(), f_el, f_az, meta)


# -- folders ------------------------------------------------------------------------------------------
def _has(folder: Path, *patterns: str) -> bool:
    return folder.is_dir() and any(any(folder.glob(p)) for p in patterns)


def _check_folder(root: Path, version: str) -> tuple[list[float], dict, dict]:
    """``(ramp, fe_vae config, fe_clip config)`` of a published-layout folder, or one ValueError naming all that is missing."""
    how = _HOW_TO_GET.format(v=version)
    if not root.is_dir():
        raise ValueError(f"Zero123++ folder '{root}' does not exist: {how}")
    weights = ("*.safetensors", "*.bin")
    needs = {
        "unet": ("config.json",), "vae": ("config.json",), "text_encoder": ("config.json",),
        "vision_encoder": ("config.json",), "tokenizer": ("tokenizer.json", "vocab.json"),
        "feature_extractor_clip": ("preprocessor_config.json",), "feature_extractor_vae": ("preprocessor_config.json",),
        "scheduler": ("scheduler_config.json",),
    }
    missing = []
    for name, files in needs.items():
        folder = root / name
        if not folder.is_dir():
            missing.append(f"{name}/")
            continue
        if not _has(folder, *files):
            missing.append(f"{name}/{' or '.join(files)}")
        if name in ("unet", "vae", "text_encoder", "vision_encoder") and not _has(folder, *weights):
            missing.append(f"{name}/ weights (*.safetensors or *.bin)")
    ramp = None
    index = root / "model_index.json"
    if not index.is_file():
        missing.append("model_index.json")
    else:
        try:
            ramp = json.loads(index.read_text()).get("ramping_coefficients")
        except (OSError, ValueError, AttributeError):
            ramp = None
        if not isinstance(ramp, list) or not ramp or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in ramp):
            missing.append("model_index.json 'ramping_coefficients' (a list of numbers)")
            ramp = None
    if missing:
        raise ValueError(f"'{root}' is not a complete Zero123++ folder: missing {', '.join(missing)}; {how}")
    guess = _guess_version(ramp)
    if guess is not None and guess != version:
        raise ValueError(f"'{root}' holds Zero123++ {guess} weights (its ramping_coefficients start "
                         f"{ramp[0]:.5f}, {ramp[1]:.4f}), not {version}: pass version={guess} (generator.version={guess})")
    fe = []
    for name in ("feature_extractor_vae", "feature_extractor_clip"):
        try:
            fe.append(json.loads((root / name / "preprocessor_config.json").read_text()))
        except ValueError as exc:
            raise ValueError(f"'{root / name / 'preprocessor_config.json'}' is not valid JSON: {exc}") from exc
    return [float(v) for v in ramp], fe[0], fe[1]


def _guess_version(ramp: Sequence[float]) -> str | None:
    """The published version whose ramp starts like ``ramp`` ([Z2]: 0.0, 0.2060…; [Z3]: 0.00302, 0.2205…), else None."""
    if len(ramp) < 2:
        return None
    for v, (a, b) in _RAMP_STARTS.items():
        if abs(ramp[0] - a) < 5e-4 and abs(ramp[1] - b) < 1e-3:
            return v
    return None


# -- tiny random components ---------------------------------------------------------------------------
def _tiny_tokenizer(max_length: int = 77) -> Any:
    """A CLIP BPE tokenizer over the 256 byte symbols (and their end-of-word forms), no merges: built offline."""
    from tokenizers import pre_tokenizers
    from transformers import CLIPTokenizer

    chars = sorted(pre_tokenizers.ByteLevel.alphabet())
    vocab = {t: i for i, t in enumerate(["<|startoftext|>", "<|endoftext|>", *chars, *(c + "</w>" for c in chars)])}
    return CLIPTokenizer(vocab=vocab, merges=[], model_max_length=max_length)


def random_components(size: str = "tiny", seed: int = 0, dtype: torch.dtype = torch.float32) -> dict[str, Any]:
    """Randomly initialised Zero123++ components with the real interface shapes, seeded, in ``dtype``.

    ``"tiny"``: an SD2-style UNet (4 → 4 channels, linear ``proj_in``, cross-attention width 32, blocks
    (32, 64), self- and cross-attention in the down, mid and up blocks), an 8×-downsampling VAE
    (scaling factor 0.18215), a 2-layer CLIP text model (width 32, 77 positions) with an offline byte
    tokenizer, a CLIP vision tower at 32 px with a 32-d projection, an Euler-ancestral v-prediction
    scheduler (the published config), a 77-value ramp, fe_vae at 64 px and fe_clip at 32 px, 32-px tiles.

    Returns:
        The keyword arguments of :class:`Zero123PlusGenerator` (``unet``, ``vae``, ``text_encoder``,
        ``tokenizer``, ``vision_encoder``, ``scheduler``, ``ramping_coefficients``,
        ``feature_extractor_vae``, ``feature_extractor_clip``) and ``tile_size``.
    """
    from diffusers import (
        AutoencoderKL,
        EulerAncestralDiscreteScheduler,
        UNet2DConditionModel,
    )
    from transformers import (
        CLIPTextConfig,
        CLIPTextModel,
        CLIPVisionConfig,
        CLIPVisionModelWithProjection,
    )

    if size != "tiny":
        raise ValueError(f"size must be 'tiny', got {size!r}")
    width, tile, cond, clip = 32, 32, 64, 32
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        unet = UNet2DConditionModel(
            sample_size=(ROWS * tile // 8, COLS * tile // 8), in_channels=4, out_channels=4, layers_per_block=1,
            block_out_channels=(32, 64), down_block_types=("CrossAttnDownBlock2D", "DownBlock2D"),
            up_block_types=("UpBlock2D", "CrossAttnUpBlock2D"), cross_attention_dim=width, attention_head_dim=8,
            use_linear_projection=True, norm_num_groups=8,
        )
        vae = AutoencoderKL(
            in_channels=3, out_channels=3, latent_channels=4, block_out_channels=(8, 16, 16, 16), layers_per_block=1,
            down_block_types=("DownEncoderBlock2D",) * 4, up_block_types=("UpDecoderBlock2D",) * 4,
            norm_num_groups=4, sample_size=cond, scaling_factor=VAE_SCALING,
        )
        text_encoder = CLIPTextModel(CLIPTextConfig(
            hidden_size=width, intermediate_size=37, num_hidden_layers=2, num_attention_heads=4, vocab_size=514,
            max_position_embeddings=77, bos_token_id=0, eos_token_id=1, pad_token_id=1))
        vision_encoder = CLIPVisionModelWithProjection(CLIPVisionConfig(
            hidden_size=width, intermediate_size=37, projection_dim=width, num_hidden_layers=2, num_attention_heads=4,
            image_size=clip, patch_size=8))
        ramp = torch.linspace(0.0, 1.2, 77) + 0.05 * torch.rand(77)
    scheduler = EulerAncestralDiscreteScheduler(
        num_train_timesteps=1000, beta_start=0.00085, beta_end=0.012, beta_schedule="linear",
        prediction_type="v_prediction", steps_offset=1, timestep_spacing="linspace")
    if dtype != torch.float32:
        for m in (unet, vae, text_encoder, vision_encoder):
            m.to(dtype)
    fe_vae = copy.deepcopy(FE_VAE_CONFIG)
    fe_vae.update(size={"shortest_edge": cond}, crop_size={"height": cond, "width": cond})
    fe_clip = copy.deepcopy(FE_CLIP_CONFIG)
    fe_clip.update(size={"shortest_edge": clip}, crop_size={"height": clip, "width": clip})
    return {"unet": unet, "vae": vae, "text_encoder": text_encoder, "tokenizer": _tiny_tokenizer(77),
            "vision_encoder": vision_encoder, "scheduler": scheduler, "ramping_coefficients": ramp.tolist(),
            "feature_extractor_vae": fe_vae, "feature_extractor_clip": fe_clip, "tile_size": tile}
