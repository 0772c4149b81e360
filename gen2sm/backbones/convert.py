"""Convert an original LDM Zero123 checkpoint (``105000.ckpt``, ``zero123-xl.ckpt``, ...) to a
diffusers-format folder that :meth:`gen2sm.backbones.zero123.Zero123Backbone.from_pretrained` loads.

* The checkpoint is read without unpickling arbitrary objects: ``torch.load(weights_only=True)``
  (or a ``.safetensors`` file holding the state dict). A Lightning checkpoint whose extra entries
  need other globals is refused with a message saying how to extract its state dict.
* UNet and VAE go through diffusers' own single-file conversion helpers
  (``create_*_diffusers_config_from_ldm``, ``convert_ldm_*_checkpoint``), configured from the
  original YAML (built in: ``sd-objaverse-finetune-c_concat-256.yaml``; ``original_config=`` for
  another). ``ema=True`` takes the EMA copy of the UNet (``model_ema.*``) — the official Gen2SM code
  uses the non-EMA weights, the default. Which one was used is recorded in ``gen2sm.json``.
* The CLIP image tower (``cond_stage_model.model.visual.*``, OpenAI ViT-L/14) is mapped to a
  transformers ``CLIPVisionModelWithProjection``; if the checkpoint holds none, pass
  ``image_encoder=DIR`` (e.g. the ``image_encoder/`` of lambdalabs/sd-image-variations-diffusers,
  the same OpenAI weights).
* ``cc_projection.*`` becomes the camera projection (``cc_projection/``, keys ``projection.*``).
* The converted scheduler is never trusted: the folder gets the Zero123 schedule from constants
  (the diffusers conversion script can write a wrong ``beta 0.02..0.085`` schedule).
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path
from typing import Any

import torch

__all__ = ["ZERO123_LDM_CONFIG", "load_checkpoint", "convert_checkpoint", "clip_visual_to_hf"]

#: The architecture of ``sd-objaverse-finetune-c_concat-256.yaml`` (Zero123, Zero123-XL, Stable Zero123).
ZERO123_LDM_CONFIG: dict[str, Any] = {
    "model": {
        "params": {
            "linear_start": 0.00085,
            "linear_end": 0.012,
            "timesteps": 1000,
            "scale_factor": 0.18215,
            "conditioning_key": "hybrid",
            "image_size": 32,
            "channels": 4,
            "unet_config": {
                "params": {
                    "image_size": 32,
                    "in_channels": 8,
                    "out_channels": 4,
                    "model_channels": 320,
                    "attention_resolutions": [4, 2, 1],
                    "num_res_blocks": 2,
                    "channel_mult": [1, 2, 4, 4],
                    "num_heads": 8,
                    "use_spatial_transformer": True,
                    "transformer_depth": 1,
                    "context_dim": 768,
                    "use_checkpoint": True,
                    "legacy": False,
                }
            },
            "first_stage_config": {
                "params": {
                    "embed_dim": 4,
                    "ddconfig": {
                        "double_z": True,
                        "z_channels": 4,
                        "resolution": 256,
                        "in_channels": 3,
                        "out_ch": 3,
                        "ch": 128,
                        "ch_mult": [1, 2, 4, 4],
                        "num_res_blocks": 2,
                        "attn_resolutions": [],
                        "dropout": 0.0,
                    },
                }
            },
        }
    }
}

UNET_PREFIX = "model.diffusion_model."
EMA_PREFIX = "model_ema."


def load_checkpoint(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The state dict of an original checkpoint, read safely (no arbitrary unpickling).

    Raises:
        ValueError: unreadable file, or a pickle that needs globals ``weights_only`` refuses.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"checkpoint '{p}' does not exist")
    if p.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(p))
    try:
        obj = torch.load(str(p), map_location="cpu", weights_only=True)
    except Exception as exc:  # pickle.UnpicklingError and friends
        raise ValueError(
            f"cannot read '{p}' with torch.load(weights_only=True): {str(exc).splitlines()[0]}. gen2sm does not unpickle "
            "arbitrary objects; if you trust the file, extract its state dict once with "
            "`python -c \"import torch, safetensors.torch as s; s.save_file({k: v.contiguous() for k, v in "
            "torch.load('CKPT', weights_only=False)['state_dict'].items()}, 'CKPT.safetensors')\"` and convert that"
        ) from exc
    sd = obj.get("state_dict", obj) if isinstance(obj, dict) else None
    if not isinstance(sd, dict) or not all(isinstance(v, torch.Tensor) for v in sd.values()):
        raise ValueError(f"'{p}' holds no state dict of tensors (expected a Lightning checkpoint with 'state_dict')")
    return sd


def _ema_state_dict(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The checkpoint with every UNet weight replaced by its EMA copy (``model_ema.<key without dots>``)."""
    out = dict(sd)
    missing = []
    for key in sd:
        if key.startswith(UNET_PREFIX):
            flat = EMA_PREFIX + "".join(key.split(".")[1:])
            if flat in sd:
                out[key] = sd[flat]
            else:
                missing.append(flat)
    if missing:
        raise ValueError(f"the checkpoint has no EMA weights for {len(missing)} UNet tensors (e.g. {missing[0]}); convert without --ema")
    return out


