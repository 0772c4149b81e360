r"""The Lightning module that trains gen2sm's small Zero123-style model.

One training step (through the inference code path's :func:`gen2sm.backbones.pathways.pathway_input`
and the noise arithmetic of :mod:`gen2sm.diffusion`):

1. a batch of (condition, target) pairs of one object and their camera delta (:class:`PairBatch`);
2. ``x0 = 2 target - 1``, ``c_concat = 2 condition - 1`` (pixel space);
3. ``t``: with probability ``focus_fraction`` uniform in ``t_focus`` (around the score's timesteps
   400–422), otherwise uniform in ``[0, 999]``; ``x_t = √ᾱ x0 + √(1-ᾱ) ε``;
4. with probability ``p_uncond`` the condition image, ray maps and camera label are zeroed (the
   classifier-free-guidance branch);
5. the loss is the MSE of the predicted ``v = √ᾱ ε - √(1-ᾱ) x0``.

With the ``camera_splat`` pathway the condition's depth comes from the model's own depth network
(:class:`gen2sm.backbones.depth.DepthNet`, started from ``depth_net``) on the condition image — the
depth the model will see at test time, not the render's — and the network is trained **end to end**
through the denoising loss (learning rate ``depth_lr``; 0 freezes it): the splat is differentiable in
the depth, so the depth is tuned for what the UNet needs, including the framing that a viewpoint
delta does not carry.

An exponential moving average of the weights (``ema``, and ``depth_ema``) is what diagnostics use and
what is exported.
"""

from __future__ import annotations

import copy
from typing import Any

import lightning as L
import torch

from gen2sm.backbones.pathways import RAY_CHANNELS, RAY_FOV, SPLAT_CHANNELS, WARP_CHANNELS, check_pathways, pathway_input
from gen2sm.backbones.pixel import PixelBackbone
from gen2sm.backbones.shipped import SHIPPED_PROVENANCE, SHIPPED_SCHEDULER_CONFIG, build_shipped_unet, shipped_scheduler
from gen2sm.diffusion import add_noise, v_target
from gen2sm.training.data import PairBatch

__all__ = ["NovelViewModule", "warm_start"]


def _input_blocks(image_channels: int, pathways: tuple[str, ...]) -> dict[str, slice]:
    """The UNet input's channel blocks by name, in :func:`pathway_input`'s order."""
    sizes = [("x_t", image_channels), ("condition", image_channels), ("camera_rays", RAY_CHANNELS),
             ("camera_warp", WARP_CHANNELS), ("camera_splat", SPLAT_CHANNELS)]
    out, start = {}, 0
    for name, n in sizes:
        if name in ("x_t", "condition") or name in pathways:
            out[name] = slice(start, start + n)
            start += n
    return out


