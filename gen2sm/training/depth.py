"""Train :class:`gen2sm.backbones.depth.DepthNet` on rendered depth, on a CPU.

Data: prepared views of procedural objects with their depth in the looked-at camera
(:func:`gen2sm.data.view_bank.render_prepared`), by default the main model's training objects
(``procedural:20`` onwards), never the held-out ones (``100000`` onwards). Loss: the L1 distance of
log-depths on the object's pixels that have a depth; horizontal flips as augmentation (a mirrored
view has the mirrored depth). Deterministic for a seed.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tqdm.auto import tqdm

from gen2sm.backbones.depth import DepthNet

__all__ = ["depth_data", "depth_loss", "depth_error", "train_depth"]


def depth_data(objects: Sequence[str], views: int, seed: int = 0, size: int = 32, progress: bool = True
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(images (N, 3, S, S), depths (N, S, S), masks (N, S, S))`` of prepared renders."""
    from gen2sm.data.view_bank import render_prepared

    vs = render_prepared(objects, views, seed=seed, size=size, progress=progress)
    return (torch.stack([v.image for v in vs]), torch.stack([v.depth for v in vs]), torch.stack([v.mask for v in vs]))


def depth_loss(pred: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean ``|log pred - log depth|`` over the object's pixels with a depth (``(B, 1|, S, S)`` inputs)."""
    pred = pred.reshape(depth.shape)
    keep = mask & (depth > 0)
    if not bool(keep.any()):
        raise ValueError("no pixel with a depth in the batch")
    return (torch.log(pred[keep].clamp(min=1e-6)) - torch.log(depth[keep])).abs().mean()


@torch.no_grad()
def depth_error(net: DepthNet, images: torch.Tensor, depths: torch.Tensor, masks: torch.Tensor, batch: int = 256) -> float:
    """Median relative depth error ``|pred - depth| / depth`` over the object's pixels with a depth."""
    errs = []
    for i in range(0, images.shape[0], batch):
        pred = net(images[i : i + batch])[:, 0]
        keep = masks[i : i + batch] & (depths[i : i + batch] > 0)
        errs.append(((pred - depths[i : i + batch]).abs() / depths[i : i + batch].clamp(min=1e-6))[keep])
    return float(torch.cat(errs).median())


def train_depth(
    images: torch.Tensor,
    depths: torch.Tensor,
    masks: torch.Tensor,
    steps: int = 1500,
    batch_size: int = 64,
    lr: float = 2e-3,
    seed: int = 0,
    channels: tuple[int, int, int] = (32, 64, 128),
    progress: bool = True,
) -> tuple[DepthNet, list[float]]:
    """Train a :class:`DepthNet` with AdamW and a cosine schedule; returns the network and the loss per step."""
    g = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        net = DepthNet(channels)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, steps))
    history = []
    net.train()
    for _ in tqdm(range(steps), desc="depth", disable=not progress):
        idx = torch.randint(0, images.shape[0], (batch_size,), generator=g)
        x, d, m = images[idx], depths[idx], masks[idx]
        flip = torch.rand(batch_size, generator=g) < 0.5
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        d = torch.where(flip[:, None, None], d.flip(-1), d)
        m = torch.where(flip[:, None, None], m.flip(-1), m)
        loss = depth_loss(net(x), d, m)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        history.append(float(loss.detach()))
    return net.eval(), history
