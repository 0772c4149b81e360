"""Folder layouts, constants and component checks of the Zero123 family and of gen2sm's pixel-space models.

Everything here is about weights on disk and whether components fit together; the models
themselves are :mod:`gen2sm.backbones.zero123` (latent space) and :mod:`gen2sm.backbones.pixel`.

A **Zero123 folder** (diffusers format)::

    FOLDER/
      unet/              config.json + diffusion_pytorch_model[.VARIANT].{safetensors,bin}
      vae/               config.json + diffusion_pytorch_model[.VARIANT].{safetensors,bin}
      image_encoder/     config.json + model[.VARIANT].{safetensors,bin}   (CLIPVisionModelWithProjection)
      cc_projection/ | clip_camera_projection/   weights with keys projection.* | proj.*
      scheduler/         scheduler_config.json   (checked, never used: the schedule is rebuilt)
      model_index.json   (ignored)
      gen2sm.json        (optional provenance written by gen2sm: source checkpoint, EMA or not)

A **pixel-space model folder** (gen2sm's own models, e.g. the shipped one)::

    FOLDER/
      unet/              config.json + diffusion_pytorch_model[.VARIANT].safetensors
      scheduler/         scheduler_config.json   (its own noise schedule and prediction type: used)
      gen2sm.json        "latent": "pixel", the camera "pathways", "ray_fov", "prediction_type", ...
      depth/             config.json + model.safetensors: the depth network (camera_splat models only)

Weights are read with safetensors, or ``torch.load(..., weights_only=True)`` for ``.bin``; nothing is
unpickled. Every shape is checked against the others with an error naming the component.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from gen2sm.backbones.pathways import check_pathways, input_channels
from gen2sm.diffusion import ZERO123_DDIM_CONFIG, ZERO123_SCHEDULE_KEYS

__all__ = [
    "load_zero123_components",
    "load_pixel_components",
    "save_zero123",
    "resolve_folder",
    "read_provenance",
    "is_pixel_folder",
    "check_scheduler",
    "check_components",
    "check_pixel_components",
    "vae_factor",
    "PROVENANCE_FILE",
    "SCALE_FACTOR",
    "CLIP_MEAN",
    "CLIP_STD",
    "PROJECTION_LAYOUTS",
    "LICENSES",
]

#: Zero123's latent scale: target latents are ``SCALE_FACTOR *`` a VAE posterior sample
SCALE_FACTOR = 0.18215
#: OpenAI CLIP normalisation of the image encoder's input
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
#: folder name -> key prefix of the camera projection in the two hub layouts
PROJECTION_LAYOUTS = {"cc_projection": "projection", "clip_camera_projection": "proj"}
#: licence of the weights of each camera flavor (shown in results)
LICENSES = {"zero123": "MIT (Zero-1-to-3 weights)", "stable_zero123": "sai-nc-community (non-commercial)"}
PROVENANCE_FILE = "gen2sm.json"
_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")
HOW_TO_GET = (
    "download a diffusers-format copy on a machine with internet access, e.g. "
    "`huggingface-cli download kxic/zero123-xl --local-dir DIR` (or bennyguo/zero123-xl-diffusers), "
    "or convert an original checkpoint with `gen2sm convert CKPT DIR`, then pass backbone.path=DIR"
)


def resolve_folder(path: str | os.PathLike) -> Path:
    """The local folder of ``path``: the path itself, or the cached snapshot of a hub id.

    Raises:
        ValueError: the folder does not exist and no cached copy of a hub id exists.
    """
    p = Path(os.path.expanduser(str(path)))
    if p.is_dir():
        return p
    if _HUB_ID.match(str(path)) and not p.exists():
        try:
            from huggingface_hub import snapshot_download

            return Path(snapshot_download(str(path), local_files_only=True))
        except Exception as exc:  # LocalEntryNotFoundError, offline errors, ...
            raise ValueError(f"'{path}' is not a local folder and no cached copy of it exists; {HOW_TO_GET}") from exc
    raise ValueError(f"Zero123 weights folder '{path}' does not exist; {HOW_TO_GET}")


def check_scheduler(folder: Path) -> None:
    """Refuse a folder whose scheduler disagrees with the Zero123 schedule (the conversion script of diffusers can write ``beta 0.02..0.085``)."""
    cfg_path = folder / "scheduler" / "scheduler_config.json"
    if not cfg_path.is_file():
        return
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"scheduler: {cfg_path} is not valid JSON") from exc
    expected = {k: ZERO123_DDIM_CONFIG[k] for k in ZERO123_SCHEDULE_KEYS}
    bad = []
    for key, want in expected.items():
        if key not in cfg:
            continue
        got = cfg[key]
        same = abs(float(got) - float(want)) < 1e-9 if isinstance(want, float) else got == want
        if not same:
            bad.append(f"{key}={got!r} (expected {want!r})")
    if bad:
        raise ValueError(
            f"scheduler: {cfg_path} disagrees with the Zero123 noise schedule: {', '.join(bad)}. A known bug of the "
            "diffusers conversion script writes beta 0.02..0.085; re-convert the checkpoint (gen2sm convert) or fix the file"
        )


def _weights_file(folder: Path, stem: str, variant: str | None) -> Path:
    names = []
    for ext in ("safetensors", "bin"):
        names.append(f"{stem}.{variant}.{ext}" if variant else f"{stem}.{ext}")
    for name in names:
        if (folder / name).is_file():
            return folder / name
    raise ValueError(f"{folder.name}: no weights file {' or '.join(names)} in {folder}")


def _read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    return torch.load(str(path), map_location="cpu", weights_only=True)


def _load_projection(root: Path, variant: str | None, dtype: torch.dtype) -> tuple[torch.nn.Linear, str]:
    found = [name for name in PROJECTION_LAYOUTS if (root / name).is_dir()]
    if not found:
        raise ValueError(f"camera projection: neither cc_projection/ nor clip_camera_projection/ in {root}")
    name = found[0]
    sd = _read_state_dict(_weights_file(root / name, "diffusion_pytorch_model", variant))
    prefix = PROJECTION_LAYOUTS[name]
    w, b = sd.get(f"{prefix}.weight"), sd.get(f"{prefix}.bias")
    if w is None or b is None:
        raise ValueError(f"camera projection: {name}/ must hold {prefix}.weight and {prefix}.bias, found {sorted(sd)}")
    if w.ndim != 2 or b.shape != (w.shape[0],):
        raise ValueError(f"camera projection: weight {tuple(w.shape)} and bias {tuple(b.shape)} do not make a linear layer")
    lin = torch.nn.Linear(w.shape[1], w.shape[0])
    with torch.no_grad():
        lin.weight.copy_(w)
        lin.bias.copy_(b)
    return lin.to(dtype), name


def _transformers_dtype_kwarg() -> str:
    import transformers

    major, minor = (int(x) for x in transformers.__version__.split(".")[:2])
    return "dtype" if (major, minor) >= (4, 56) else "torch_dtype"


def load_zero123_components(
    path: str | os.PathLike, dtype: torch.dtype = torch.float32, variant: str | None = None
) -> tuple[Any, Any, Any, torch.nn.Linear, dict]:
    """Load ``(unet, vae, image_encoder, projection, info)`` from a diffusers-format folder.

    Raises:
        ValueError: see :meth:`gen2sm.backbones.zero123.Zero123Backbone.from_pretrained`.
    """
    from diffusers import AutoencoderKL, UNet2DConditionModel
    from transformers import CLIPVisionModelWithProjection

    root = resolve_folder(path)
    if read_provenance(root).get("latent") == "pixel":
        raise ValueError(
            f"'{root}' holds a pixel-space model (its {PROVENANCE_FILE} says \"latent\": \"pixel\"), not a Zero123 "
            "model; load it with gen2sm.backbones.pixel.PixelBackbone.from_pretrained"
        )
    check_scheduler(root)
    for sub in ("unet", "vae", "image_encoder"):
        if not (root / sub / "config.json").is_file():
            raise ValueError(f"{sub}: {root / sub / 'config.json'} is missing; is '{root}' a diffusers-format Zero123 folder?")
    common = dict(local_files_only=True, torch_dtype=dtype)
    if variant:
        common["variant"] = variant
    try:
        unet = UNet2DConditionModel.from_pretrained(str(root), subfolder="unet", **common)
    except (OSError, EnvironmentError) as exc:
        raise ValueError(f"unet: cannot load from {root / 'unet'}: {exc}") from exc
    try:
        vae = AutoencoderKL.from_pretrained(str(root), subfolder="vae", **common)
    except (OSError, EnvironmentError) as exc:
        raise ValueError(f"vae: cannot load from {root / 'vae'}: {exc}") from exc
    kw: dict[str, Any] = {"local_files_only": True, _transformers_dtype_kwarg(): dtype}
    if variant:
        kw["variant"] = variant
    try:
        image_encoder = CLIPVisionModelWithProjection.from_pretrained(str(root / "image_encoder"), **kw)
    except (OSError, EnvironmentError) as exc:
        raise ValueError(f"image_encoder: cannot load from {root / 'image_encoder'}: {exc}") from exc
    projection, layout = _load_projection(root, variant, dtype)
    check_components(unet, vae, image_encoder, projection)
    info: dict[str, Any] = {"source": str(root), "projection_layout": layout, "variant": variant}
    prov = root / PROVENANCE_FILE
    if prov.is_file():
        try:
            info.update(json.loads(prov.read_text()))
        except json.JSONDecodeError:
            pass
        info["source"] = str(root)
    return unet, vae, image_encoder, projection, info


def read_provenance(root: str | os.PathLike) -> dict[str, Any]:
    """The folder's ``gen2sm.json`` as a dict (empty if there is none).

    Raises:
        ValueError: the file is not valid JSON.
    """
    prov = Path(root) / PROVENANCE_FILE
    if not prov.is_file():
        return {}
    try:
        data = json.loads(prov.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{prov} is not valid JSON") from exc
    return data if isinstance(data, dict) else {}


def is_pixel_folder(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a local folder holding a pixel-space model (``"latent": "pixel"``)."""
    p = Path(os.path.expanduser(str(path)))
    return p.is_dir() and read_provenance(p).get("latent") == "pixel"