def _load_strict(module: torch.nn.Module, sd: dict[str, torch.Tensor], name: str) -> None:
    """Load ``sd`` into ``module`` requiring every key to match, both ways.

    Raises:
        ValueError: missing or unexpected keys, or tensors of other shapes (named ``name`` in the message).
    """
    try:
        missing, unexpected = module.load_state_dict(sd, strict=False)
    except RuntimeError as exc:  # size mismatches
        raise ValueError(f"{name}: the checkpoint does not fit the architecture of the config: {str(exc)[:500]}") from exc
    if missing or unexpected:
        raise ValueError(
            f"{name}: the checkpoint does not fit the architecture of the config: "
            f"{len(missing)} missing (e.g. {missing[:3]}), {len(unexpected)} unexpected (e.g. {unexpected[:3]})"
        )


def clip_visual_to_hf(sd: dict[str, torch.Tensor], prefix: str) -> tuple[Any, dict]:
    """Map an OpenAI CLIP visual transformer (``prefix`` + ``conv1.weight``, ...) to transformers.

    The config is read from the shapes: width and patch from ``conv1``, the grid from the positional
    embedding, layers from ``transformer.resblocks.*``, heads = width / 64 (OpenAI's head size),
    the projection size from ``proj``.

    Returns:
        ``(CLIPVisionModelWithProjection, config dict)``.
    """
    from transformers import CLIPVisionConfig, CLIPVisionModelWithProjection

    g = lambda k: sd[prefix + k]  # noqa: E731
    width, _, patch, _ = g("conv1.weight").shape
    n_pos = g("positional_embedding").shape[0]
    grid = int(round(math.sqrt(n_pos - 1)))
    layers = len({k[len(prefix) :].split(".")[2] for k in sd if k.startswith(prefix + "transformer.resblocks.")})
    heads = max(1, width // 64)
    out_dim = g("proj").shape[1]
    cfg = CLIPVisionConfig(
        hidden_size=width, intermediate_size=g("transformer.resblocks.0.mlp.c_fc.weight").shape[0], num_hidden_layers=layers,
        num_attention_heads=heads, image_size=grid * patch, patch_size=patch, projection_dim=out_dim,
        hidden_act="quick_gelu", layer_norm_eps=1e-5,
    )
    new: dict[str, torch.Tensor] = {
        "vision_model.embeddings.patch_embedding.weight": g("conv1.weight"),
        "vision_model.embeddings.class_embedding": g("class_embedding"),
        "vision_model.embeddings.position_embedding.weight": g("positional_embedding"),
        "vision_model.pre_layrnorm.weight": g("ln_pre.weight"),
        "vision_model.pre_layrnorm.bias": g("ln_pre.bias"),
        "vision_model.post_layernorm.weight": g("ln_post.weight"),
        "vision_model.post_layernorm.bias": g("ln_post.bias"),
        "visual_projection.weight": g("proj").t().contiguous(),
    }
    for i in range(layers):
        src, dst = f"transformer.resblocks.{i}.", f"vision_model.encoder.layers.{i}."
        q, k, v = g(src + "attn.in_proj_weight").chunk(3, 0)
        qb, kb, vb = g(src + "attn.in_proj_bias").chunk(3, 0)
        for name, w, b in (("q_proj", q, qb), ("k_proj", k, kb), ("v_proj", v, vb)):
            new[dst + f"self_attn.{name}.weight"], new[dst + f"self_attn.{name}.bias"] = w.contiguous(), b.contiguous()
        pairs = {
            "attn.out_proj": "self_attn.out_proj", "ln_1": "layer_norm1", "ln_2": "layer_norm2",
            "mlp.c_fc": "mlp.fc1", "mlp.c_proj": "mlp.fc2",
        }
        for a, b in pairs.items():
            new[dst + b + ".weight"], new[dst + b + ".bias"] = g(src + a + ".weight"), g(src + a + ".bias")
    model = CLIPVisionModelWithProjection(cfg)
    model_sd = model.state_dict()
    extra = {k: v for k, v in model_sd.items() if k not in new and "position_ids" in k}  # buffers
    _load_strict(model, {**new, **extra}, "image_encoder")
    return model, cfg.to_dict()


def convert_checkpoint(
    checkpoint: str | os.PathLike,
    out_dir: str | os.PathLike,
    ema: bool = False,
    original_config: str | os.PathLike | dict | None = None,
    image_encoder: str | os.PathLike | None = None,
    layout: str = "cc_projection",
    dtype: torch.dtype = torch.float32,
) -> Path:
    """Convert an original Zero123 checkpoint to a diffusers-format folder.

    Args:
        checkpoint: ``.ckpt`` (Lightning) or ``.safetensors`` holding the LDM state dict.
        out_dir: folder to write.
        ema: use the EMA weights of the UNet (the official Gen2SM code does not).
        original_config: the original YAML (path or dict); default :data:`ZERO123_LDM_CONFIG`.
        image_encoder: a ``CLIPVisionModelWithProjection`` folder, if the checkpoint has no CLIP tower.
        layout: ``"cc_projection"`` or ``"clip_camera_projection"``.
        dtype: dtype of the written weights.

    Returns:
        The folder.

    Raises:
        ValueError: an unreadable checkpoint or one that is not Zero123's (no UNet weights, no
            ``cc_projection``, weights that do not fit the config), a config with another noise schedule,
            no EMA weights with ``ema``, or no CLIP image tower and no ``image_encoder``.
    """
    from gen2sm.backbones.zero123_io import save_zero123

    cfg = _original_config(original_config)
    sd = load_checkpoint(checkpoint)
    if not any(k.startswith(UNET_PREFIX) for k in sd):
        raise ValueError(f"'{checkpoint}' has no '{UNET_PREFIX}*' weights; is it an LDM Zero123 checkpoint?")
    unet, vae = _convert_unet(cfg, sd, ema), _convert_vae(cfg, sd)
    clip, clip_source = _clip_tower(sd, image_encoder)
    projection = _camera_projection(sd)
    if dtype != torch.float32:
        for m in (unet, vae, clip, projection):
            m.to(dtype)
    info = {
        "converted_by": "gen2sm convert",
        "checkpoint": Path(checkpoint).name,
        "ema": bool(ema),
        "image_encoder": clip_source,
        "dtype": str(dtype).replace("torch.", ""),
    }
    return save_zero123(out_dir, unet, vae, clip, projection, layout=layout, info=info)


def _original_config(original_config: str | os.PathLike | dict | None) -> dict:
    """The original LDM config: a YAML file read, a dict copied, or :data:`ZERO123_LDM_CONFIG`.

    Raises:
        ValueError: its noise schedule is not Zero123's (``linear_start`` 0.00085, ``linear_end`` 0.012,
            1000 timesteps).
    """
    import yaml

    if isinstance(original_config, (str, os.PathLike)):
        cfg = yaml.safe_load(Path(original_config).read_text())
    else:
        cfg = copy.deepcopy(original_config or ZERO123_LDM_CONFIG)
    params = cfg["model"]["params"]
    for key, want in (("linear_start", 0.00085), ("linear_end", 0.012), ("timesteps", 1000)):
        if key in params and abs(float(params[key]) - want) > 1e-9:
            raise ValueError(f"the original config has {key}={params[key]}, but Zero123 uses {want}")
    return cfg


def _convert_unet(cfg: dict, sd: dict[str, torch.Tensor], ema: bool) -> Any:
    """The diffusers ``UNet2DConditionModel`` of the checkpoint (its EMA copy with ``ema``), by diffusers' converter.

    Raises:
        ValueError: no EMA weights with ``ema``, or weights that do not fit the config's architecture.
    """
    from diffusers import UNet2DConditionModel
    from diffusers.loaders.single_file_utils import convert_ldm_unet_checkpoint, create_unet_diffusers_config_from_ldm

    unet_src = _ema_state_dict(sd) if ema else sd
    unet_cfg = create_unet_diffusers_config_from_ldm(cfg, sd)
    unet_cfg["sample_size"] = int(cfg["model"]["params"]["unet_config"]["params"].get("image_size", 32))
    unet = UNet2DConditionModel(**unet_cfg)
    _load_strict(unet, convert_ldm_unet_checkpoint(unet_src, unet_cfg), "unet")
    return unet


def _convert_vae(cfg: dict, sd: dict[str, torch.Tensor]) -> Any:
    """The diffusers ``AutoencoderKL`` of the checkpoint (Zero123's latent scale), by diffusers' converter.

    Raises:
        ValueError: weights that do not fit the config's architecture.
    """
    from diffusers import AutoencoderKL
    from diffusers.loaders.single_file_utils import convert_ldm_vae_checkpoint, create_vae_diffusers_config_from_ldm

    from gen2sm.backbones.zero123_io import SCALE_FACTOR

    vae_cfg = create_vae_diffusers_config_from_ldm(cfg, sd, scaling_factor=SCALE_FACTOR)
    vae_cfg["sample_size"] = int(cfg["model"]["params"]["first_stage_config"]["params"]["ddconfig"].get("resolution", 256))
    vae = AutoencoderKL(**vae_cfg)
    _load_strict(vae, convert_ldm_vae_checkpoint(sd, vae_cfg), "vae")
    return vae


def _clip_tower(sd: dict[str, torch.Tensor], image_encoder: str | os.PathLike | None) -> tuple[Any, str]:
    """``(CLIPVisionModelWithProjection, where it came from)``: the checkpoint's own tower, else ``image_encoder``'s.

    Raises:
        ValueError: the checkpoint holds no CLIP image tower and no ``image_encoder`` folder is given.
    """
    visual = [k[: -len("conv1.weight")] for k in sd if k.endswith("visual.conv1.weight")]
    if visual:
        return clip_visual_to_hf(sd, visual[0])[0], "checkpoint"
    if image_encoder is not None:
        from transformers import CLIPVisionModelWithProjection

        return CLIPVisionModelWithProjection.from_pretrained(str(image_encoder), local_files_only=True), str(image_encoder)
    raise ValueError(
        "the checkpoint holds no CLIP image tower (no '*visual.conv1.weight'); pass image_encoder=DIR (--image-encoder) "
        "with a CLIPVisionModelWithProjection folder of OpenAI ViT-L/14, e.g. the image_encoder/ of "
        "lambdalabs/sd-image-variations-diffusers"
    )


def _camera_projection(sd: dict[str, torch.Tensor]) -> torch.nn.Linear:
    """The camera projection ``cc_projection`` (CLIP embedding and camera → conditioning) as a ``torch.nn.Linear``.

    Raises:
        ValueError: the checkpoint has no ``cc_projection.weight`` (not a Zero123 checkpoint).
    """
    if "cc_projection.weight" not in sd:
        raise ValueError("the checkpoint has no 'cc_projection.weight': not a Zero123 checkpoint")
    w, b = sd["cc_projection.weight"], sd["cc_projection.bias"]
    projection = torch.nn.Linear(w.shape[1], w.shape[0])
    with torch.no_grad():
        projection.weight.copy_(w)
        projection.bias.copy_(b)
    return projection
