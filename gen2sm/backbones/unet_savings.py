r"""Exact savings in the Zero123 UNet forward: single-token cross-attention and a shared, camera-independent prefix.

Zero123's UNet (diffusers' ``UNet2DConditionModel``, Stable Diffusion 1 layout) sees the camera only
through its cross-attention context, which is **one token** ``c = projection(cat[CLIP, T])``
``(B, 1, 768)``. Two exact consequences:

**(a) single-token cross-attention.** With one key, :math:`\mathrm{softmax}` over the keys is
exactly ``1`` for every query and head, so every cross-attention (``attn2`` of each
``BasicTransformerBlock``) returns

.. math::  \mathrm{attn2}(h, c) = W_o\,(W_v\,c) + b_o

for every query position: a per-row, per-channel bias, whatever ``h``. :func:`unet_forward` with
``single_token=True`` computes that bias (``to_out(to_v(c))``, ``(B, 1, C)``, broadcast over the
tokens) and skips ``norm2``, ``to_q``, ``to_k`` and the attention itself. Its gradient is the same
too: the softmax of one score has zero derivative, so nothing reaches ``to_k`` or ``to_q`` in the
full computation either. Equal to the full computation on the tiny and the real-size random UNets
within float rounding (tests: ``tests/backbones/test_unet_savings.py``). It saves little arithmetic —
the query projection of 16 blocks, about 1 % of the UNet's FLOPs at a 32² latent — and kernel
launches, which is what a GPU at small batches pays for; **on a CPU it is not a reliable speed-up**
(measured by ``benchmarks/unet_savings.py``), so
:class:`~gen2sm.backbones.zero123.Zero123Backbone` turns it on for CUDA only by default
(``single_token_attention="auto"``) and keeps diffusers' own call on a CPU.

**(b) camera-independent prefix.** Everything before the first cross-attention — the time
embedding, ``conv_in``, the first ResNet of ``down_blocks[0]``, and in its first transformer the
group norm, ``proj_in``, ``norm1`` and the self-attention ``attn1`` with its residual — depends on
``(x_t, t, c_concat)`` only, not on the camera. Rows that share ``(x_t, t, c_concat)`` and differ in
the camera (in the scores, the same target, condition and noise sample scored at K candidate
viewpoints) can compute that prefix **once per unique input** and expand it
(:func:`dedupe_rows`: exact equality of the UNet input bits and the timestep, or a caller's
``groups`` index, verified). The prefix is about 6 % of the real UNet's FLOPs at a 32² latent
(resnet 3.8 GFLOP + transformer input and self-attention 2.4 GFLOP of ~100), so the saving is at
most ``(1 - 1/K)`` of that (4 rows on 1 input: 4.5 % of the UNet's FLOPs): it pays when many rows
share an input (grid search: K candidates per input) and costs a ``torch.unique`` over the rows
otherwise.

By default ``share_prefix`` is off and single-token attention is on for CUDA only (above).
``benchmarks/unet_savings.py`` times every combination on a CPU against the plain diffusers call,
side by side, with the differences to the plain output; ``benchmarks/gpu_timing.py`` times them on
a GPU, where small kernels and launches dominate.

:func:`unet_forward` is gen2sm's own forward of ``UNet2DConditionModel`` for the Zero123 layout
(down blocks ``CrossAttnDownBlock2D``/``DownBlock2D``, mid ``UNetMidBlock2DCrossAttn``, up blocks
``UpBlock2D``/``CrossAttnUpBlock2D``), written by calling the model's own submodules (ResNets,
attention modules with their processors — by default diffusers' ``AttnProcessor2_0``, i.e.
``F.scaled_dot_product_attention`` —, norms, feed-forwards, up/down samplers) in the order of
diffusers' ``UNet2DConditionModel.forward`` and block forwards, with the same gradient
checkpointing. :func:`check_supported` refuses a model outside that layout (class embeddings,
FreeU, feed-forward chunking, GLIGEN, ...).

Why a forward of its own rather than diffusers' with a hook or a replaced module: (b) ends *inside*
``down_blocks[0]``, between the self- and the cross-attention of its first transformer block, where
the rows computed once are expanded to all; the stock ``UNet2DConditionModel``,
``CrossAttnDownBlock2D``, ``Transformer2DModel`` and ``BasicTransformerBlock`` forwards have no
seam there, so the stock forward could share the prefix only through per-call pre- and post-hooks
on each of the prefix's modules (the time embedding, ``conv_in``, the ResNet, the norm, ``proj_in``,
``norm1``, ``attn1``) that gather and re-expand the rows around each, which ``torch.compile`` of the
call (:class:`~gen2sm.backbones.zero123.Zero123Backbone`'s ``compile``) would have to trace; and (a)
skips ``norm2`` as well, which ``BasicTransformerBlock`` applies before it calls any attention
processor.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

__all__ = ["SUPPORTED_BLOCKS", "check_supported", "dedupe_rows", "unet_forward", "single_token_bias"]

#: the block classes :func:`unet_forward` implements
SUPPORTED_BLOCKS = {
    "down": ("CrossAttnDownBlock2D", "DownBlock2D"),
    "mid": ("UNetMidBlock2DCrossAttn",),
    "up": ("CrossAttnUpBlock2D", "UpBlock2D"),
}


# -- checks -------------------------------------------------------------------------------------------
def _transformers(unet: Any):
    for blocks in (unet.down_blocks, [unet.mid_block], unet.up_blocks):
        for blk in blocks:
            yield from getattr(blk, "attentions", None) or []


def check_supported(unet: Any, single_token: bool = False, share_prefix: bool = False) -> None:
    """Refuse a UNet that :func:`unet_forward` does not implement exactly.

    Args:
        unet: a diffusers ``UNet2DConditionModel``.
        single_token: also check what the single-token bias assumes of every ``attn2``.
        share_prefix: also check that ``down_blocks[0]`` is a ``CrossAttnDownBlock2D`` (where the prefix ends).

    Raises:
        ValueError: naming the first unsupported feature (use the plain ``unet(...)`` call for such a model).
    """
    name = type(unet).__name__
    if name != "UNet2DConditionModel":
        raise ValueError(f"unet_forward implements diffusers' UNet2DConditionModel, got {name}; turn the UNet savings off")
    cfg = unet.config

    def refuse(what: str) -> None:
        raise ValueError(f"unet_forward does not implement {what} (the Zero123 UNet has none); turn the UNet savings off for this model")

    if cfg.center_input_sample:
        refuse("center_input_sample")
    if getattr(unet, "class_embedding", None) is not None or cfg.class_embed_type is not None or cfg.num_class_embeds is not None:
        refuse("class embeddings")
    if cfg.addition_embed_type is not None:
        refuse(f"addition_embed_type={cfg.addition_embed_type!r}")
    if getattr(unet, "encoder_hid_proj", None) is not None:
        refuse("encoder_hid_proj")
    if getattr(unet, "position_net", None) is not None:
        refuse("GLIGEN (position_net)")
    if cfg.time_cond_proj_dim is not None:
        refuse("timestep_cond (time_cond_proj_dim)")
    for kind, blocks in (("down", unet.down_blocks), ("mid", [unet.mid_block]), ("up", unet.up_blocks)):
        for blk in blocks:
            if type(blk).__name__ not in SUPPORTED_BLOCKS[kind]:
                refuse(f"{kind} block {type(blk).__name__} (supported: {SUPPORTED_BLOCKS[kind]})")
            if kind == "up" and all(getattr(blk, k, None) for k in ("s1", "s2", "b1", "b2")):
                refuse("FreeU")
    for tr in _transformers(unet):
        if not tr.is_input_continuous:
            refuse("a Transformer2DModel on vectorised or patched inputs")
        for b in tr.transformer_blocks:
            if type(b).__name__ != "BasicTransformerBlock":
                refuse(f"transformer block {type(b).__name__}")
            if b.norm_type != "layer_norm":
                refuse(f"norm_type={b.norm_type!r}")
            if b.pos_embed is not None or b.only_cross_attention or b.attn2 is None:
                refuse("positional embeddings, only_cross_attention or a block without cross-attention")
            if b._chunk_size is not None:
                refuse("feed-forward chunking")
            if getattr(b, "fuser", None) is not None:
                refuse("GLIGEN (fuser)")
            if single_token:
                a = b.attn2
                if a.residual_connection or a.rescale_output_factor != 1.0 or a.spatial_norm is not None or a.group_norm is not None:
                    refuse("an attn2 with a residual connection, output rescaling, spatial or group norm (single-token bias)")
    if share_prefix and type(unet.down_blocks[0]).__name__ != "CrossAttnDownBlock2D":
        refuse("a shared prefix when down_blocks[0] has no cross-attention")


# -- dedupe -------------------------------------------------------------------------------------------
_BITS = {1: torch.uint8, 2: torch.int16, 4: torch.int32, 8: torch.int64}


def dedupe_rows(
    sample: torch.Tensor, timestep: torch.Tensor, groups: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The rows of a UNet call that share their input, by exact equality.

    Two rows share the prefix when their UNet input ``sample`` (``cat[x_t, c_concat]``) is equal bit
    for bit and their timesteps are equal (``-0.0`` and ``0.0`` count as different: conservative).

    Args:
        sample: UNet inputs ``(B, C, H, W)``, any float dtype.
        timestep: ``(B,)`` timesteps (int64 or float).
        groups: optional ``(B,)`` int64 group index from a caller that knows which rows share their
            input (e.g. the same target, condition and noise sample); it is **verified** (a cheap
            elementwise comparison against each group's first row) instead of searched.

    Returns:
        ``(first, inverse)``: ``first`` ``(U,)`` int64, the first row of each unique input, and
        ``inverse`` ``(B,)`` int64 with ``sample[first][inverse] == sample``; ``None`` when every
        row is unique (nothing to share).

    Raises:
        ValueError: ``groups`` of the wrong shape, or joining rows whose inputs differ.
    """
    B = sample.shape[0]
    if timestep.ndim != 1 or timestep.shape[0] != B:
        raise ValueError(f"timestep must have shape ({B},), got {tuple(timestep.shape)}")
    if groups is None:
        bits = sample.reshape(B, -1)
        bits = bits.contiguous().view(_BITS[bits.element_size()]).to(torch.int64)
        tbits = timestep.reshape(B, 1).to(torch.float64).view(torch.int64) if timestep.is_floating_point() else timestep.reshape(B, 1)
        key = torch.cat([tbits.to(device=bits.device, dtype=torch.int64), bits], 1)
        _, inverse = torch.unique(key, dim=0, return_inverse=True)
    else:
        if groups.shape != (B,) or groups.dtype not in (torch.int64, torch.int32):
            raise ValueError(f"groups must be an int64 tensor of shape ({B},), got {groups.dtype} {tuple(groups.shape)}")
        _, inverse = torch.unique(groups.to(sample.device), return_inverse=True)
    U = int(inverse.max()) + 1 if B else 0
    if U == B:
        return None
    rows = torch.arange(B, device=inverse.device)
    first = torch.full((U,), B, dtype=torch.int64, device=inverse.device).scatter_reduce(0, inverse, rows, "amin")
    if groups is not None:
        back = first[inverse]
        bits = sample.reshape(B, -1).contiguous().view(_BITS[sample.element_size()])
        same = torch.equal(bits, bits.index_select(0, back)) and torch.equal(timestep, timestep.index_select(0, back.to(timestep.device)))
        if not same:
            raise ValueError("groups joins rows whose x_t, t or c_concat differ: give one group index per distinct input, or groups=None")
    return first, inverse


