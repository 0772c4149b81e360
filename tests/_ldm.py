"""Build tiny *original-format* (LDM) Zero123 checkpoints for the conversion tests.

The inverse of diffusers' LDM → diffusers key mapping (written here from the LDM module layout,
not copied), plus an OpenAI-CLIP-style visual transformer as an independent reference for the CLIP
mapping. A checkpoint made from diffusers models and converted back must reproduce them exactly,
which is only possible if this inverse is exactly the inverse of diffusers' forward mapping.
"""

from __future__ import annotations

import torch
from torch import nn

RESNET = {"norm1": "in_layers.0", "conv1": "in_layers.2", "norm2": "out_layers.0", "conv2": "out_layers.3",
          "time_emb_proj": "emb_layers.1", "conv_shortcut": "skip_connection"}


def _resnet(rest: str) -> str:
    head, _, tail = rest.partition(".")
    return f"{RESNET[head]}.{tail}"


def unet_to_ldm(sd: dict[str, torch.Tensor], layers_per_block: int, attention_up: list[bool]) -> dict[str, torch.Tensor]:
    """diffusers UNet2DConditionModel state dict -> LDM ``model.diffusion_model.*`` keys."""
    L = layers_per_block
    top = {"conv_in": "input_blocks.0.0", "time_embedding.linear_1": "time_embed.0", "time_embedding.linear_2": "time_embed.2",
           "conv_norm_out": "out.0", "conv_out": "out.2"}
    out = {}
    for key, v in sd.items():
        p = key.split(".")
        new = None
        for a, b in top.items():
            if key.startswith(a + "."):
                new = b + key[len(a):]
        if new is None and p[0] == "down_blocks":
            b, kind = int(p[1]), p[2]
            if kind == "resnets":
                new = f"input_blocks.{1 + b * (L + 1) + int(p[3])}.0.{_resnet('.'.join(p[4:]))}"
            elif kind == "attentions":
                new = f"input_blocks.{1 + b * (L + 1) + int(p[3])}.1.{'.'.join(p[4:])}"
            elif kind == "downsamplers":
                new = f"input_blocks.{1 + b * (L + 1) + L}.0.op.{p[-1]}"
        elif new is None and p[0] == "mid_block":
            idx = {"resnets": {0: 0, 1: 2}, "attentions": {0: 1}}[p[1]][int(p[2])]
            rest = ".".join(p[3:])
            new = f"middle_block.{idx}.{_resnet(rest) if p[1] == 'resnets' else rest}"
        elif new is None and p[0] == "up_blocks":
            b, kind = int(p[1]), p[2]
            if kind == "resnets":
                new = f"output_blocks.{b * (L + 1) + int(p[3])}.0.{_resnet('.'.join(p[4:]))}"
            elif kind == "attentions":
                new = f"output_blocks.{b * (L + 1) + int(p[3])}.1.{'.'.join(p[4:])}"
            elif kind == "upsamplers":
                new = f"output_blocks.{b * (L + 1) + L}.{2 if attention_up[b] else 1}.conv.{p[-1]}"
        assert new is not None, key
        out["model.diffusion_model." + new] = v.clone()
    return out


def vae_to_ldm(sd: dict[str, torch.Tensor], n_levels: int) -> dict[str, torch.Tensor]:
    """diffusers AutoencoderKL state dict -> LDM ``first_stage_model.*`` keys (1x1 conv attention)."""
    out = {}
    attn = {"group_norm": "norm", "to_q": "q", "to_k": "k", "to_v": "v", "to_out.0": "proj_out"}
    for key, v in sd.items():
        p = key.split(".")
        side = p[0]
        new = key.replace("conv_norm_out", "norm_out")
        if len(p) > 1 and p[1] in ("down_blocks", "up_blocks"):
            i = int(p[2]) if p[1] == "down_blocks" else n_levels - 1 - int(p[2])
            level = "down" if p[1] == "down_blocks" else "up"
            if p[3] == "resnets":
                new = f"{side}.{level}.{i}.block.{p[4]}.{'.'.join(p[5:]).replace('conv_shortcut', 'nin_shortcut')}"
            else:  # downsamplers / upsamplers
                new = f"{side}.{level}.{i}.{'downsample' if level == 'down' else 'upsample'}.conv.{p[-1]}"
        elif len(p) > 1 and p[1] == "mid_block":
            if p[2] == "resnets":
                new = f"{side}.mid.block_{int(p[3]) + 1}.{'.'.join(p[4:]).replace('conv_shortcut', 'nin_shortcut')}"
            else:
                rest = ".".join(p[4:])
                for a, b in attn.items():
                    if rest.startswith(a + "."):
                        rest = b + rest[len(a):]
                new = f"{side}.mid.attn_1.{rest}"
                if v.ndim == 2:
                    v = v[:, :, None, None]
        out["first_stage_model." + new] = v.clone()
    return out


class OpenAIVisual(nn.Module):
    """The OpenAI CLIP VisionTransformer, as an independent reference (nn.MultiheadAttention)."""

    def __init__(self, width: int, layers: int, patch: int, image: int, out_dim: int) -> None:
        super().__init__()
        heads = max(1, width // 64)
        self.conv1 = nn.Conv2d(3, width, patch, patch, bias=False)
        self.class_embedding = nn.Parameter(torch.randn(width) * 0.1)
        self.positional_embedding = nn.Parameter(torch.randn((image // patch) ** 2 + 1, width) * 0.1)
        self.ln_pre, self.ln_post = nn.LayerNorm(width), nn.LayerNorm(width)
        self.proj = nn.Parameter(torch.randn(width, out_dim) * 0.1)
        self.transformer = nn.Module()
        self.transformer.resblocks = nn.ModuleList()
        for _ in range(layers):
            blk = nn.Module()
            blk.ln_1, blk.ln_2 = nn.LayerNorm(width), nn.LayerNorm(width)
            blk.attn = nn.MultiheadAttention(width, heads)
            blk.mlp = nn.Module()
            blk.mlp.c_fc, blk.mlp.c_proj = nn.Linear(width, 4 * width), nn.Linear(4 * width, width)
            self.transformer.resblocks.append(blk)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv1(x).flatten(2).transpose(1, 2)
        x = torch.cat([self.class_embedding.expand(x.shape[0], 1, -1), x], 1) + self.positional_embedding
        x = self.ln_pre(x).transpose(0, 1)  # (L, B, W)
        for blk in self.transformer.resblocks:
            h = blk.ln_1(x)
            x = x + blk.attn(h, h, h, need_weights=False)[0]
            h = blk.mlp.c_fc(blk.ln_2(x))
            x = x + blk.mlp.c_proj(h * torch.sigmoid(1.702 * h))  # QuickGELU
        return self.ln_post(x[0]) @ self.proj
