"""``generator=sv3d``: SV3D_p's 21-frame orbit of the reference as the intermediate views.

SV3D_p (Stability AI) turns one image into a 21-frame orbit around the object at per-frame camera
angles. gen2sm runs it with its own sampling loop over diffusers' and kornia's stock parts, set up
from the published sources (tags below: [S1] is Stability-AI/generative-models (sgm)
``scripts/sampling/simple_video_sample.py``, ``configs/sv3d_p.yaml`` and ``sgm/modules/…``; #342 and
#379 are its issues Stability-AI/generative-models#342 and #379; [P1] is the diffusers port
chenguolin/sv3d-diffusers; [D1] is diffusers itself). Nothing here was run with the real weights:
every convention names its source.

One call (:meth:`SV3DGenerator.generate`):

1. **Input** — the reference :attr:`gen2sm.images.View.image` (on white, as SV3D wants [S1]), resized
   to the model size (576² real; PIL LANCZOS as [S1] resizes) and mapped to ``[-1, 1]`` [S1].
2. **Viewpoints** — :func:`gen2sm.generators.layouts.sv3d_orbit`: azimuths
   ``linspace(0, 360, 22)[1:] mod 360`` (17.14° … 342.86°, then 0°), the input being the **last**
   frame (20) [S1, #379]; absolute elevations (the reference's by default).
3. **Camera ids** per frame (:func:`camera_ids`): ``[cond_aug, polar, azimuth]`` with
   ``polar = deg2rad(90 − elevation)`` and ``azimuth = deg2rad((az − az[20]) mod 360)``, radians
   (#379, author).
4. **Conditioning** [S1]: ``crossattn`` = the CLIP image embedding of the **clean**
   image (:func:`clip_input`), repeated per frame; ``concat`` = the VAE posterior **mode** of
   ``image + cond_aug · randn``, **unscaled**, repeated ×21, the UNet input being
   ``[noisy 4 | concat 4]``; ``cond_aug`` = 1e-5; ``image_only_indicator`` zeros.
5. **Per-frame vector** (:class:`SV3DUNetSpatioTemporalConditionModel`, diffusers' stock UNet and
   forward with :class:`SV3DCameraMixin`): each id a sinusoid ``[cos | sin]`` (max period 1e4) of width
   ``d | 2d | 2d`` (256 | 512 | 512 real), concatenated per frame (5d = 1280) and added through
   ``add_embedding`` to the time embedding repeated over frames ([S1] sv3d_p.yaml vector embedders;
   [P1] ``add_angle_proj`` layout).
6. **Sampler** [S1] (:func:`edm_scheduler`: diffusers' ``EDMEulerScheduler``): EDM v-prediction
   preconditioning, Karras sigmas σmax 700, σmin 0.002, ρ 7 plus a final 0, Euler steps with churn 0,
   50 steps (the port uses 25 [P1]), initial latent ``randn · √(1 + σmax²)``.
7. **Guidance** [S1] ``TrianglePredictionGuider`` (:func:`triangle_guidance`): per-frame scale
   ``min + (max − min) · 2|v − round v|``, ``v = f/20`` — 1.0 at frames 0 and 20, 2.5 at frame 10; the
   unconditional branch zeroes **only** ``crossattn`` and ``concat``, the vector is kept [S1]; the
   batch is ``[uncond, cond]`` as sgm's guider concatenates it. sgm guides the denoised latent; gen2sm
   guides the v-prediction, the same thing (:meth:`SV3DGenerator.guided_prediction`).
8. **Decoding** — each frame on its own by the (2D, not temporal) ``AutoencoderKL`` at
   ``z / 0.18215`` [S1] (the port's SD-style VAE [P1]); ``(x + 1) / 2`` clamped to [0, 1]. sgm
   overwrites frame 20 with the input; the port does not [P1]: gen2sm keeps the generated frame.
9. **Framing** — every frame goes through :func:`gen2sm.generators.base.frame_views` (white
   background, the training FOV 33.8° as quoted in #342 — **unverified**), its viewpoint becoming the
   looked-at camera's; :func:`~gen2sm.generators.base.declared_meta` writes the meta.

Weights folder: the [P1] diffusers layout (``unet/``, ``vae/``, ``image_encoder/``; optionally
``feature_extractor/``, ``scheduler/`` and ``model_index.json``, which are not needed), loaded by
:meth:`SV3DGenerator.from_pretrained`. Licence: the SV3D weights are under the Stability AI
Non-Commercial Community License (``LICENSE-SV3D``; the current Hub card names the Stability AI
Community License), the sgm code is MIT [S1].

Azimuth direction: SV3D's azimuth turns as gen2sm's does (counter-clockwise seen from +z, the camera
moving along its own +x as the azimuth grows), so the orbit's azimuths are gen2sm azimuths as they
are. Evidence: Stability-AI/generative-models ``scripts/demo/sv3d_helpers.py`` ``plot_3D`` draws the
trajectory it is given with gen2sm's camera formula (``cos(elev) cos(azim), cos(elev) sin(azim),
sin(elev)``, z up), and the SV3D demo GIF of that repository (``assets/sv3d.gif``) shows the orbit
turning that way. Unconfirmed (no source states it): the 33.8° FOV; whether the port's SD-1.5 VAE
equals SV3D's own first stage.

diffusers and transformers are imported on first use: ``import gen2sm.generators.sv3d`` is cheap.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from gen2sm._checks import check_elevation, check_positive_int
from gen2sm.backbones.base import resolve_device, resolve_dtype
from gen2sm.backbones.zero123_io import CLIP_MEAN, CLIP_STD  # sgm's FrozenOpenCLIPImageEmbedder's ([S1] encoders/modules.py)
from gen2sm.generators.base import (
    Generator,
    GeneratorOutput,
    declared_meta,
    frame_views,
)
from gen2sm.generators.layouts import SV3D_FRAMES, sv3d_orbit

__all__ = [
    "LATENT_SCALE",
    "LICENSE",
    "SV3DCameraMixin",
    "SV3DGenerator",
    "SV3DUNetSpatioTemporalConditionModel",  # noqa: F822 (module __getattr__: built on first use)
    "camera_ids",
    "check_components",
    "clip_input",
    "edm_scheduler",
    "random_components",
    "sv3d_unet_class",
    "triangle_guidance",
]

#: SV3D's latent scale factor: the UNet's latents are ``0.18215 ×`` the VAE's ([S1] sv3d_p.yaml ``scale_factor``)
LATENT_SCALE = 0.18215
#: EDM discretisation of SV3D ([S1] sv3d_p.yaml ``EDMDiscretization``)
SIGMA_MIN, SIGMA_MAX, RHO = 0.002, 700.0, 7.0
#: the licence of the SV3D weights ([S1] model_licenses/LICENSE-SV3D, Hub stabilityai/sv3d card)
LICENSE = (
    "Stability AI Non-Commercial Community License (SV3D weights, LICENSE-SV3D; the current Hub card names the "
    "Stability AI Community License); sgm code MIT"
)
#: the components a [P1]-layout folder must hold
_REQUIRED = ("unet", "vae", "image_encoder")


# -- the UNet ---------------------------------------------------------------------------------------
_UNET_CLASS: type | None = None
_UNET_DOC = "SV3D_p's video UNet: diffusers' stock spatio-temporal UNet with a per-frame camera vector (SV3DCameraMixin)."


class SV3DCameraMixin:
    """What :class:`SV3DUNetSpatioTemporalConditionModel` adds to diffusers' stock spatio-temporal UNet.

    ``forward(sample, timestep, encoder_hidden_states, added_time_ids)`` takes ``added_time_ids`` of
    shape ``(B, F, 3)``: per frame ``[cond_aug, polar, azimuth]`` (radians, :func:`camera_ids`). It
    runs the installed diffusers' own ``UNetSpatioTemporalConditionModel.forward`` [D1] (``sample``
    ``(B, F, C, H, W)``, ``encoder_hidden_states`` ``(B, 1, D)`` repeated per frame,
    ``image_only_indicator`` zeros) and changes one thing: the embedding every down, mid and up block
    gets as ``temb`` is :meth:`frame_embedding`, one per frame, in place of the stock one (one per batch
    item, repeated over the frames). It is swapped in by a forward pre-hook on each block, held for the
    one call; the stock forward is given zero ids of its own ``(B, n)`` layout, whose embedding the
    hooks discard.
    """

    def camera_embedding(self, added_time_ids: torch.Tensor) -> torch.Tensor:
        """The per-frame sinusoids ``[cond_aug d | polar 2d | azimuth 2d]``, ``(B·F, 5d)`` float32.

        Each a ``[cos | sin]`` sinusoid of the raw value, frequencies ``exp(−ln 1e4 · i / half)``
        (sgm ``timestep_embedding`` [S1] = diffusers ``Timesteps(…, flip_sin_to_cos=True,
        downscale_freq_shift=0)``), ``d = addition_time_embed_dim``; rows in ``(b, f)`` order.

        Raises:
            ValueError: ``added_time_ids`` is not ``(B, F, 3)`` or the config is not SV3D_p's layout.
        """
        from diffusers.models.embeddings import get_timestep_embedding

        d = int(self.config.addition_time_embed_dim)
        if int(self.config.projection_class_embeddings_input_dim) != 5 * d or d % 2:
            raise ValueError(
                f"SV3D_p's UNet needs projection_class_embeddings_input_dim = 5 * addition_time_embed_dim with an "
                f"even addition_time_embed_dim (the [P1] layout: 1280 = 256 + 512 + 512), got "
                f"{self.config.projection_class_embeddings_input_dim} and {d}"
            )
        if added_time_ids.ndim != 3 or added_time_ids.shape[-1] != 3:
            raise ValueError(f"added_time_ids must be (B, F, 3) [cond_aug, polar, azimuth], got {tuple(added_time_ids.shape)}")
        ids = added_time_ids.reshape(-1, 3).float()
        aug = self.add_time_proj(ids[:, 0])  # the stock Timesteps(d, True, 0)
        polar = get_timestep_embedding(ids[:, 1], 2 * d, flip_sin_to_cos=True, downscale_freq_shift=0)
        azimuth = get_timestep_embedding(ids[:, 2], 2 * d, flip_sin_to_cos=True, downscale_freq_shift=0)
        return torch.cat([aug, polar, azimuth], dim=-1)

    def frame_embedding(self, timestep: torch.Tensor | float, added_time_ids: torch.Tensor, sample: torch.Tensor) -> torch.Tensor:
        """The embedding every block gets, ``(B·F, time_embed_dim)``, in ``(b, f)`` row order.

        The time embedding of ``timestep`` (one per batch item, repeated over the ``F`` frames, as
        stock) plus ``add_embedding`` (Linear → SiLU → Linear) of :meth:`camera_embedding`, per frame.
        """
        batch, frames = sample.shape[:2]
        t = timestep if torch.is_tensor(timestep) else torch.tensor([float(timestep)], dtype=torch.float32)
        t = t.reshape(-1).to(sample.device).expand(batch)
        emb = self.time_embedding(self.time_proj(t).to(dtype=sample.dtype))
        emb = emb.repeat_interleave(frames, dim=0, output_size=batch * frames)
        if tuple(added_time_ids.shape[:2]) != (batch, frames):
            raise ValueError(f"added_time_ids must be (B, F, 3) = ({batch}, {frames}, 3), got {tuple(added_time_ids.shape)}")
        return emb + self.add_embedding(self.camera_embedding(added_time_ids.to(sample.device)).to(emb.dtype))

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | float, encoder_hidden_states: torch.Tensor,
                added_time_ids: torch.Tensor, return_dict: bool = True) -> Any:
        """The stock forward [D1] with :meth:`frame_embedding` as every block's ``temb`` (class docstring).

        Args:
            sample: ``(B, F, in_channels, H, W)``.
            timestep: ``c_noise`` (a 0-d or ``(1,)``/``(B,)`` tensor, or a float).
            encoder_hidden_states: ``(B, 1, cross_attention_dim)``.
            added_time_ids: ``(B, F, 3)`` per-frame ``[cond_aug, polar, azimuth]``.
            return_dict: return a ``UNetSpatioTemporalConditionOutput`` (else a tuple).

        Returns:
            ``(B, F, out_channels, H, W)`` (in ``.sample``).

        Raises:
            RuntimeError: the installed diffusers no longer hands every block its ``temb`` by keyword.
        """
        emb = self.frame_embedding(timestep, added_time_ids, sample)
        blocks = [*self.down_blocks, self.mid_block, *self.up_blocks]
        swapped = []

        def per_frame(block: torch.nn.Module, args: tuple, kwargs: dict) -> tuple[tuple, dict]:
            if not torch.is_tensor(kwargs.get("temb")) or kwargs["temb"].shape != emb.shape:
                raise RuntimeError(f"{type(block).__name__} was not given temb={tuple(emb.shape)} by keyword: the installed "
                                   "diffusers' UNetSpatioTemporalConditionModel.forward differs from the one SV3D's UNet wraps")
            swapped.append(block)
            return args, {**kwargs, "temb": emb}

        handles = [b.register_forward_pre_hook(per_frame, with_kwargs=True, prepend=True) for b in blocks]
        try:
            n_ids = int(self.config.projection_class_embeddings_input_dim) // int(self.config.addition_time_embed_dim)
            out = super().forward(sample, timestep, encoder_hidden_states, emb.new_zeros(sample.shape[0], n_ids),
                                  return_dict=return_dict)
        finally:
            for h in handles:
                h.remove()
        if len(swapped) != len(blocks):
            raise RuntimeError(f"{len(swapped)} of the UNet's {len(blocks)} blocks got the per-frame embedding")
        return out


def sv3d_unet_class() -> type:
    """The class :class:`SV3DUNetSpatioTemporalConditionModel` (built on first use: it imports diffusers).

    diffusers' stock ``UNetSpatioTemporalConditionModel`` [D1] with :class:`SV3DCameraMixin` in front:
    it changes **only** the additional embedding. The stock model embeds its ``added_time_ids``
    ``(B, n)`` once per batch item, every id at the width ``addition_time_embed_dim``, and repeats the
    sum over the frames; SV3D_p's vector is **per frame** and its angles are twice as wide ([S1]
    sv3d_p.yaml: ``cond_aug`` → 256, ``polars_rad`` → 512, ``azimuths_rad`` → 512; [P1]
    ``add_angle_proj = Timesteps(2 · addition_time_embed_dim)``). Its config, weights, forward and
    every block are the stock ones, so it loads a [P1] ``unet/`` folder
    (``projection_class_embeddings_input_dim = 5 · addition_time_embed_dim``, 1280 at the real size)
    unchanged; the class name is the port's, which its ``config.json`` names.
    """
    global _UNET_CLASS
    if _UNET_CLASS is None:
        from diffusers import UNetSpatioTemporalConditionModel

        _UNET_CLASS = type("SV3DUNetSpatioTemporalConditionModel", (SV3DCameraMixin, UNetSpatioTemporalConditionModel),
                           {"__module__": __name__, "__doc__": _UNET_DOC})
    return _UNET_CLASS


def __getattr__(name: str) -> Any:
    if name == "SV3DUNetSpatioTemporalConditionModel":
        return sv3d_unet_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# -- sampler pieces -----------------------------------------------------------------------------------
def edm_scheduler(steps: int | None = None) -> Any:
    """SV3D's sampler: diffusers' ``EDMEulerScheduler`` with sgm's EDM settings [S1], set to ``steps`` when given.

    ``sigma_data = 1`` with ``prediction_type="v_prediction"`` makes its preconditioning sgm's
    ``VScalingWithEDMcNoise``: ``c_skip = 1/(σ²+1)``, ``c_out = −σ/√(σ²+1)``, ``c_in = 1/√(σ²+1)``
    (``scale_model_input``) and the UNet's timestep ``c_noise = ¼ ln σ`` (``timesteps``); the denoised
    latent is ``D(x, σ) = c_skip · x + c_out · F([c_in · x | concat], c_noise)``. Its Karras sigmas are
    ``σ_i = (σmax^(1/ρ) + i/(n−1) · (σmin^(1/ρ) − σmax^(1/ρ)))^ρ``, ``i = 0 … n−1``, with σmax 700,
    σmin 0.002, ρ 7, then a final 0 (sgm's ``EDMDiscretization`` with ``append_zero``), float32 like
    sgm's; ``step`` with its default ``s_churn = 0`` is sgm's ``EulerEDMSampler`` step
    ``x + (σ_next − σ) (x − D) / σ``; ``init_noise_sigma = √(1 + σmax²)``.

    Example:
        >>> s = edm_scheduler(50)
        >>> round(float(s.sigmas[0]), 3), round(float(s.sigmas[-2]), 6), float(s.sigmas[-1]), len(s.sigmas)
        (700.0, 0.002, 0.0, 51)
    """
    from diffusers import EDMEulerScheduler

    scheduler = EDMEulerScheduler(sigma_min=SIGMA_MIN, sigma_max=SIGMA_MAX, sigma_data=1.0, sigma_schedule="karras",
                                  prediction_type="v_prediction", rho=RHO)
    if steps is not None:
        scheduler.set_timesteps(check_positive_int(steps, "steps", integral_floats=False))
    return scheduler


def triangle_guidance(frames: int = SV3D_FRAMES, max_scale: float = 2.5, min_scale: float = 1.0) -> torch.Tensor:
    """Per-frame guidance scales of SV3D's ``TrianglePredictionGuider``, ``(frames,)`` float64.

    ``scale_f = min + (max − min) · 2 |v − floor(v + ½)|`` with ``v = linspace(0, 1, frames)`` (period 1)
    ([S1] guiders.py ``TrianglePredictionGuider(max_scale=2.5, num_frames=21, min_scale=1)``): 1.0 at
    frames 0 and 20, 2.5 at frame 10 (the port's own triangle differs [P1]).

    Example:
        >>> g = triangle_guidance()
        >>> float(g[0]), float(g[10]), float(g[20])
        (1.0, 2.5, 1.0)
    """
    frames = check_positive_int(frames, "frames", integral_floats=False)
    v = torch.linspace(0.0, 1.0, frames, dtype=torch.float64)
    return min_scale + (max_scale - min_scale) * 2.0 * (v - torch.floor(v + 0.5)).abs()


def camera_ids(elevation: Any, azimuth: Any, cond_aug: float = 1e-5) -> torch.Tensor:
    """SV3D_p's per-frame vector inputs ``[cond_aug, polar, azimuth]``, ``(F, 3)`` float64, radians.

    ``polar = deg2rad(90 − elevation)`` (colatitude) and ``azimuth = deg2rad((az − az[−1]) mod 360)``
    in [0, 2π), relative to the **last** frame, the input (#379, author; [S1]
    simple_video_sample.py).

    Args:
        elevation: ``(F,)`` absolute elevations, degrees.
        azimuth: ``(F,)`` azimuths, degrees (any origin: made relative to the last frame).
        cond_aug: the noise level of the conditioning image (SV3D: 1e-5).

    Example:
        >>> ids = camera_ids([0.0, 30.0], [90.0, 0.0])
        >>> [round(float(v), 6) for v in ids[0]], round(float(ids[1, 1]), 6)
        ([1e-05, 1.570796, 1.570796], 1.047198)
    """
    el = torch.as_tensor(elevation, dtype=torch.float64).reshape(-1)
    az = torch.as_tensor(azimuth, dtype=torch.float64).reshape(-1)
    if el.numel() != az.numel() or el.numel() == 0:
        raise ValueError(f"give one elevation per azimuth, got {el.numel()} and {az.numel()}")
    polar = torch.deg2rad(90.0 - el)
    rel = torch.deg2rad(torch.remainder(az - az[-1], 360.0))
    return torch.stack([torch.full_like(el, float(cond_aug)), polar, rel], dim=-1)


def clip_input(x: torch.Tensor, size: int = 224) -> torch.Tensor:
    """sgm's OpenCLIP image preprocessing: ``[-1, 1]`` images → normalised ``(B, 3, size, size)``.

    The kornia calls of [S1] encoders/modules.py ``FrozenOpenCLIPImageEmbedder.preprocess``:
    ``kornia.geometry.resize(x, (size, size), interpolation="bicubic", align_corners=True,
    antialias=True)`` (when the image shrinks, a Gaussian blur of ``σ = max((factor − 1)/2, 0.001)``
    per axis first), ``(x + 1)/2``, then ``kornia.enhance.normalize`` with the OpenAI CLIP mean/std;
    no crop.

    Args:
        x: ``(B, 3, H, W)`` in ``[-1, 1]``.
        size: the CLIP input side (224 for ViT-H/14).
    """
    import kornia

    out = kornia.geometry.resize(x, (size, size), interpolation="bicubic", align_corners=True, antialias=True)
    mean = torch.tensor(CLIP_MEAN, dtype=x.dtype, device=x.device)
    std = torch.tensor(CLIP_STD, dtype=x.dtype, device=x.device)
    return kornia.enhance.normalize((out + 1.0) / 2.0, mean, std)


# -- tiny random components ---------------------------------------------------------------------------
def random_components(size: str = "tiny", seed: int = 0, dtype: torch.dtype = torch.float32) -> tuple[Any, Any, Any]:
    """Randomly initialised stock SV3D_p-shaped components ``(unet, vae, image_encoder)``.

    ``"tiny"`` satisfies the tiny-model constraints: UNet in 8 = 2 × 4 VAE latent
    channels, out 4, blocks (32, 64) (GroupNorm 32), heads (2, 4) dividing them, cross-attention 32 =
    the CLIP projection, ``addition_time_embed_dim`` d = 16 and projection 5d = 80, a 8² latent, 21
    frames; a 4×-downsampling VAE (32 px images); a 2-layer CLIP tower at 224 px with patch 32. The
    weights are seeded by ``seed`` without touching the global RNG state.
    """
    from diffusers import AutoencoderKL
    from transformers import CLIPVisionConfig, CLIPVisionModelWithProjection

    if size != "tiny":
        raise ValueError(f"size must be 'tiny' (the only random SV3D size), got {size!r}")
    cls = sv3d_unet_class()
    with torch.random.fork_rng():
        torch.manual_seed(int(seed))
        d = 16
        unet = cls(
            sample_size=8, in_channels=8, out_channels=4,
            down_block_types=("CrossAttnDownBlockSpatioTemporal", "DownBlockSpatioTemporal"),
            up_block_types=("UpBlockSpatioTemporal", "CrossAttnUpBlockSpatioTemporal"),
            block_out_channels=(32, 64), addition_time_embed_dim=d, projection_class_embeddings_input_dim=5 * d,
            layers_per_block=1, cross_attention_dim=32, num_attention_heads=(2, 4), num_frames=SV3D_FRAMES,
        )
        vae = AutoencoderKL(
            in_channels=3, out_channels=3, latent_channels=4, block_out_channels=(32, 32, 32), layers_per_block=1,
            down_block_types=("DownEncoderBlock2D",) * 3, up_block_types=("UpDecoderBlock2D",) * 3,
            norm_num_groups=32, sample_size=32, scaling_factor=LATENT_SCALE,
        )
        image_encoder = CLIPVisionModelWithProjection(CLIPVisionConfig(
            hidden_size=32, intermediate_size=37, projection_dim=32, num_hidden_layers=2, num_attention_heads=4,
            image_size=224, patch_size=32,
        ))
    if dtype != torch.float32:
        for m in (unet, vae, image_encoder):
            m.to(dtype=dtype)
    return unet, vae, image_encoder


def _vae_factor(vae: Any) -> int:
    return 2 ** (len(vae.config.block_out_channels) - 1)


def check_components(unet: Any, vae: Any, image_encoder: Any) -> None:
    """Raise a ValueError naming the SV3D_p component that does not fit the others (the tiny-model constraints of random_components)."""
    uc = unet.config
    lat = int(vae.config.latent_channels)
    if int(uc.in_channels) != 2 * lat or int(uc.out_channels) != lat:
        raise ValueError(f"unet: SV3D needs in_channels = 2 x the VAE's {lat} latent channels and out_channels = {lat}, "
                         f"got {uc.in_channels} and {uc.out_channels}")
    d = int(uc.addition_time_embed_dim)
    if int(uc.projection_class_embeddings_input_dim) != 5 * d or d % 2:
        raise ValueError(
            f"unet: projection_class_embeddings_input_dim must be 5 x addition_time_embed_dim (even) for SV3D_p's per-frame "
            f"[cond_aug | polar | azimuth] vector (1280 = 256 + 512 + 512), got {uc.projection_class_embeddings_input_dim} "
            f"and {d}; an SVD (768) or SV3D_u (256) UNet is not SV3D_p"
        )
    cross = uc.cross_attention_dim if isinstance(uc.cross_attention_dim, int) else uc.cross_attention_dim[0]
    if int(cross) != int(image_encoder.config.projection_dim):
        raise ValueError(f"image_encoder: its projection_dim {image_encoder.config.projection_dim} must equal the unet's "
                         f"cross_attention_dim {cross}")
    if uc.sample_size is None:
        raise ValueError("unet: its config has no sample_size (SV3D_p: 72, the 576-px latent)")


# -- the generator ----------------------------------------------------------------------------------
class SV3DGenerator(Generator):
    """SV3D_p's 21-frame orbit of the reference as the intermediate views (module docstring).

    Args:
        unet: :class:`SV3DUNetSpatioTemporalConditionModel` (8 in, 4 out channels, projection 5d).
        vae: diffusers ``AutoencoderKL`` (4 latent channels; decoded at ``z / 0.18215``).
        image_encoder: transformers ``CLIPVisionModelWithProjection`` (projection = cross-attention dim).
        steps: Euler steps (sgm: 50 [S1]; the port: 25 [P1]).
        guidance_max: the triangle guidance's peak, at frame 10 ([S1]: 2.5).
        guidance_min: its value at frames 0 and 20 ([S1]: 1.0).
        cond_aug: noise level added to the conditioning image and given to the model ([S1]: 1e-5).
        elevations: ``None`` — one orbit at the reference's elevation; else one absolute elevation or
            a list of 21 (degrees, frame 20 being the input's).
        fov: the generator's field of view for the framing, degrees (33.8° as the asker of #342
            quotes the training renders; **unverified**).
        seed: seed of every draw (the conditioning noise, then the initial latent), its own generator.
        decode_chunk: frames per VAE decoder call.
        info: provenance recorded in :meth:`identity` (``source``).
    """

    @property
    def license(self) -> str:  # type: ignore[override]
        """The weights' licence: :data:`LICENSE`, or ``info["license"]`` (random weights: none)."""
        return str(self.info.get("license", LICENSE))

    def __init__(
        self,
        unet: Any,
        vae: Any,
        image_encoder: Any,
        steps: int = 50,
        guidance_max: float = 2.5,
        guidance_min: float = 1.0,
        cond_aug: float = 1e-5,
        elevations: float | Sequence[float] | None = None,
        fov: float = 33.8,
        seed: int = 0,
        decode_chunk: int = 7,
        info: dict | None = None,
    ) -> None:
        check_components(unet, vae, image_encoder)
        self.unet, self.vae, self.image_encoder = unet, vae, image_encoder
        for m in (unet, vae, image_encoder):
            m.requires_grad_(False)
            m.eval()
        self.steps = check_positive_int(steps, "steps", integral_floats=False)
        self.guidance_max, self.guidance_min = float(guidance_max), float(guidance_min)
        self.cond_aug = float(cond_aug)
        if not (math.isfinite(self.cond_aug) and self.cond_aug >= 0.0):
            raise ValueError(f"cond_aug must be a finite non-negative noise level, got {cond_aug}")
        if elevations is not None:  # one value or 21 (a list, a tuple or Hydra's ListConfig)
            elevations = [float(e) for e in (elevations if hasattr(elevations, "__iter__") else [elevations])]
            sv3d_orbit(elevations)  # validates: one value or 21, each within [-90, 90]
        self.elevations = elevations
        if not (0.0 < float(fov) < 180.0):
            raise ValueError(f"fov must be in (0, 180) degrees, got {fov}")
        self.fov = float(fov)
        self.seed = int(seed)
        self.decode_chunk = check_positive_int(decode_chunk, "decode_chunk", integral_floats=False)
        self.info = dict(info or {})

    # -- construction -------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(cls, path: str | os.PathLike, dtype: torch.dtype | str = "float32", device: torch.device | str = "auto",
                        **kwargs: Any) -> SV3DGenerator:
        """Load a LOCAL diffusers-format SV3D_p folder in the [P1] layout.

        The folder holds ``unet/`` (``config.json`` naming ``SV3DUNetSpatioTemporalConditionModel``,
        a stock ``UNetSpatioTemporalConditionModel`` config with projection 1280 = 5 × 256), ``vae/``
        (``AutoencoderKL``) and ``image_encoder/`` (``CLIPVisionModelWithProjection``), each with its
        weights; ``feature_extractor/``, ``scheduler/`` and ``model_index.json`` may be there and are
        not needed (the preprocessing is :func:`clip_input`, the sampler :func:`edm_scheduler`).
        Convert ``sv3d_p.safetensors`` with chenguolin/sv3d-diffusers' ``convert/convert_sv3d.py`` (or
        use that repository's Hub copy).

        Args:
            path: the folder.
            dtype: dtype of every component (``"float32"``, ``"fp16"``, ``"bf16"`` or a torch dtype).
            device: device of every component; ``"auto"`` picks CUDA when available.
            **kwargs: the settings of :class:`SV3DGenerator`.

        Raises:
            ValueError: the folder or a component is missing or does not fit (one message naming it and
                what to do).
        """
        from diffusers import AutoencoderKL
        from transformers import CLIPVisionModelWithProjection

        dtype, dev = resolve_dtype(dtype), resolve_device(device)
        root = Path(os.path.expanduser(str(path)))
        hint = ("convert sv3d_p.safetensors to the diffusers layout (e.g. chenguolin/sv3d-diffusers' "
                "convert/convert_sv3d.py, or that repository's Hub copy) and pass generator.path=DIR")
        if not root.is_dir():
            raise ValueError(f"SV3D_p folder '{root}' does not exist; {hint}")
        missing = [f"{sub}/config.json" for sub in _REQUIRED if not (root / sub / "config.json").is_file()]
        missing += [f"{sub}/ weights" for sub in _REQUIRED if (root / sub / "config.json").is_file()
                    and not any(p.suffix in (".safetensors", ".bin") for p in (root / sub).iterdir())]
        if missing:
            raise ValueError(f"'{root}' is not a complete diffusers-format SV3D_p folder: missing {', '.join(missing)}; {hint}")
        sched = root / "scheduler" / "scheduler_config.json"
        if sched.is_file():
            try:
                pred = json.loads(sched.read_text()).get("prediction_type")
            except json.JSONDecodeError:
                pred = None
            if pred not in (None, "v_prediction"):
                warnings.warn(f"{sched} says prediction_type={pred!r}; SV3D is v-prediction and gen2sm's sampler assumes it",
                              stacklevel=2)
        try:
            unet = sv3d_unet_class().from_pretrained(str(root / "unet"), torch_dtype=dtype, local_files_only=True)
            vae = AutoencoderKL.from_pretrained(str(root / "vae"), torch_dtype=dtype, local_files_only=True)
            image_encoder = CLIPVisionModelWithProjection.from_pretrained(str(root / "image_encoder"), dtype=dtype,
                                                                          local_files_only=True)
        except OSError as exc:
            raise ValueError(f"cannot load the SV3D_p folder '{root}': {exc}; {hint}") from exc
        for m in (unet, vae, image_encoder):
            m.to(device=dev)  # already in dtype (loaded with it)
        return cls(unet, vae, image_encoder, info={"source": str(root)}, **kwargs)

    @classmethod
    def random(cls, size: str = "tiny", seed: int = 0, dtype: torch.dtype | str = "float32", device: torch.device | str = "cpu",
               **kwargs: Any) -> SV3DGenerator:
        """A randomly initialised SV3D_p (:func:`random_components`) for CPU smoke runs; its views are noise.

        ``seed`` seeds the weights and (unless ``kwargs`` give another) the sampling.
        """
        dtype, dev = resolve_dtype(dtype), resolve_device(device)
        unet, vae, image_encoder = random_components(size, seed, dtype)
        for m in (unet, vae, image_encoder):
            m.to(device=dev)
        kwargs.setdefault("seed", seed)
        return cls(unet, vae, image_encoder, info={"source": f"random:{size}:{seed}", "license": "n/a (random weights)"}, **kwargs)

    # -- properties ---------------------------------------------------------------------------------
    @property
    def device(self) -> torch.device:
        return next(self.unet.parameters()).device

    @property
    def dtype(self) -> torch.dtype:
        return next(self.unet.parameters()).dtype

    @property
    def image_size(self) -> int:
        """The model's image side: ``sample_size ×`` the VAE factor (72 × 8 = 576 real)."""
        return int(self.unet.config.sample_size) * _vae_factor(self.vae)

    def identity(self) -> dict[str, Any]:
        return {
            **super().identity(),
            "source": str(self.info.get("source", "components")),
            "steps": self.steps,
            "guidance": [self.guidance_min, self.guidance_max],
            "cond_aug": self.cond_aug,
            "elevations": self.elevations,
            "fov": self.fov,
            "seed": self.seed,
            "dtype": str(self.dtype).replace("torch.", ""),
        }

    # -- the model ----------------------------------------------------------------------------------
    def model_input(self, image: torch.Tensor) -> torch.Tensor:
        """The reference image as SV3D's input: ``(1, 3, S_m, S_m)`` float32 in ``[-1, 1]``, CPU.

        ``image`` ``(3, S, S)`` in [0, 1] on white (:attr:`gen2sm.images.View.image`); resized to the
        model size with PIL LANCZOS (as [S1] resizes to 576) when it differs, then ``2x − 1`` [S1].
        """
        x = torch.as_tensor(image).detach().float().cpu()
        if x.ndim != 3 or x.shape[0] != 3:
            raise ValueError(f"the reference image must be (3, S, S), got {tuple(x.shape)}")
        s = self.image_size
        if tuple(x.shape[-2:]) != (s, s):
            import numpy as np
            from PIL import Image

            arr = (x.clamp(0, 1).permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
            arr = np.asarray(Image.fromarray(arr).resize((s, s), Image.Resampling.LANCZOS))
            x = torch.from_numpy(arr.copy()).permute(2, 0, 1).float() / 255.0
        return (x.clamp(0, 1) * 2.0 - 1.0)[None]

    @torch.no_grad()
    def condition(self, x: torch.Tensor, generator: torch.Generator) -> dict[str, torch.Tensor]:
        """SV3D's image conditioning of ``x`` ``(1, 3, S_m, S_m)`` in ``[-1, 1]`` ([S1]).

        Returns:
            ``{"crossattn": (1, 1, D)`` CLIP ``image_embeds`` of the **clean** image (:func:`clip_input`),
            ``"concat": (1, 4, h, w)`` the VAE posterior **mode** of ``x + cond_aug · randn`` (drawn
            by ``generator`` on the CPU), **unscaled**}, in the model dtype on its device.
        """
        dev, dt = self.device, self.dtype
        pixel = clip_input(x.float(), int(self.image_encoder.config.image_size))
        crossattn = self.image_encoder(pixel_values=pixel.to(device=dev, dtype=dt)).image_embeds[:, None, :]
        noise = torch.randn(x.shape, generator=generator, dtype=torch.float32)
        noisy = (x.float() + self.cond_aug * noise).to(device=dev, dtype=dt)
        concat = self.vae.encode(noisy).latent_dist.mode()
        return {"crossattn": crossattn, "concat": concat}

    def guided_prediction(self, x_in: torch.Tensor, t: torch.Tensor, cond: dict[str, torch.Tensor], ids: torch.Tensor,
                          scale: torch.Tensor) -> torch.Tensor:
        """The guided v-prediction ``F_u + scale_f (F_c − F_u)``, ``(F, 4, h, w)`` float32 ([S1] guider).

        One UNet call on the batch ``[uncond, cond]`` at the scaled input ``x_in = c_in · x`` and the
        timestep ``t = c_noise`` (:func:`edm_scheduler`): the uncond row has zero ``crossattn`` and
        ``concat`` and the **same** vector ``ids`` ``(F, 3)``; per frame ``f`` the scale ``scale[f]``.
        sgm guides the denoised latents, ``D_u + s (D_c − D_u)``; as ``D = c_skip x + c_out F`` with the
        same ``c_skip x`` and ``c_out`` in both rows, that is the ``D`` of this guided ``F``, which the
        scheduler's ``step`` computes.
        """
        dev, dt = self.device, self.dtype
        concat = cond["concat"].expand(x_in.shape[0], -1, -1, -1)
        noisy = x_in.to(device=dev, dtype=dt)
        sample = torch.stack([torch.cat([noisy, torch.zeros_like(concat)], dim=1), torch.cat([noisy, concat], dim=1)])
        context = torch.cat([torch.zeros_like(cond["crossattn"]), cond["crossattn"]])
        vector = ids.to(device=dev, dtype=torch.float32)[None].expand(2, -1, -1)
        t = torch.as_tensor(t, dtype=torch.float32).reshape(1).to(dev)
        out = self.unet(sample, t, encoder_hidden_states=context, added_time_ids=vector).sample.float()
        s = scale.to(device=out.device, dtype=torch.float32).view(-1, 1, 1, 1)
        return out[0] + s * (out[1] - out[0])

    @torch.no_grad()
    def sample(self, image: torch.Tensor, elevation: Any, azimuth: Any, progress: bool = False) -> torch.Tensor:
        """The 21 frames of SV3D_p from ``image`` at the orbit ``(elevation, azimuth)`` (degrees).

        Args:
            image: ``(3, S, S)`` in [0, 1], the object on white (the last frame's view).
            elevation: ``(F,)`` absolute elevations, degrees.
            azimuth: ``(F,)`` azimuths, degrees, the last the input's.
            progress: a tqdm bar over the steps.

        Returns:
            ``(F, 3, S_m, S_m)`` float32 in [0, 1] on the CPU, the model size.
        """
        from tqdm.auto import tqdm

        g = torch.Generator().manual_seed(self.seed)
        x_in = self.model_input(image)
        cond = self.condition(x_in, g)
        ids = camera_ids(elevation, azimuth, self.cond_aug)
        frames = ids.shape[0]
        scale = triangle_guidance(frames, self.guidance_max, self.guidance_min)
        scheduler = edm_scheduler(self.steps)
        latent = int(self.unet.config.sample_size)
        shape = (frames, int(self.unet.config.out_channels), latent, latent)
        x = (torch.randn(shape, generator=g, dtype=torch.float32) * float(scheduler.init_noise_sigma)).to(self.device)
        for t in tqdm(scheduler.timesteps, disable=not progress, desc="SV3D", leave=False):
            v = self.guided_prediction(scheduler.scale_model_input(x, t), t, cond, ids, scale)
            x = scheduler.step(v, t, x, generator=g).prev_sample  # Euler, churn 0 [S1] EulerEDMSampler
        out = []
        for k in range(0, frames, self.decode_chunk):
            z = (x[k:k + self.decode_chunk] / LATENT_SCALE).to(device=self.device, dtype=self.dtype)
            out.append(self.vae.decode(z).sample.float().cpu())
        return ((torch.cat(out) + 1.0) / 2.0).clamp(0.0, 1.0)

    def generate(self, backbone: Any, view: Any, elevation: float | None, progress: bool = False) -> GeneratorOutput:
        """SV3D_p's orbit of ``view`` framed for ``backbone`` (module docstring).

        Args:
            backbone: the scoring backbone; ``backbone.capabilities.image_size`` sets the framing.
            view: the reference :class:`gen2sm.images.View`.
            elevation: the reference camera's absolute elevation, degrees (required: SV3D_p needs it).
            progress: a progress bar over the sampler steps.

        Returns:
            21 views: ``images`` ``(21, 3, S, S)`` in [0, 1] (``S`` the backbone's size), the looked-at
            viewpoints of the framed frames, frame 20 being the input's (azimuth ≈ 0).

        Raises:
            ValueError: ``elevation`` is None or outside [-90, 90].
        """
        if elevation is None:
            raise ValueError(
                "generator=sv3d needs the reference's elevation (SV3D_p is told every frame's absolute elevation): give "
                "--ref-elevation DEGREES or estimate it with elevation=one2345"
            )
        check_elevation(elevation, "reference elevation")
        el, az = sv3d_orbit(self.elevations if self.elevations is not None else float(elevation))
        frames = self.sample(view.image, el, az, progress=progress)
        images, f_el, f_az = frame_views(frames, el, az, fov=self.fov, size=int(backbone.capabilities.image_size), background=255)
        return GeneratorOutput(images, f_el, f_az, declared_meta(view, f_el, f_az))
