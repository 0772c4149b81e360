r"""A small depth network: the condition image's depth for a depth-reprojection pathway.

:class:`DepthNet` maps a prepared view (``(B, 3, S, S)`` in [0, 1], white background) to its depth in
the looked-at camera (``(B, 1, S, S)``, object units) as ``nominal · exp(f(image))``: a small U-Net
predicts the log-depth offset from the nominal camera distance, so an untrained network predicts
the plane through the object's centre (what :func:`gen2sm.eval.ceilings.predict_x0` calls the
``plane`` predictor). It is supervised on rendered depth (:func:`gen2sm.training.depth.train_depth`:
log-depth L1 on the object's pixels) and stored as its own folder (``config.json`` +
``model.safetensors``; :meth:`DepthNet.save`, :meth:`DepthNet.from_pretrained`), nothing unpickled.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["DepthNet"]


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, padding=1), nn.GroupNorm(8, c_out), nn.SiLU(),
                         nn.Conv2d(c_out, c_out, 3, padding=1), nn.GroupNorm(8, c_out), nn.SiLU())


class DepthNet(nn.Module):
    """Depth of a prepared view (module docstring).

    Args:
        channels: widths of the three U-Net levels.
        nominal: the depth an all-zero output means (the cameras' distance to the object centre).
    """

    def __init__(self, channels: tuple[int, int, int] = (32, 64, 128), nominal: float = 1.8) -> None:
        super().__init__()
        c1, c2, c3 = (int(c) for c in channels)
        self.config = {"channels": [c1, c2, c3], "nominal": float(nominal)}
        self.enc1, self.enc2, self.enc3 = _block(3, c1), _block(c1, c2), _block(c2, c3)
        self.dec2, self.dec1 = _block(c3 + c2, c2), _block(c2 + c1, c1)
        self.head = nn.Conv2d(c1, 1, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Depth ``(B, 1, S, S)`` (``S`` divisible by 4) of images ``(B, 3, S, S)`` in [0, 1]."""
        if images.ndim != 4 or images.shape[1] != 3 or images.shape[-1] % 4 or images.shape[-2] % 4:
            raise ValueError(f"images must have shape (B, 3, S, S) with S divisible by 4, got {tuple(images.shape)}")
        x = 2.0 * images - 1.0
        e1 = self.enc1(x)
        e2 = self.enc2(F.avg_pool2d(e1, 2))
        e3 = self.enc3(F.avg_pool2d(e2, 2))
        d2 = self.dec2(torch.cat([F.interpolate(e3, scale_factor=2.0, mode="nearest"), e2], 1))
        d1 = self.dec1(torch.cat([F.interpolate(d2, scale_factor=2.0, mode="nearest"), e1], 1))
        return self.config["nominal"] * torch.exp(self.head(d1))

    def save(self, folder: str | os.PathLike, info: dict[str, Any] | None = None) -> Path:
        """Write ``config.json`` (with ``info``) and ``model.safetensors`` to ``folder``."""
        from safetensors.torch import save_file

        root = Path(folder)
        root.mkdir(parents=True, exist_ok=True)
        save_file({k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}, str(root / "model.safetensors"))
        (root / "config.json").write_text(json.dumps({**self.config, "info": dict(info or {})}, indent=1))
        return root

    @classmethod
    def from_pretrained(cls, folder: str | os.PathLike) -> DepthNet:
        """Load a folder written by :meth:`save` (safetensors only).

        Raises:
            ValueError: a missing or malformed folder.
        """
        from safetensors.torch import load_file

        root = Path(folder)
        if not (root / "config.json").is_file() or not (root / "model.safetensors").is_file():
            raise ValueError(f"'{root}' is not a depth-network folder (config.json and model.safetensors)")
        cfg = json.loads((root / "config.json").read_text())
        net = cls(tuple(cfg["channels"]), float(cfg["nominal"]))
        net.load_state_dict(load_file(str(root / "model.safetensors")))
        return net.eval()