def warm_start(unet: torch.nn.Module, folder: str, pathways: tuple[str, ...] | None = None) -> list[str]:
    """Copy the weights of the model in ``folder`` into ``unet`` (see ``NovelViewModule(init_from=...)``).

    Every parameter of the same name and shape is copied. The input convolution is copied block by
    block (:func:`pathway_input`'s order; the source's blocks read from its ``gen2sm.json``): blocks of
    both models are copied, new ones start at zero, and a ``camera_splat`` block of a model whose
    source had ``camera_warp`` instead starts from the warp's weights on its first four channels
    (warped image and mask mean the same in both), so the warm start computes nearly what it did.

    Args:
        unet: the model to fill.
        folder: a model folder (``unet/``, ``gen2sm.json``).
        pathways: ``unet``'s pathways (default: the source's).

    Returns:
        The names of the parameters that could not be copied (left as initialised).
    """
    import json
    from pathlib import Path

    from safetensors.torch import load_file

    path = Path(folder) / "unet" / "diffusion_pytorch_model.safetensors"
    if not path.is_file():
        raise ValueError(f"init_from: no {path}")
    src = load_file(str(path))
    prov = Path(folder) / "gen2sm.json"
    src_pathways = tuple(json.loads(prov.read_text()).get("pathways", ())) if prov.is_file() else None
    pathways = src_pathways if pathways is None else tuple(pathways)
    skipped = []
    with torch.no_grad():
        for name, p in unet.state_dict().items():
            w = src.get(name)
            if w is None:
                skipped.append(name)
            elif name == "conv_in.weight" and src_pathways is not None and pathways is not None and w.shape[0] == p.shape[0] \
                    and w.shape[2:] == p.shape[2:]:
                c = int(unet.config.out_channels)
                have, want = _input_blocks(c, src_pathways), _input_blocks(c, pathways)
                if max(sl.stop for sl in have.values()) != w.shape[1] or max(sl.stop for sl in want.values()) != p.shape[1]:
                    skipped.append(name)  # the folders' declared pathways do not match the weights
                    continue
                p.zero_()
                for block, sl in want.items():
                    if block in have:
                        p[:, sl].copy_(w[:, have[block]].to(p.dtype))
                    elif block == "camera_splat" and "camera_warp" in have:
                        p[:, sl.start: sl.start + WARP_CHANNELS].copy_(w[:, have["camera_warp"]].to(p.dtype))
            elif w.shape == p.shape:
                p.copy_(w.to(p.dtype))
            elif name == "conv_in.weight" and w.shape[0] == p.shape[0] and w.shape[1] < p.shape[1] and w.shape[2:] == p.shape[2:]:
                p.zero_()
                p[:, : w.shape[1]].copy_(w.to(p.dtype))
            else:
                skipped.append(name)
    return skipped


