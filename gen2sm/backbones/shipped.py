r"""The shipped model's definition: architecture, schedule, folder writer and loader.

gen2sm's own small Zero123-style model — pixel space, camera pathways, v-prediction — is run by
:class:`gen2sm.backbones.pixel.PixelBackbone`; this module defines the one the package ships and
``gen2sm train`` trains (config ``backbone=shipped``).

What it is (the model card of the shipped weights is ``gen2sm/assets/shipped/README.md``):

* **pixel space**: the "latent" is the image itself, ``2 x - 1`` at ``32 × 32`` (no VAE, scale 1);
  the condition image enters as ``c_concat`` in the same form;
* **no CLIP and no cross-attention**: the camera reaches the UNet through the pathways of
  :mod:`gen2sm.backbones.pathways`. The **shipped** model (``SHIPPED_PATHWAYS``) has Plücker ray maps
  and the depth splat — the condition forward-splatted into the target camera with the depth of its
  own small depth network (``depth/``), plus visibility and source coordinates — concatenated to the
  input (``[x_t (3), condition (3), rays (6), splat (6)]`` = 18 channels), and FiLM of every ResNet
  block from Zero123's 4-d camera vector (``class_embed_type="projection"``). The default of
  :func:`build_shipped_unet` and of the from-scratch recipe ``shipped_warp`` (``gen2sm/training/recipes/shipped_warp.yaml``) is the
  input with the proxy-sphere warp instead of the splat (``SHIPPED_PROVENANCE``, 16 channels),
  which needs no depth network;
* **schedule**: Stable Diffusion's scaled-linear betas rescaled to zero terminal SNR
  (diffusers ``rescale_betas_zero_snr=True``), **v-prediction**; DDIM sampling with "trailing"
  timesteps. ``t = 400`` (the score's timestep) has ``ᾱ ≈ 0.39`` here against 0.42 for Zero123.

It is a diffusers-format folder (``unet/``, ``scheduler/``, ``gen2sm.json``; layout in
:mod:`gen2sm.backbones.zero123_io`) that :meth:`gen2sm.backbones.pixel.PixelBackbone.from_pretrained`
loads; the folder's ``gen2sm.json`` declares ``"latent": "pixel"`` and the pathways.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from gen2sm.backbones.pathways import RAY_CHANNELS, RAY_FOV, WARP_CHANNELS, check_pathways, input_channels
from gen2sm.diffusion import ddim_scheduler

__all__ = [
    "SHIPPED_UNET_CONFIG",
    "SHIPPED_SCHEDULER_CONFIG",
    "SHIPPED_PROVENANCE",
    "SHIPPED_PATHWAYS",
    "build_shipped_unet",
    "shipped_scheduler",
    "save_shipped",
    "shipped_path",
    "load_shipped",
]

#: the UNet of gen2sm's small models (diffusers ``UNet2DConditionModel`` keyword arguments); the input
#: channels are those of the default pathways (:data:`SHIPPED_PROVENANCE`), 18 for :data:`SHIPPED_PATHWAYS`
SHIPPED_UNET_CONFIG: dict[str, Any] = {
    "sample_size": 32,
    "in_channels": 3 + 3 + RAY_CHANNELS + WARP_CHANNELS,
    "out_channels": 3,
    "block_out_channels": [64, 128, 256],
    "layers_per_block": 1,
    "down_block_types": ["DownBlock2D", "DownBlock2D", "AttnDownBlock2D"],
    "up_block_types": ["AttnUpBlock2D", "UpBlock2D", "UpBlock2D"],
    "mid_block_type": "UNetMidBlock2D",
    "class_embed_type": "projection",
    "projection_class_embeddings_input_dim": 4,
    "resnet_time_scale_shift": "scale_shift",
    "attention_head_dim": 32,
    "norm_num_groups": 32,
    "cross_attention_dim": 32,  # unused: no cross-attention block
}

#: the noise schedule and sampler (diffusers ``DDIMScheduler`` keyword arguments)
SHIPPED_SCHEDULER_CONFIG: dict[str, Any] = {
    "num_train_timesteps": 1000,
    "beta_start": 0.00085,
    "beta_end": 0.012,
    "beta_schedule": "scaled_linear",
    "rescale_betas_zero_snr": True,
    "prediction_type": "v_prediction",
    "timestep_spacing": "trailing",
    "clip_sample": False,
    "set_alpha_to_one": False,
    "steps_offset": 0,
}

#: the pathways of the model the package ships (its ``gen2sm.json`` declares them; it has a ``depth/`` network)
SHIPPED_PATHWAYS: tuple[str, ...] = ("camera_rays", "camera_splat", "camera_film")

#: what ``gen2sm.json`` of a folder of the shipped architecture declares by default (a folder's own ``pathways`` win)
SHIPPED_PROVENANCE: dict[str, Any] = {
    "architecture": "gen2sm_shipped",
    "latent": "pixel",
    "image_encoder": None,
    "pathways": ["camera_rays", "camera_warp", "camera_film"],
    "ray_fov": RAY_FOV,
    "prediction_type": "v_prediction",
    "license": "Apache-2.0 (gen2sm tiny model, trained on gen2sm's procedural renders)",
}


def build_shipped_unet(seed: int = 0, dtype: torch.dtype = torch.float32, pathways: Any = None, **overrides: Any) -> Any:
    """A seeded, randomly initialised UNet of the shipped architecture (:data:`SHIPPED_UNET_CONFIG` updated by ``overrides``).

    ``pathways`` (default: the shipped model's) sets the input channels
    (:func:`gen2sm.backbones.pathways.input_channels`) unless ``in_channels`` is overridden.
    """
    from diffusers import UNet2DConditionModel

    cfg = {**SHIPPED_UNET_CONFIG}
    if pathways is not None:
        cfg["in_channels"] = input_channels(int(cfg["out_channels"]), check_pathways(pathways))
    cfg.update(overrides)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        unet = UNet2DConditionModel(**cfg)
    return unet.to(dtype)


def shipped_scheduler(config: dict[str, Any] | None = None) -> Any:
    """A fresh DDIM scheduler of the shipped architecture (:data:`SHIPPED_SCHEDULER_CONFIG` by default)."""
    return ddim_scheduler(SHIPPED_SCHEDULER_CONFIG if config is None else config)


def save_shipped(folder: str | os.PathLike, unet: Any, info: dict[str, Any] | None = None, dtype: torch.dtype | None = None,
                 depth_net: Any = None) -> Path:
    """Write a folder of the shipped architecture (``unet/``, ``scheduler/``, ``gen2sm.json``, ``depth/``) that the loader reads.

    Args:
        folder: output folder (created).
        unet: the trained UNet.
        info: extra provenance merged into ``gen2sm.json`` (steps, data, measured gap, ...).
        dtype: storage dtype of the weights (e.g. ``torch.float16`` to halve the size); the loader
            casts to the dtype it is asked for.
        depth_net: the depth network of a ``camera_splat`` model (written to ``depth/`` in float32;
            declare the pathways in ``info``).
    """
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    to_save = unet
    if dtype is not None:
        import copy

        to_save = copy.deepcopy(unet).to(dtype)
    to_save.save_pretrained(str(root / "unet"), safe_serialization=True)
    (root / "scheduler").mkdir(exist_ok=True)
    (root / "scheduler" / "scheduler_config.json").write_text(
        json.dumps({"_class_name": "DDIMScheduler", **SHIPPED_SCHEDULER_CONFIG}, indent=1)
    )
    if depth_net is not None:
        depth_net.save(root / "depth", {"role": "camera_splat depth network of this model"})
    (root / "gen2sm.json").write_text(json.dumps({**SHIPPED_PROVENANCE, **(info or {})}, indent=1))
    return root


def shipped_path() -> Path:
    """The folder of the model shipped inside the package (``gen2sm/assets/shipped``)."""
    return Path(__file__).resolve().parent.parent / "assets" / "shipped"


def load_shipped(
    path: str | os.PathLike | None = None,
    dtype: torch.dtype | str = torch.float32,
    device: torch.device | str = "cpu",
    **kwargs: Any,
) -> Any:
    """Load a folder of the shipped architecture (default: the shipped model) as a :class:`~gen2sm.backbones.pixel.PixelBackbone`.

    Args:
        path: the folder (``None``: the shipped weights, :func:`shipped_path`).
        dtype, device: of the UNet (``"auto"`` picks CUDA when available).
        **kwargs: see :meth:`~gen2sm.backbones.pixel.PixelBackbone.from_pretrained`.

    Raises:
        ValueError: the folder is missing (e.g. a source checkout without the shipped weights) or
            is not a pixel-space pathway model.
    """
    from gen2sm.backbones.pixel import PixelBackbone

    folder = shipped_path() if path is None else Path(path)
    if not (folder / "unet" / "config.json").is_file():
        raise ValueError(
            f"no model of the shipped architecture in '{folder}'"
            + (" (the shipped weights are missing from this installation; reinstall gen2sm)" if path is None else "")
            + "; train one with `gen2sm train shipped_warp`"
        )
    return PixelBackbone.from_pretrained(folder, dtype=dtype, device=device, **kwargs)