def load_pixel_components(
    path: str | os.PathLike, dtype: torch.dtype = torch.float32, variant: str | None = None
) -> tuple[Any, dict[str, Any]]:
    """Load ``(unet, info)`` of a pixel-space model folder (module docstring).

    ``info`` is the folder's ``gen2sm.json`` plus ``source``, ``variant``, the checked
    ``pathways`` and the ``scheduler_config`` read from ``scheduler/scheduler_config.json``.

    Raises:
        ValueError: a missing UNet or scheduler, invalid JSON, unknown pathways, or a prediction
            type that disagrees between ``gen2sm.json`` and the scheduler.
    """
    from diffusers import UNet2DConditionModel

    root = resolve_folder(path)
    provenance = read_provenance(root)
    if not (root / "unet" / "config.json").is_file():
        raise ValueError(f"unet: {root / 'unet' / 'config.json'} is missing in the pixel-space model folder '{root}'")
    sched_path = root / "scheduler" / "scheduler_config.json"
    if not sched_path.is_file():
        raise ValueError(f"scheduler: {sched_path} is missing; a pixel-space model declares its own noise schedule there")
    try:
        sched_cfg = json.loads(sched_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"scheduler: {sched_path} is not valid JSON") from exc
    declared = provenance.get("prediction_type")
    if declared is not None and sched_cfg.get("prediction_type") != declared:
        raise ValueError(
            f"scheduler: prediction_type {sched_cfg.get('prediction_type')!r} disagrees with {PROVENANCE_FILE}'s {declared!r}"
        )
    pathways = check_pathways(provenance.get("pathways", ()))
    kw: dict[str, Any] = dict(local_files_only=True, torch_dtype=dtype)
    if variant:
        kw["variant"] = variant
    try:
        unet = UNet2DConditionModel.from_pretrained(str(root), subfolder="unet", **kw)
    except (OSError, EnvironmentError) as exc:
        raise ValueError(f"unet: cannot load from {root / 'unet'}: {exc}") from exc
    info: dict[str, Any] = {**provenance, "source": str(root), "variant": variant, "pathways": list(pathways),
                            "scheduler_config": sched_cfg}
    return unet, info