# -- pieces -------------------------------------------------------------------------------------------
def _maybe_ckpt(owner: Any, fn: Callable, *args: Any) -> Any:
    """``fn(*args)``, checkpointed as diffusers does when ``owner`` has gradient checkpointing on and grad is enabled."""
    if torch.is_grad_enabled() and getattr(owner, "gradient_checkpointing", False):
        return owner._gradient_checkpointing_func(fn, *args)
    return fn(*args)


def single_token_bias(attn: Any, context: torch.Tensor) -> torch.Tensor:
    """The output of a cross-attention over one key: ``to_out(to_v(context))``, ``(B, 1, C)``.

    Args:
        attn: a diffusers ``Attention`` (``attn2``) without residual connection or output rescaling.
        context: ``(B, 1, D)`` the single context token, the module's dtype.

    Returns:
        ``(B, 1, C)``: add it to the hidden states ``(B, L, C)`` (broadcast over the L tokens).
    """
    if context.shape[1] != 1:
        raise ValueError(f"the single-token bias needs a context of one token, got {context.shape[1]}: turn single_token_attention off")
    return attn.to_out[1](attn.to_out[0](attn.to_v(context)))


def _self_attention(block: Any, h: torch.Tensor) -> torch.Tensor:
    """Step 0 of ``BasicTransformerBlock``: ``h + attn1(norm1(h))`` (camera-independent)."""
    return block.attn1(block.norm1(h), encoder_hidden_states=None, attention_mask=None) + h