class NovelViewModule(L.LightningModule):
    """Trains a pixel-space pathway UNet (:mod:`gen2sm.backbones.shipped`).

    Args:
        unet_overrides: changes to :data:`~gen2sm.backbones.shipped.SHIPPED_UNET_CONFIG`.
        lr: AdamW learning rate after warm-up.
        warmup_steps: linear warm-up steps.
        weight_decay: AdamW weight decay.
        ema_decay: decay of the weight average (ramped up as ``min(decay, (1 + n) / (10 + n))``).
        p_uncond: probability of an unconditional row.
        t_focus: ``(lo, hi)`` timesteps of the focused draws.
        focus_fraction: fraction of focused timestep draws.
        seed: initialisation seed.
        init_from: optional model folder (``unet/``) to start from (:func:`warm_start`: new pathway
            channels start at zero, or from the proxy warp's for the depth splat).
        pathways: the camera pathways (default: ``SHIPPED_PROVENANCE``'s rays, proxy warp and FiLM; the
            shipped model has ``SHIPPED_PATHWAYS``).
        depth_net: a :class:`~gen2sm.backbones.depth.DepthNet` folder to start the depth network from
            (required with ``camera_splat``; ``gen2sm train-depth``).
        depth_lr: learning rate of the depth network, trained end to end (0: frozen).
    """

    def __init__(
        self,
        unet_overrides: dict[str, Any] | None = None,
        lr: float = 3e-4,
        warmup_steps: int = 200,
        weight_decay: float = 0.0,
        ema_decay: float = 0.999,
        p_uncond: float = 0.1,
        t_focus: tuple[int, int] = (300, 500),
        focus_fraction: float = 0.5,
        seed: int = 0,
        init_from: str | None = None,
        pathways: tuple[str, ...] | None = None,
        depth_net: str | None = None,
        depth_lr: float = 1e-4,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.pathways = check_pathways(SHIPPED_PROVENANCE["pathways"] if pathways is None else pathways)
        self.unet = build_shipped_unet(seed, pathways=self.pathways, **(unet_overrides or {}))
        if init_from:
            warm_start(self.unet, init_from, self.pathways)
        self.ema = copy.deepcopy(self.unet).requires_grad_(False).eval()
        self.depth_net = self.depth_ema = None
        if "camera_splat" in self.pathways:
            from gen2sm.backbones.depth import DepthNet

            if not depth_net:
                raise ValueError("the camera_splat pathway needs a depth network to start from (depth_net=FOLDER; gen2sm train-depth)")
            self.depth_net = DepthNet.from_pretrained(depth_net).train()
            self.depth_net.requires_grad_(float(depth_lr) > 0)
            self.depth_ema = copy.deepcopy(self.depth_net).requires_grad_(False).eval()
        self.register_buffer("alphas_cumprod", shipped_scheduler().alphas_cumprod.float(), persistent=False)
        self._gen = torch.Generator().manual_seed(seed + 1)

    # -- training ----------------------------------------------------------------------------------
    def _timesteps(self, n: int) -> torch.Tensor:
        lo, hi = self.hparams.t_focus
        focus = torch.randint(int(lo), int(hi) + 1, (n,), generator=self._gen)
        uniform = torch.randint(0, self.alphas_cumprod.numel(), (n,), generator=self._gen)
        pick = torch.rand(n, generator=self._gen) < self.hparams.focus_fraction
        return torch.where(pick, focus, uniform)

    def loss(self, batch: PairBatch, unet: torch.nn.Module | None = None) -> torch.Tensor:
        """The v-prediction loss of a batch (``unet`` defaults to the trained one)."""
        unet = self.unet if unet is None else unet
        dev = self.alphas_cumprod.device
        x0 = 2.0 * batch.target.to(dev) - 1.0
        concat = 2.0 * batch.condition.to(dev) - 1.0
        n = x0.shape[0]
        t = self._timesteps(n).to(dev)
        noise = torch.randn(x0.shape, generator=self._gen).to(dev)
        x_t = add_noise(x0, noise, t, self.alphas_cumprod)
        v = v_target(x0, noise, t, self.alphas_cumprod)
        uncond = (torch.rand(n, generator=self._gen) < self.hparams.p_uncond).to(dev)
        depth = None
        if self.depth_net is not None:
            net = self.depth_net if unet is self.unet else self.depth_ema
            with torch.autocast(dev.type, enabled=False):
                depth = net(batch.condition.to(dev).float())
        inp, labels = pathway_input(x_t, concat, batch.d_elevation.to(dev), batch.d_azimuth.to(dev), batch.d_radius.to(dev),
                                    self.pathways, RAY_FOV, uncond, batch.cond_elevation.to(dev), depth)
        out = unet(inp, t, encoder_hidden_states=None, class_labels=labels).sample
        return (out.float() - v).pow(2).mean()

    def training_step(self, batch: PairBatch, batch_idx: int) -> torch.Tensor:
        loss = self.loss(batch)
        self.log("train/loss", loss, prog_bar=True, on_step=True, batch_size=batch.target.shape[0])
        return loss

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        n = self.global_step
        decay = min(self.hparams.ema_decay, (1.0 + n) / (10.0 + n))
        with torch.no_grad():
            for e, p in zip(self.ema.parameters(), self.unet.parameters()):
                e.lerp_(p.detach(), 1.0 - decay)
            if self.depth_net is not None:
                for e, p in zip(self.depth_ema.parameters(), self.depth_net.parameters()):
                    e.lerp_(p.detach(), 1.0 - decay)

    def configure_optimizers(self) -> Any:
        groups = [{"params": list(self.unet.parameters()), "lr": self.hparams.lr}]
        if self.depth_net is not None and float(self.hparams.depth_lr) > 0:
            groups.append({"params": list(self.depth_net.parameters()), "lr": float(self.hparams.depth_lr)})
        opt = torch.optim.AdamW(groups, lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)
        warm = max(1, int(self.hparams.warmup_steps))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / warm))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # -- inference ---------------------------------------------------------------------------------
    def backbone(self, ema: bool = True) -> PixelBackbone:
        """A :class:`PixelBackbone` around a float32 copy of the (EMA) weights, for diagnostics."""
        unet = copy.deepcopy(self.ema if ema else self.unet).float().eval()
        depth = None if self.depth_net is None else copy.deepcopy(self.depth_ema if ema else self.depth_net).float().eval()
        return PixelBackbone(
            unet, pathways=self.pathways, scheduler_config=SHIPPED_SCHEDULER_CONFIG, depth_net=depth,
            info={"source": f"training step {self.global_step}", "license": SHIPPED_PROVENANCE["license"]},
        )
