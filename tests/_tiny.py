"""A small pixel-space pathway model folder for fast tests (the shipped architecture, fewer channels)."""

from __future__ import annotations

from pathlib import Path

import torch

from gen2sm.backbones.shipped import build_shipped_unet, save_shipped

SMALL = {"block_out_channels": [8, 16, 16], "norm_num_groups": 8, "attention_head_dim": 8, "sample_size": 16}


def small_unet(seed: int = 0):
    return build_shipped_unet(seed, **SMALL)


def tiny_folder(root: Path, seed: int = 0, dtype: torch.dtype | None = None) -> Path:
    """Write a small random pathway model to ``root / 'tiny'``."""
    return save_shipped(root / "tiny", small_unet(seed), {"note": "test fixture"}, dtype=dtype)