def _cross_and_ff(block: Any, h: torch.Tensor, context: torch.Tensor, single_token: bool) -> torch.Tensor:
    """Steps 3 and 4 of ``BasicTransformerBlock``: cross-attention (or its single-token bias), then the feed-forward."""
    if single_token:
        h = single_token_bias(block.attn2, context) + h
    else:
        h = block.attn2(block.norm2(h), encoder_hidden_states=context, attention_mask=None) + h
    return block.ff(block.norm3(h)) + h


def _block(block: Any, h: torch.Tensor, context: torch.Tensor, single_token: bool) -> torch.Tensor:
    return _cross_and_ff(block, _self_attention(block, h), context, single_token)


def _tr_in(tr: Any, x: torch.Tensor) -> torch.Tensor:
    """``Transformer2DModel``'s continuous input: norm, ``proj_in``, ``(B, C, H, W) -> (B, HW, C')``."""
    b, _, hh, ww = x.shape
    h = tr.norm(x)
    if not tr.use_linear_projection:
        h = tr.proj_in(h)
        return h.permute(0, 2, 3, 1).reshape(b, hh * ww, h.shape[1])
    h = h.permute(0, 2, 3, 1).reshape(b, hh * ww, h.shape[1])
    return tr.proj_in(h)


def _tr_out(tr: Any, h: torch.Tensor, residual: torch.Tensor) -> torch.Tensor:
    """``Transformer2DModel``'s continuous output: ``proj_out``, back to ``(B, C, H, W)``, plus the residual."""
    b, _, hh, ww = residual.shape
    if not tr.use_linear_projection:
        h = h.reshape(b, hh, ww, h.shape[-1]).permute(0, 3, 1, 2).contiguous()
        h = tr.proj_out(h)
    else:
        h = tr.proj_out(h)
        h = h.reshape(b, hh, ww, h.shape[-1]).permute(0, 3, 1, 2).contiguous()
    return h + residual


