"""kornia's LoFTR (a detector-free transformer matcher) loaded from a local weights file.

gen2sm never downloads weights. Get a LoFTR checkpoint once, on a machine with internet:

* One-2-3-45's choice (its elevation estimation matches with it), ScanNet-trained ``indoor_ds_new.ckpt``:
  https://cmp.felk.cvut.cz/~mishkdmy/models/loftr_indoor_ds_new.ckpt (load it with ``variant=indoor_new``);
* the MegaDepth-trained ``outdoor`` model: https://cmp.felk.cvut.cz/~mishkdmy/models/loftr_outdoor.ckpt.

and pass its path: ``elevation.matcher=loftr elevation.matcher_weights=PATH``. The file may be
such a checkpoint (a dict with ``state_dict``; read with ``torch.load(weights_only=True)``, never
unpickled) or a ``.safetensors`` file of the state dict.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from gen2sm.matching.base import Matcher, Matches, to_uint8
from gen2sm.pixels import to_float

__all__ = ["LoFTRMatcher", "load_loftr_state"]

#: how each published checkpoint was trained (kornia's ``pretrained`` names)
VARIANTS = ("outdoor", "indoor", "indoor_new")


def load_loftr_state(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """The LoFTR state dict of a weights file (module docstring), without unpickling anything.

    Raises:
        ValueError: the file is missing or holds no tensors.
    """
    p = Path(os.path.expanduser(str(path)))
    if not p.is_file():
        raise ValueError(
            f"LoFTR weights file '{p}' does not exist; gen2sm downloads nothing: fetch a checkpoint "
            "(see gen2sm.matching.loftr, e.g. loftr_indoor_ds_new.ckpt) and pass its path as matcher_weights"
        )
    if p.suffix == ".safetensors":
        from safetensors.torch import load_file

        state: Any = load_file(str(p))
    else:
        try:
            state = torch.load(str(p), map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same advice
            raise ValueError(f"cannot read LoFTR weights '{p}' with weights_only=True ({exc}); pass a LoFTR .ckpt or .safetensors") from exc
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    if not isinstance(state, dict) or not state or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"'{p}' holds no LoFTR state dict")
    return dict(state)


class LoFTRMatcher(Matcher):
    """LoFTR matches (kornia), the One-2-3-45 matcher.

    Args:
        weights: the weights file (module docstring); required.
        variant: which published model the file is (``indoor_new`` switches on the positional
            encoding fix that checkpoint was trained with).
        size: both images are matched as ``size × size`` grayscale (One-2-3-45: 480); keypoints are
            returned in the input's pixel coordinates.
        threshold: minimum match confidence (kornia's coarse threshold is applied first).
        device: where the network runs.

    Raises:
        ValueError: no or a missing weights file, an unknown variant, or weights of another model.
    """

    name = "loftr"

    def __init__(self, weights: str | os.PathLike | None = None, variant: str = "indoor_new", size: int = 480,
                 threshold: float = 0.0, device: str = "cpu") -> None:
        from kornia.feature import LoFTR

        if weights is None:
            raise ValueError(
                "the LoFTR matcher needs a weights file: pass matcher_weights=PATH (gen2sm downloads nothing; "
                "see gen2sm.matching.loftr for where to get one), or use matcher=sift"
            )
        if variant not in VARIANTS:
            raise ValueError(f"unknown LoFTR variant {variant!r}; known: {list(VARIANTS)}")
        if int(size) < 32 or int(size) % 8:
            raise ValueError(f"size must be a multiple of 8 and >= 32, got {size}")
        self.weights, self.variant, self.size, self.threshold = str(weights), variant, int(size), float(threshold)
        state = load_loftr_state(weights)
        net = LoFTR(pretrained=None)
        if variant == "indoor_new":  # the same switch kornia applies to this checkpoint
            from kornia.feature.loftr.utils.position_encoding import PositionEncodingSine

            net.config["coarse"]["temp_bug_fix"] = True
            net.pos_encoding = PositionEncodingSine(net.config["coarse"]["d_model"], temp_bug_fix=True)
        try:
            net.load_state_dict(state)
        except RuntimeError as exc:
            raise ValueError(f"'{weights}' does not hold LoFTR weights kornia can load: {str(exc).splitlines()[0]}") from exc
        self.device = torch.device(device)
        self.net = net.eval().to(self.device)

    def identity(self) -> dict:
        return {"name": self.name, "weights": Path(self.weights).name, "variant": self.variant, "size": self.size,
                "threshold": self.threshold}

    def _gray(self, image: np.ndarray) -> torch.Tensor:
        """``(1, 1, size, size)`` float32 grayscale in [0, 1] of an ``(H, W, 3)`` uint8 image (area resize), on the device."""
        g = cv2.resize(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY), (self.size, self.size), interpolation=cv2.INTER_AREA)
        return torch.from_numpy(to_float(g))[None, None].to(self.device)

    @torch.no_grad()
    def match(self, image0: Any, image1: Any) -> Matches:
        """LoFTR matches between two images (conventions of :mod:`gen2sm.matching.base`)."""
        a, b = to_uint8(image0), to_uint8(image1)
        out = self.net({"image0": self._gray(a), "image1": self._gray(b)})
        k0, k1 = out["keypoints0"].double().cpu().numpy(), out["keypoints1"].double().cpu().numpy()
        conf = out["confidence"].double().cpu().numpy()
        keep = conf >= self.threshold
        # pixel centres: x_in = (x_resized + 0.5) * W / size - 0.5
        scale0 = np.array([a.shape[1], a.shape[0]], dtype=np.float64) / self.size
        scale1 = np.array([b.shape[1], b.shape[0]], dtype=np.float64) / self.size
        return Matches((k0[keep] + 0.5) * scale0 - 0.5, (k1[keep] + 0.5) * scale1 - 0.5, np.clip(conf[keep], 0.0, 1.0))
