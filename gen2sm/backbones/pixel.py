r"""Pixel-space novel-view models with camera pathways: gen2sm's own small models.

A :class:`PixelBackbone` runs a diffusers ``UNet2DConditionModel`` whose "latent" is the image itself,
``2 x - 1`` at ``unet.sample_size`` — no VAE, no CLIP, no cross-attention. The condition image
enters as ``c_concat`` in the same form, and the camera through the **pathways** the model declares
(:mod:`gen2sm.backbones.pathways`): Plücker ray maps, a proxy-sphere warp and a depth splat
concatenated to the input, and FiLM of every ResNet block from Zero123's camera vector (the UNet's
class label). The UNet input is ``[x_t, condition, rays?, warp?, splat?]``. A ``camera_splat`` model
carries its depth network (:class:`gen2sm.backbones.depth.DepthNet`, the folder's ``depth/``), which
:meth:`PixelBackbone.encode` runs once per condition image (the condition's ``depth``).

Conventions (each pinned by a test):

* **noise schedule and prediction type** come from the folder's ``scheduler/scheduler_config.json``
  (the shipped model: zero-terminal-SNR scaled-linear betas, v-prediction); ``predict_noise``
  always returns ε (:func:`gen2sm.diffusion.to_epsilon`);
* **pose signature** ``relative+condition_elevation``: the ray maps and the warp are built in the true
  relative frame, so every call needs the condition view's absolute elevation;
* **unconditional branch** (classifier-free guidance): zero condition image, ray maps, warp and
  class label; the score uses the conditional branch only;
* **sampling**: DDIM with the folder's scheduler, seeded; a zero-terminal-SNR step is taken with
  η = 0 (:func:`gen2sm.backbones.sampling.ddim_generate`); images are ``clamp((x + 1) / 2, 0, 1)``.

The folder layout is in :mod:`gen2sm.backbones.zero123_io`; the shipped model's architecture and
training schedule are :mod:`gen2sm.backbones.shipped`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import torch

from gen2sm.backbones.base import Capabilities, Condition, resolve_device, resolve_dtype
from gen2sm.backbones.pathways import RAY_FOV, check_pathways, pathway_input
from gen2sm.backbones.sampling import UNetBackbone
from gen2sm.backbones.zero123_io import check_pixel_components, load_pixel_components, resolve_folder
from gen2sm.diffusion import ddim_scheduler

__all__ = ["PixelBackbone"]


class PixelBackbone(UNetBackbone):
    """A pixel-space Zero123-style model with camera pathways (see the module docstring).

    Build it with :meth:`from_pretrained` (a folder written by ``gen2sm train`` or the shipped one,
    :func:`gen2sm.backbones.shipped.load_shipped`) or from a UNet.

    Args:
        unet: ``UNet2DConditionModel`` with ``2 C (+ 6 rays) (+ 4 warp)`` input and ``C`` output channels.
        pathways: the camera pathways the UNet was trained with (``camera_rays``, ``camera_warp``,
            ``camera_film``).
        scheduler_config: the model's ``DDIMScheduler`` config (noise schedule, prediction type).
        max_rows: rows per UNet call inside :meth:`predict_noise` (``None``: all at once).
        gradient_checkpointing: checkpoint the UNet blocks when gradients are needed.
        info: provenance recorded in :meth:`identity` (folder, licence, training, ...).
        ray_fov: field of view (degrees) of the ray maps and the warp.
        depth_net: the depth network of a ``camera_splat`` model (required by that pathway).
    """

    #: the "latent" is the image (kept as an attribute for code that asks)
    pixel = True

    def __init__(
        self,
        unet: Any,
        pathways: Sequence[str] = (),
        scheduler_config: Mapping[str, Any] | None = None,
        max_rows: int | None = None,
        gradient_checkpointing: bool = False,
        info: Mapping[str, Any] | None = None,
        ray_fov: float = RAY_FOV,
        depth_net: torch.nn.Module | None = None,
    ) -> None:
        super().__init__()
        self.pathways = check_pathways(pathways)
        check_pixel_components(unet, self.pathways)
        if ("camera_splat" in self.pathways) != (depth_net is not None):
            raise ValueError("a camera_splat model needs its depth network (depth_net=, the folder's depth/), and only such a model takes one")
        self.depth_net = None if depth_net is None else depth_net.requires_grad_(False).eval()
        if scheduler_config is None:
            raise ValueError("a pixel-space model needs its scheduler_config (the folder's scheduler/scheduler_config.json)")
        self.scheduler_config = dict(scheduler_config)
        sched = ddim_scheduler(self.scheduler_config)
        self.prediction_type = str(sched.config.prediction_type)
        self.unet = unet.requires_grad_(False).eval()
        if gradient_checkpointing:
            unet.enable_gradient_checkpointing()
        self.max_rows = max_rows
        self.ray_fov = float(ray_fov)
        self.info = dict(info or {})
        self.register_buffer("_alphas_cumprod", sched.alphas_cumprod.to(torch.float64), persistent=False)
        size = int(unet.config.sample_size)
        self.capabilities = Capabilities(
            latent_shape=(int(unet.config.out_channels), size, size),
            image_size=size,
            pose_signature="relative+condition_elevation",
            prediction_type=self.prediction_type,
            license=str(self.info.get("license", "unknown")),
        )

    # -- construction ------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(
        cls,
        path: str | os.PathLike,
        dtype: torch.dtype | str = torch.float32,
        device: torch.device | str = "cpu",
        variant: str | None = None,
        **kwargs: Any,
    ) -> PixelBackbone:
        """Load a pixel-space model folder (layout in :mod:`gen2sm.backbones.zero123_io`), local files only.

        Args:
            path: the folder (``unet/``, ``scheduler/``, ``gen2sm.json`` with ``"latent": "pixel"``).
            dtype: dtype of the UNet (names like ``"bf16"`` work too); score arithmetic stays float32.
            device: device of the UNet; ``"auto"`` picks CUDA when available.
            variant: weight-file variant, e.g. ``"fp16"``.
            **kwargs: ``max_rows``, ``gradient_checkpointing``; ``pathways``, ``scheduler_config`` and
                ``ray_fov`` default to what the folder declares.

        Raises:
            ValueError: a missing or inconsistent folder (the message names the file).
        """
        unet, info = load_pixel_components(path, dtype=resolve_dtype(dtype), variant=variant)
        if info.get("latent") != "pixel":
            raise ValueError(f"'{path}' is not a pixel-space model folder (its gen2sm.json lacks \"latent\": \"pixel\")")
        kwargs.setdefault("pathways", info.get("pathways", ()))
        kwargs.setdefault("scheduler_config", info.get("scheduler_config"))
        kwargs.setdefault("ray_fov", float(info.get("ray_fov", RAY_FOV)))
        if "camera_splat" in kwargs["pathways"] and "depth_net" not in kwargs:
            from gen2sm.backbones.depth import DepthNet

            kwargs["depth_net"] = DepthNet.from_pretrained(resolve_folder(path) / "depth").float()
        return cls(unet, info=info, **kwargs).to(resolve_device(device))

    def identity(self) -> dict[str, Any]:
        return {
            **super().identity(),
            "source": str(self.info.get("source", "components")),
            "ema": self.info.get("ema"),
            "dtype": str(self.dtype).replace("torch.", ""),
            "pathways": list(self.pathways),
            "prediction_type": self.prediction_type,
        }

    # -- interface ---------------------------------------------------------------------------------
    @torch.no_grad()
    def encode(self, images: torch.Tensor, meta: Sequence[Mapping[str, Any]] | None = None) -> Condition:
        """``concat``: the image itself, ``2 x - 1`` at the model size ``(B, C, S, S)``; with ``camera_splat``
        also its ``depth`` ``(B, 1, S, S)`` float32 from the model's depth network."""
        concat = self._model_input(images)
        if self.depth_net is None:
            return Condition({"concat": concat})
        with torch.autocast(concat.device.type, enabled=False):
            depth = self.depth_net(((concat.float() + 1.0) / 2.0).clamp(0.0, 1.0)).float()
        return Condition({"concat": concat, "depth": depth})

    @torch.no_grad()
    def encode_target(
        self,
        images: torch.Tensor,
        generator: torch.Generator | None = None,
        meta: Sequence[Mapping[str, Any]] | None = None,
    ) -> torch.Tensor:
        """``2 x - 1`` at the model size, float32 (deterministic: the image is the latent)."""
        return self._model_input(images).float()

    def _output(self, x_t: torch.Tensor, t: torch.Tensor, inputs: Mapping[str, Any], unconditional: torch.Tensor | None) -> torch.Tensor:
        """The UNet's raw output (ε or v) in the model dtype; ``inputs``: ``concat`` and the viewpoint rows."""
        x_t = x_t.to(self.dtype)
        inp, labels = pathway_input(
            x_t, inputs["concat"].to(self.dtype), inputs["d_elevation"], inputs["d_azimuth"], inputs["d_radius"],
            self.pathways, self.ray_fov, unconditional, inputs["cond_elevation"], inputs.get("depth"),
        )
        return self.unet(inp, t.to(self.device), encoder_hidden_states=None, class_labels=labels).sample

    def _rows(self, cond: Condition, n: int, d_elevation: torch.Tensor, d_azimuth: torch.Tensor, d_radius: torch.Tensor,
              cond_elevation: torch.Tensor | None):
        """``concat`` and the relative viewpoint rows ``(n,)`` float32 on the model's device; the condition elevation is required."""
        if cond_elevation is None:
            raise ValueError(
                "this pathway model needs the absolute elevation of each condition view (cond_elevation, radians): "
                "its ray maps and warp are built in the true relative frame"
            )
        ce = torch.as_tensor(cond_elevation).float().reshape(-1).to(self.device)
        de, da, dr = (torch.broadcast_to(torch.as_tensor(x).float().reshape(-1).to(self.device), (n,))
                      for x in (d_elevation, d_azimuth, d_radius))
        ce = ce.expand(n) if ce.numel() == 1 else ce
        if "camera_splat" in self.pathways and "depth" not in cond.tensors:
            raise ValueError("this camera_splat model's condition has no depth: encode the condition with this model's encode()")
        depth = cond.tensors.get("depth")
        return lambda sl: {"concat": cond["concat"][sl], "d_elevation": de[sl], "d_azimuth": da[sl], "d_radius": dr[sl],
                           "cond_elevation": ce[sl], **({} if depth is None else {"depth": depth[sl]})}

    def _decode(self, latents: torch.Tensor) -> torch.Tensor:
        """The latent is the image."""
        return latents

    def scheduler(self) -> Any:
        """A fresh DDIM scheduler of the model (its folder's scheduler config)."""
        return ddim_scheduler(self.scheduler_config)