def vae_factor(vae: Any) -> int:
    """Downsampling factor of a VAE (8 for Stable Diffusion's)."""
    return 2 ** (len(vae.config.block_out_channels) - 1)


def check_components(unet: Any, vae: Any, image_encoder: Any, projection: torch.nn.Linear) -> None:
    """Raise a ValueError naming the Zero123 component whose shape does not fit the others."""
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


def check_pixel_components(unet: Any, pathways: Sequence[str]) -> None:
    """Raise a ValueError unless the UNet fits a pixel-space model with these camera pathways."""
    uc = unet.config
    want = input_channels(int(uc.out_channels), pathways)
    if uc.in_channels != want:
        raise ValueError(
            f"unet: a pixel-space model with pathways {list(pathways)} needs {want} input channels "
            f"(x_t {uc.out_channels} + condition {uc.out_channels}{' + rays 6' if 'camera_rays' in pathways else ''}"
            f"{' + warp 4' if 'camera_warp' in pathways else ''}{' + splat 6' if 'camera_splat' in pathways else ''}), got {uc.in_channels}"
        )
    film = getattr(uc, "class_embed_type", None) == "projection" and getattr(uc, "projection_class_embeddings_input_dim", None) == 4
    if ("camera_film" in pathways) != film:
        raise ValueError(
            "unet: the 'camera_film' pathway needs class_embed_type='projection' with "
            "projection_class_embeddings_input_dim=4, and only with that pathway"
        )


