"""Read and write diffusers-format Zero123 folders, component by component, local files only.

Layout (``backbones.md`` §2.3)::

    FOLDER/
      unet/              config.json + diffusion_pytorch_model[.VARIANT].{safetensors,bin}
      vae/               config.json + diffusion_pytorch_model[.VARIANT].{safetensors,bin}
      image_encoder/     config.json + model[.VARIANT].{safetensors,bin}   (CLIPVisionModelWithProjection)
      cc_projection/ | clip_camera_projection/   weights with keys projection.* | proj.*
      scheduler/         scheduler_config.json   (checked, never used: the schedule is rebuilt)
      model_index.json   (ignored)
      gen2sm.json        (optional provenance written by gen2sm: source checkpoint, EMA or not)

Weights are read with safetensors, or ``torch.load(..., weights_only=True)`` for ``.bin``; nothing is
unpickled. Every shape is checked against the others with an error naming the component.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import torch

from gen2sm.backbones.zero123 import PROJECTION_LAYOUTS, SCALE_FACTOR, _check_components
from gen2sm.diffusion import BETA_END, BETA_START, NUM_TRAIN_TIMESTEPS

__all__ = ["load_zero123_components", "save_zero123", "resolve_folder", "check_scheduler", "PROVENANCE_FILE"]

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
    """Refuse a folder whose scheduler disagrees with the Zero123 schedule (``backbones.md`` §2.2)."""
    cfg_path = folder / "scheduler" / "scheduler_config.json"
    if not cfg_path.is_file():
        return
    try:
        cfg = json.loads(cfg_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"scheduler: {cfg_path} is not valid JSON") from exc
    expected = {
        "beta_start": BETA_START,
        "beta_end": BETA_END,
        "beta_schedule": "scaled_linear",
        "num_train_timesteps": NUM_TRAIN_TIMESTEPS,
        "prediction_type": "epsilon",
    }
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
    provenance = _read_provenance(root)
    if provenance.get("latent") == "pixel":
        return _load_pixel_model(root, provenance, dtype, variant)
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
    _check_components(unet, vae, image_encoder, projection)
    info: dict[str, Any] = {"source": str(root), "projection_layout": layout, "variant": variant}
    prov = root / PROVENANCE_FILE
    if prov.is_file():
        try:
            info.update(json.loads(prov.read_text()))
        except json.JSONDecodeError:
            pass
        info["source"] = str(root)
    return unet, vae, image_encoder, projection, info


def _read_provenance(root: Path) -> dict[str, Any]:
    prov = root / PROVENANCE_FILE
    if not prov.is_file():
        return {}
    try:
        data = json.loads(prov.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{prov} is not valid JSON") from exc
    return data if isinstance(data, dict) else {}


def _load_pixel_model(
    root: Path, provenance: dict[str, Any], dtype: torch.dtype, variant: str | None
) -> tuple[Any, None, None, None, dict]:
    """A pixel-space pathway model (``gen2sm.json`` says ``"latent": "pixel"``): UNet and scheduler only."""
    from diffusers import UNet2DConditionModel

    from gen2sm.backbones.pathways import check_pathways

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
    return unet, None, None, None, info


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
            json.dumps(
                {
                    "_class_name": "DDIMScheduler",
                    "num_train_timesteps": NUM_TRAIN_TIMESTEPS,
                    "beta_start": BETA_START,
                    "beta_end": BETA_END,
                    "beta_schedule": "scaled_linear",
                    "clip_sample": False,
                    "set_alpha_to_one": False,
                    "steps_offset": 1,
                    "prediction_type": "epsilon",
                },
                indent=1,
            )
        )
    (root / "model_index.json").write_text(
        json.dumps({"_class_name": "Zero1to3StableDiffusionPipeline", "_diffusers_version": "0.42.1",
                    "note": "written by gen2sm; components are loaded one by one", "vae_scale_factor": SCALE_FACTOR}, indent=1)
    )
    (root / PROVENANCE_FILE).write_text(json.dumps(dict(info or {}), indent=1))
    return root