def _transformer(tr: Any, x: torch.Tensor, context: torch.Tensor, single_token: bool, start: torch.Tensor | None = None,
                 first_done: bool = False) -> torch.Tensor:
    """``Transformer2DModel.forward`` (continuous input); ``start``/``first_done``: resume after the prefix."""
    h = _tr_in(tr, x) if start is None else start
    for i, blk in enumerate(tr.transformer_blocks):
        if i == 0 and first_done:  # the prefix ran norm1/attn1 of this block
            h = _maybe_ckpt(tr, lambda hh, c, b=blk: _cross_and_ff(b, hh, c, single_token), h, context)
        else:
            h = _maybe_ckpt(tr, lambda hh, c, b=blk: _block(b, hh, c, single_token), h, context)
    return _tr_out(tr, h, x)


# -- forward ------------------------------------------------------------------------------------------
def _prefix(unet: Any, sample: torch.Tensor, timestep: torch.Tensor,
            share: tuple[torch.Tensor, torch.Tensor] | None) -> tuple[torch.Tensor, ...]:
    """Step 1, camera-independent: ``(emb, h0, x, start)`` — the time embedding, ``conv_in``'s output and,
    when sharing, ``down_blocks[0]``'s first ResNet output ``x`` and its first transformer's tokens after
    ``attn1`` (``start``), computed on the rows ``share[0]`` and expanded by ``share[1]``; else ``x, start = None``."""
    src, t_src = (sample, timestep) if share is None else (sample.index_select(0, share[0]), timestep.index_select(0, share[0]))
    emb = unet.time_embedding(unet.time_proj(t_src).to(dtype=sample.dtype), None)
    if unet.time_embed_act is not None:
        emb = unet.time_embed_act(emb)
    h0 = unet.conv_in(src)
    if share is None:
        return emb, h0, None, None
    blk0 = unet.down_blocks[0]
    x = _maybe_ckpt(blk0, blk0.resnets[0], h0, emb)
    tr0 = blk0.attentions[0]
    start = _maybe_ckpt(tr0, lambda hh, b=tr0.transformer_blocks[0]: _self_attention(b, hh), _tr_in(tr0, x))
    return tuple(v.index_select(0, share[1]) for v in (emb, h0, x, start))


