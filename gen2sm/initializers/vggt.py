r"""``vggt``: an adapter for VGGT (Wang et al., CVPR 2025), a feed-forward model of cameras from images.

VGGT is not on the package registry and its weights are not downloaded here: install it from its
repository (``pip install git+https://github.com/facebookresearch/vggt``) and put its weights file
(``model.pt`` or a ``.safetensors`` of the ``VGGT`` state dict, e.g. from the ``facebook/VGGT-1B``
model page) on the machine, then ``initializer=vggt initializer.weights=FILE`` (or
``gen2sm eval --method vggt initializer.weights=FILE``).

What is called (the package's documented API):

* ``vggt.models.vggt.VGGT()`` — the model; its state dict is loaded from ``weights`` (safetensors, or
  ``torch.load(..., weights_only=True)``: never unpickled);
* ``model(images)`` with ``images`` ``(1, S, 3, H, W)`` in [0, 1] (``H, W`` multiples of 14; VGGT's
  own loader resizes to width 518) returns a dict whose ``"pose_enc"`` is ``(1, S, 9)``;
* ``vggt.utils.pose_enc.pose_encoding_to_extri_intri(pose_enc, (H, W))`` returns the extrinsics
  ``(1, S, 3, 4)``: **camera from world, OpenCV** (x right, y down, z forward), the first camera's
  frame being the world's.

The two prepared (look-at warped, white background) images go in, reference first, resized to
``image_size``; the warped query camera's rotation relative to the warped reference's is
:math:`R_w = R_1 R_0^\top` (with :math:`R_0 = I` as VGGT predicts it, kept general), the same
quantity as the essential initializer's, turned into a viewpoint the same way
(:func:`gen2sm.initializers.base.proposal_from_rotation`). VGGT gives no confidence in the relative
pose: the proposal's is ``confidence`` (a setting).
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gen2sm.initializers.base import Initializer, Proposal, proposal_from_rotation

__all__ = ["VGGTInitializer", "INSTALL"]

#: how to get VGGT (printed when it is missing)
INSTALL = ("install VGGT from its repository (it is not on the package registry): "
           "pip install git+https://github.com/facebookresearch/vggt, and put its weights file on this machine "
           "(initializer.weights=FILE: model.pt or .safetensors of the VGGT state dict)")


class VGGTInitializer(Initializer):
    """The VGGT adapter (module docstring).

    Args:
        weights: the local weights file (``.pt``/``.pth`` loaded with ``weights_only=True``, or ``.safetensors``).
        device: where the model runs.
        dtype: the model's dtype (``"float32"``, ``"bfloat16"``, ``"float16"``); the rotation is read in float64.
        image_size: the side the prepared images are resized to (a multiple of 14; VGGT's 518).
        confidence: the confidence given to its proposal, in [0, 1].
        package: the importable package name (``"vggt"``; a test passes its stand-in's).

    Raises:
        ValueError: a bad setting. A missing package or weights file raises when the model is first needed
            (:meth:`model`), with what to do.
    """

    name = "vggt"
    license = "VGGT's weights: the licence on their model card (the VGGT-1B weights are for non-commercial use)"

    def __init__(self, weights: str | os.PathLike | None = None, device: str = "cpu", dtype: str = "float32", image_size: int = 518,
                 confidence: float = 0.5, package: str = "vggt") -> None:
        if dtype not in ("float32", "bfloat16", "float16"):
            raise ValueError(f"dtype must be float32, bfloat16 or float16, got {dtype!r}")
        if not (isinstance(image_size, int) and image_size >= 14 and image_size % 14 == 0):
            raise ValueError(f"image_size must be a positive multiple of 14 (VGGT's patch size), got {image_size!r}")
        if not 0.0 <= float(confidence) <= 1.0:
            raise ValueError(f"confidence must be in [0, 1], got {confidence}")
        self.weights = None if weights is None else Path(weights)
        self.device, self.dtype, self.image_size = torch.device(device), getattr(torch, dtype), int(image_size)
        self.confidence, self.package = float(confidence), str(package)
        self._model: Any = None
        self._decode: Any = None

    def identity(self) -> dict:
        return {"name": self.name, "weights": None if self.weights is None else self.weights.name, "image_size": self.image_size,
                "dtype": str(self.dtype).replace("torch.", "")}

    def model(self) -> Any:
        """The loaded VGGT model (loaded once).

        Raises:
            ValueError: the package is not installed, or the weights file is unset or missing (the message says how to get them).
        """
        if self._model is not None:
            return self._model
        try:
            models = importlib.import_module(f"{self.package}.models.vggt")
            pose_enc = importlib.import_module(f"{self.package}.utils.pose_enc")
        except ImportError as exc:
            raise ValueError(f"initializer=vggt: the '{self.package}' package is not importable ({exc}); {INSTALL}") from exc
        if self.weights is None or not self.weights.is_file():
            where = "unset" if self.weights is None else f"'{self.weights}' does not exist"
            raise ValueError(f"initializer=vggt: the weights file is {where}; {INSTALL}")
        if self.weights.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(self.weights))
        else:
            state = torch.load(self.weights, map_location="cpu", weights_only=True)
        model = models.VGGT()
        model.load_state_dict(state)
        self._model = model.to(device=self.device, dtype=self.dtype).eval()
        self._decode = pose_enc.pose_encoding_to_extri_intri
        return self._model

    def extrinsics(self, reference: Any, query: Any) -> np.ndarray:
        """VGGT's ``(2, 3, 4)`` float64 camera-from-world extrinsics of the two prepared images (OpenCV)."""
        model = self.model()
        images = torch.stack([torch.as_tensor(v.image, dtype=torch.float32) for v in (reference, query)])
        if images.shape[-1] != self.image_size or images.shape[-2] != self.image_size:
            images = torch.nn.functional.interpolate(images, size=(self.image_size, self.image_size), mode="bilinear",
                                                     align_corners=False, antialias=True)
        images = images.clamp(0.0, 1.0)[None].to(device=self.device, dtype=self.dtype)
        with torch.no_grad():
            out = model(images)
        extrinsic, _ = self._decode(out["pose_enc"], (self.image_size, self.image_size))
        return torch.as_tensor(extrinsic)[0].detach().double().cpu().numpy()

    def propose(self, reference: Any, query: Any, reference_elevation: float) -> list[Proposal]:
        E = self.extrinsics(reference, query)
        R0, R1 = E[0, :3, :3], E[1, :3, :3]
        R_w = R1 @ R0.T
        return [proposal_from_rotation(R_w, reference_elevation, self.confidence, {"model": "vggt"})]