def save_zero123(
    folder: str | os.PathLike,
    unet: Any,
    vae: Any,
    image_encoder: Any,
    projection: torch.nn.Linear,
    layout: str = "cc_projection",
    info: dict | None = None,
    safe_serialization: bool = True,
    write_scheduler: bool = True,
    variant: str | None = None,
) -> Path:
    """Write a diffusers-format Zero123 folder that :func:`load_zero123_components` reads.

    Args:
        layout: ``"cc_projection"`` (keys ``projection.*``) or ``"clip_camera_projection"`` (``proj.*``).
        info: provenance for ``gen2sm.json`` (e.g. ``{"ema": True, "checkpoint": "105000.ckpt"}``).
        safe_serialization: safetensors (default) or ``.bin`` files.
        write_scheduler: also write a DDIM ``scheduler/scheduler_config.json`` with the Zero123 schedule.
        variant: weight-file variant, e.g. ``"fp16"`` (``diffusion_pytorch_model.fp16.safetensors``).
    """
    if layout not in PROJECTION_LAYOUTS:
        raise ValueError(f"layout must be one of {sorted(PROJECTION_LAYOUTS)}, got {layout!r}")
    root = Path(folder)
    root.mkdir(parents=True, exist_ok=True)
    kw: dict[str, Any] = {"safe_serialization": safe_serialization}
    if variant:
        kw["variant"] = variant
    unet.save_pretrained(str(root / "unet"), **kw)
    vae.save_pretrained(str(root / "vae"), **kw)
    image_encoder.save_pretrained(str(root / "image_encoder"), **kw)
    prefix = PROJECTION_LAYOUTS[layout]
    sd = {f"{prefix}.weight": projection.weight.detach().contiguous(), f"{prefix}.bias": projection.bias.detach().contiguous()}
    (root / layout).mkdir(exist_ok=True)
    (root / layout / "config.json").write_text(
        json.dumps({"in_features": projection.in_features, "out_features": projection.out_features})
    )
    stem = "diffusion_pytorch_model" + (f".{variant}" if variant else "")
    if safe_serialization:
        from safetensors.torch import save_file

        save_file(sd, str(root / layout / f"{stem}.safetensors"))
    else:
        torch.save(sd, str(root / layout / f"{stem}.bin"))
    if write_scheduler:
        (root / "scheduler").mkdir(exist_ok=True)
        (root / "scheduler" / "scheduler_config.json").write_text(
            json.dumps({"_class_name": "DDIMScheduler", **ZERO123_DDIM_CONFIG}, indent=1)
        )
    (root / "model_index.json").write_text(
        json.dumps({"_class_name": "Zero1to3StableDiffusionPipeline", "_diffusers_version": "0.42.1",
                    "note": "written by gen2sm; components are loaded one by one", "vae_scale_factor": SCALE_FACTOR}, indent=1)
    )
    (root / PROVENANCE_FILE).write_text(json.dumps(dict(info or {}), indent=1))
    return root