def _down(unet: Any, h: torch.Tensor, emb: torch.Tensor, context: torch.Tensor, single_token: bool,
          x: torch.Tensor | None, start: torch.Tensor | None) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
    """Step 2, the down blocks from ``conv_in``'s output ``h`` (resuming after the prefix when ``start`` is given):
    ``(h, skips)``."""
    res: tuple[torch.Tensor, ...] = (h,)
    for bi, blk in enumerate(unet.down_blocks):
        if type(blk).__name__ == "CrossAttnDownBlock2D":
            for i, (resnet, tr) in enumerate(zip(blk.resnets, blk.attentions)):
                if bi == 0 and i == 0 and start is not None:
                    h = _transformer(tr, x, context, single_token, start=start, first_done=True)
                else:
                    h = _maybe_ckpt(blk, resnet, h, emb)
                    h = _transformer(tr, h, context, single_token)
                res += (h,)
        else:
            for resnet in blk.resnets:
                h = _maybe_ckpt(blk, resnet, h, emb)
                res += (h,)
        if blk.downsamplers is not None:
            for down in blk.downsamplers:
                h = down(h)
            res += (h,)
    return h, res


def _mid(unet: Any, h: torch.Tensor, emb: torch.Tensor, context: torch.Tensor, single_token: bool) -> torch.Tensor:
    """Step 3, ``UNetMidBlock2DCrossAttn``: ResNet, then (transformer, ResNet) pairs."""
    mid = unet.mid_block
    h = mid.resnets[0](h, emb)
    for tr, resnet in zip(mid.attentions, mid.resnets[1:]):
        h = _transformer(tr, h, context, single_token)
        h = _maybe_ckpt(mid, resnet, h, emb)
    return h


def _up(unet: Any, h: torch.Tensor, res: tuple[torch.Tensor, ...], emb: torch.Tensor, context: torch.Tensor,
        single_token: bool, forward_upsample_size: bool) -> torch.Tensor:
    """Step 4, the up blocks, consuming the skips ``res`` of :func:`_down` from the last."""
    upsample_size = None
    for i, blk in enumerate(unet.up_blocks):
        n = len(blk.resnets)
        skips, res = res[-n:], res[:-n]
        if i < len(unet.up_blocks) - 1 and forward_upsample_size:
            upsample_size = res[-1].shape[2:]
        cross = type(blk).__name__ == "CrossAttnUpBlock2D"
        for j, resnet in enumerate(blk.resnets):
            h = torch.cat([h, skips[-1 - j]], dim=1)
            h = _maybe_ckpt(blk, resnet, h, emb)
            if cross:
                h = _transformer(blk.attentions[j], h, context, single_token)
        if blk.upsamplers is not None:
            for up in blk.upsamplers:
                h = up(h, upsample_size)
    return h


def unet_forward(
    unet: Any,
    sample: torch.Tensor,
    timestep: torch.Tensor,
    context: torch.Tensor,
    *,
    single_token: bool = False,
    share: tuple[torch.Tensor, torch.Tensor] | None = None,
    check: bool = True,
) -> torch.Tensor:
    """gen2sm's forward of a Zero123-layout ``UNet2DConditionModel``: equals ``unet(sample, timestep, encoder_hidden_states=context).sample``.

    Its own forward, not diffusers' with hooks, because of where the savings sit (module docstring).

    Args:
        unet: the diffusers UNet (:func:`check_supported` layout).
        sample: UNet input ``(B, C_in, H, W)`` in the model dtype (any memory format).
        timestep: ``(B,)`` timesteps (int64), or a scalar.
        context: cross-attention context ``(B, L, D)`` in the model dtype (``L = 1`` for ``single_token``).
        single_token: compute every ``attn2`` as its single-token bias (module docstring, (a)).
        share: ``(first, inverse)`` of :func:`dedupe_rows`: compute the camera-independent prefix on
            ``sample[first]`` only and expand it with ``inverse`` (module docstring, (b)).
        check: run :func:`check_supported` first.

    Returns:
        The UNet output ``(B, C_out, H, W)`` in the model dtype; differentiable in ``context`` (and so
        in the camera), and in ``sample`` (through the rows ``first`` when sharing).
    """
    if check:
        check_supported(unet, single_token=single_token, share_prefix=share is not None)
    if not torch.is_tensor(timestep):
        timestep = torch.tensor([timestep], device=sample.device)
    if timestep.ndim == 0:
        timestep = timestep[None]
    timestep = timestep.to(sample.device).expand(sample.shape[0])
    forward_upsample_size = any(d % 2**unet.num_upsamplers != 0 for d in sample.shape[-2:])
    emb, h0, x, start = _prefix(unet, sample, timestep, share)
    h, res = _down(unet, h0, emb, context, single_token, x, start)
    h = _mid(unet, h, emb, context, single_token)
    h = _up(unet, h, res, emb, context, single_token, forward_upsample_size)
    if unet.conv_norm_out is not None:
        h = unet.conv_act(unet.conv_norm_out(h))
    return unet.conv_out(h)
