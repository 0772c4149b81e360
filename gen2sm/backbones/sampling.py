"""Classifier-free guidance and the DDIM sampling loop, shared by the diffusers-UNet backbones.

Both :class:`~gen2sm.backbones.zero123.Zero123Backbone` (latent space) and
:class:`~gen2sm.backbones.pixel.PixelBackbone` (pixel space) run a UNet under classifier-free
guidance and sample with DDIM; what differs — how a row's conditioning reaches the UNet, and how
a final latent becomes an image — is passed in as functions, so neither model needs a flag for the
other.

* :func:`guided_output` — the conditional output (``guidance == 1``) or
  ``out_u + s (out_c - out_u)`` computed in **one doubled batch** ``[unconditional, conditional]``;
* :func:`ddim_generate` — seeded DDIM sampling in chunks, with optional shared starting noise
  (common random numbers), decoded to images in [0, 1].
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tqdm.auto import tqdm

__all__ = ["RawOutput", "randn", "guided_output", "ddim_generate"]

#: ``(x_t, t, inputs, unconditional) -> raw UNet output``: ``inputs`` are the per-row conditioning
#: tensors of a model (``None`` entries allowed), ``unconditional`` an optional bool ``(B,)`` mask of
#: the rows that get the model's unconditional (guidance) branch.
RawOutput = Callable[[torch.Tensor, torch.Tensor, Mapping[str, Any], "torch.Tensor | None"], torch.Tensor]


def randn(shape: Sequence[int], generator: torch.Generator | None, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """Standard normal noise drawn float32 on the generator's device, then moved: seeded on any device."""
    gen_device = generator.device if generator is not None else device
    return torch.randn(tuple(shape), generator=generator, device=gen_device, dtype=torch.float32).to(device=device, dtype=dtype)


def guided_output(
    output: RawOutput, x_t: torch.Tensor, t: torch.Tensor, inputs: Mapping[str, Any], guidance: float
) -> torch.Tensor:
    """Classifier-free guidance around a model's raw output.

    Args:
        output: the model's raw output function (:data:`RawOutput`).
        x_t: noisy targets ``(B, ...)``.
        t: int64 timesteps ``(B,)``.
        inputs: per-row conditioning tensors ``(B, ...)`` (or ``None``), passed to ``output``.
        guidance: ``1`` runs the conditional branch only; otherwise ``out_u + guidance (out_c - out_u)``.

    Returns:
        The guided raw output ``(B, ...)`` in the model's dtype.
    """
    if guidance == 1.0:
        return output(x_t, t, inputs, None)
    n = x_t.shape[0]
    uncond = torch.cat([torch.ones(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)]).to(x_t.device)
    doubled = {k: None if v is None else torch.cat([v, v]) for k, v in inputs.items()}
    both = output(torch.cat([x_t, x_t]), torch.cat([t, t]), doubled, uncond)
    out_u, out_c = both.chunk(2)
    return out_u + guidance * (out_c - out_u)


def ddim_generate(
    *,
    n: int,
    denoiser: Callable[[slice], Callable[[torch.Tensor, torch.Tensor], torch.Tensor]],
    decode: Callable[[torch.Tensor], torch.Tensor],
    scheduler: Callable[[], Any],
    latent_shape: Sequence[int],
    alphas_cumprod: torch.Tensor,
    device: torch.device,
    dtype: torch.dtype,
    steps: int = 50,
    eta: float = 1.0,
    generator: torch.Generator | None = None,
    batch_size: int = 32,
    progress: bool = False,
    initial_noise: torch.Tensor | None = None,
) -> torch.Tensor:
    """DDIM sampling of ``n`` rows in chunks of ``batch_size``; images ``(n, 3, H, W)`` float32 in [0, 1] on the CPU.

    Args:
        n: number of rows.
        denoiser: ``denoiser(rows)`` returns ``f(latents, t) -> guided raw output`` for the rows
            ``rows`` (a slice) — the model's conditioning of those rows, prepared once per chunk.
        decode: final latents → images in ``[-1, 1]`` (the VAE decoder, or the identity in pixel space).
        scheduler: builds a fresh diffusers scheduler (one per chunk).
        latent_shape: ``(C, h, w)`` of a latent.
        alphas_cumprod: the training schedule ``(T,)``: at a zero-terminal-SNR step (``ᾱ_t = 0``)
            DDIM's η-variance exceeds ``1 - ᾱ_prev`` and the step would be NaN, so that step is taken
            deterministically (η = 0).
        device, dtype: where and in what dtype the model runs.
        steps, eta, generator: DDIM steps, stochasticity, and the seeded generator of every draw
            (starting noise per chunk, then the step noise), in that order.
        batch_size: rows per chunk.
        progress: a progress bar over the chunks.
        initial_noise: ``(n, *latent_shape)`` starting noise instead of drawing it (with ``eta = 0``
            the result is then a deterministic function of it).
    """
    if initial_noise is not None and tuple(initial_noise.shape) != (n, *latent_shape):
        raise ValueError(f"initial_noise must have shape {(n, *latent_shape)}, got {tuple(initial_noise.shape)}")
    images = []
    for i in tqdm(range(0, n, batch_size), desc="generate", disable=not progress, leave=False):
        sl = slice(i, min(i + batch_size, n))
        rows = sl.stop - sl.start
        sched = scheduler()
        sched.set_timesteps(steps)
        denoise = denoiser(sl)
        if initial_noise is not None:
            latents = initial_noise[sl].to(device=device, dtype=dtype)
        else:
            latents = randn((rows, *latent_shape), generator, device, dtype)
        for t in sched.timesteps:
            tt = torch.full((rows,), int(t), device=device, dtype=torch.long)
            out = denoise(latents, tt)
            eta_t = 0.0 if float(alphas_cumprod[int(t)]) == 0.0 else eta
            noise = randn(latents.shape, generator, device, torch.float32) if eta_t > 0 else None
            latents = sched.step(out.float(), int(t), latents.float(), eta=eta_t, variance_noise=noise).prev_sample
            latents = latents.to(dtype)
        images.append(((decode(latents).float() + 1.0) / 2.0).clamp(0.0, 1.0).cpu())
    return torch.cat(images, 0)
