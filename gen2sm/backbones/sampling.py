"""Classifier-free guidance and the DDIM sampling loop, shared by the diffusers-UNet backbones.

Both :class:`~gen2sm.backbones.zero123.Zero123Backbone` (latent space) and
:class:`~gen2sm.backbones.pixel.PixelBackbone` (pixel space) run a UNet under classifier-free
guidance and sample with DDIM; what differs — how a row's conditioning reaches the UNet, and how
a final latent becomes an image — is passed in as functions, so neither model needs a flag for the
other.

* :func:`guided_output` — the conditional output (``guidance == 1``) or
  ``out_u + s (out_c - out_u)`` computed in **one doubled batch** ``[unconditional, conditional]``;
* :func:`ddim_generate` — seeded DDIM sampling in chunks, with optional shared starting noise
  (common random numbers), decoded to images in [0, 1];
* :class:`UNetBackbone` — the base class of both models: the model-size input, ``predict_noise``
  and ``generate`` written once over the hooks each model implements.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from gen2sm.backbones.base import Condition, GeneratedViews, NovelViewBackbone
from gen2sm.diffusion import to_epsilon

__all__ = ["RawOutput", "randn", "guided_output", "ddim_generate", "UNetBackbone"]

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


def _explicit_timesteps(steps: Any, alphas_cumprod: torch.Tensor) -> tuple[torch.Tensor, int]:
    """``(timesteps, n)`` for a given descending sequence: diffusers' DDIM steps from ``t`` to ``t - T // n``.

    Raises:
        ValueError: not a 1-D descending sequence of integers of one stride within ``[0, T)``, or a
            stride no step count gives.
    """
    T = int(alphas_cumprod.shape[0])
    try:
        t = torch.as_tensor(steps)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"steps must be an integer or a sequence of timesteps, got {steps!r}") from exc
    if t.ndim != 1 or t.numel() < 1 or t.dtype.is_floating_point or t.dtype == torch.bool:
        raise ValueError(f"steps as timesteps must be a 1-D sequence of integers, got {steps!r}")
    t = t.to(torch.int64)
    if int(t.min()) < 0 or int(t.max()) >= T:
        raise ValueError(f"timesteps must lie in [0, {T}), got {int(t.min())}..{int(t.max())}")
    if t.numel() == 1:
        return t, 1  # one step, to the end of the schedule
    gaps = t[:-1] - t[1:]
    stride = int(gaps[0])
    if stride <= 0 or bool((gaps != stride).any()):
        raise ValueError("timesteps must descend with one stride (as ldm_ddim_timesteps gives), got "
                         f"{t[:4].tolist()}{'…' if t.numel() > 4 else ''}")
    n = T // stride
    if T // n != stride:
        raise ValueError(f"a stride of {stride} timesteps is not T // n for any step count n (T = {T})")
    return t, n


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
        steps: DDIM steps (the scheduler's own spacing: "leading" for Zero123), or the timesteps
            themselves, a descending sequence of constant stride such as
            :func:`gen2sm.diffusion.ldm_ddim_timesteps` (the original LDM sampler's: "75" steps are
            77), each step going to the timestep one stride below.
        eta, generator: DDIM's stochasticity, and the seeded generator of every draw (starting noise
            per chunk, then the step noise), in that order.
        batch_size: rows per chunk.
        progress: a progress bar over the chunks.
        initial_noise: ``(n, *latent_shape)`` starting noise instead of drawing it (with ``eta = 0``
            the result is then a deterministic function of it).
    """
    if initial_noise is not None and tuple(initial_noise.shape) != (n, *latent_shape):
        raise ValueError(f"initial_noise must have shape {(n, *latent_shape)}, got {tuple(initial_noise.shape)}")
    explicit = None if isinstance(steps, (int, np.integer)) and not isinstance(steps, bool) else _explicit_timesteps(steps, alphas_cumprod)
    images = []
    for i in tqdm(range(0, n, batch_size), desc="generate", disable=not progress, leave=False):
        sl = slice(i, min(i + batch_size, n))
        rows = sl.stop - sl.start
        sched = scheduler()
        if explicit is None:
            sched.set_timesteps(steps)
        else:
            sched.set_timesteps(explicit[1])  # its stride: the scheduler steps from t to t - T // this
            sched.timesteps = explicit[0].clone()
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


class UNetBackbone(NovelViewBackbone):
    """What the diffusers-UNet backbones share: the model-size input, noise prediction and sampling.

    Subclasses set ``_alphas_cumprod`` (a buffer), ``prediction_type`` and :attr:`capabilities`, and
    implement the hooks:

    * :meth:`_rows` — the conditioning of every row (from the condition and the viewpoint deltas),
      prepared once per call and returned as ``rows(slice) -> inputs`` for a chunk of rows;
    * :meth:`_output` — the UNet's raw output for ``(x_t, t, inputs, unconditional)`` (:data:`RawOutput`);
    * :meth:`_decode` — final latents → images in ``[-1, 1]``;
    * :meth:`scheduler` — a fresh diffusers DDIM scheduler of the model.

    :meth:`predict_noise` and :meth:`generate` run those through :func:`guided_output`,
    :func:`gen2sm.diffusion.to_epsilon` and :func:`ddim_generate`; ``max_rows`` (``None``: all rows at
    once) bounds the rows per UNet call of :meth:`predict_noise`.
    """

    max_rows: int | None = None
    prediction_type: str = "epsilon"

    @property
    def alphas_cumprod(self) -> torch.Tensor:
        return self._alphas_cumprod

    def _model_input(self, images: torch.Tensor) -> torch.Tensor:
        """Images ``(B, 3, H, W)`` in [0, 1] → ``2 x - 1`` at the model's image size, in the model dtype."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (B, 3, H, W), got {tuple(images.shape)}")
        x = images.to(device=self.device, dtype=torch.float32)
        size = self.capabilities.image_size
        if x.shape[-2:] != (size, size):
            x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False, antialias=True)
        return (2.0 * x - 1.0).to(self.dtype)

    @abstractmethod
    def _rows(self, cond: Condition, n: int, d_elevation: torch.Tensor, d_azimuth: torch.Tensor, d_radius: torch.Tensor,
              cond_elevation: torch.Tensor | None) -> Callable[[slice], Mapping[str, Any]]:
        """The per-row conditioning of ``n`` rows, as a function of a slice of them."""

    @abstractmethod
    def _output(self, x_t: torch.Tensor, t: torch.Tensor, inputs: Mapping[str, Any], unconditional: torch.Tensor | None) -> torch.Tensor:
        """The UNet's raw output (ε or v) in the model dtype."""

    @abstractmethod
    def _decode(self, latents: torch.Tensor) -> torch.Tensor:
        """Final latents → images in ``[-1, 1]``."""

    @abstractmethod
    def scheduler(self) -> Any:
        """A fresh diffusers DDIM scheduler of the model."""

    def predict_noise(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        cond: Condition,
        d_elevation: torch.Tensor,
        d_azimuth: torch.Tensor,
        d_radius: torch.Tensor,
        cond_elevation: torch.Tensor | None = None,
        guidance: float = 1.0,
    ) -> torch.Tensor:
        """Predicted noise, float32; differentiable in the deltas.

        ``guidance = 1`` (the score's setting) runs the conditional branch only; otherwise
        ``ε_u + guidance (ε_c - ε_u)`` with the model's zero unconditional branch.
        """
        n = x_t.shape[0]
        rows = self._rows(cond, n, d_elevation, d_azimuth, d_radius, cond_elevation)
        step = self.max_rows or n
        out = []
        for i in range(0, n, step):
            sl = slice(i, i + step)
            raw = guided_output(self._output, x_t[sl], t[sl], rows(sl), guidance)
            out.append(to_epsilon(raw, x_t[sl], t[sl], self.alphas_cumprod, self.prediction_type))
        return torch.cat(out, 0)

    @torch.no_grad()
    def generate(
        self,
        cond: Condition,
        d_elevation: torch.Tensor,
        d_azimuth: torch.Tensor,
        d_radius: torch.Tensor,
        *,
        cond_elevation: torch.Tensor | None = None,
        steps: int = 50,
        guidance: float = 3.0,
        eta: float = 1.0,
        generator: torch.Generator | None = None,
        batch_size: int = 32,
        progress: bool = False,
        initial_noise: torch.Tensor | None = None,
    ) -> GeneratedViews:
        """DDIM sampling with classifier-free guidance, decoded in chunks; images in [0, 1].

        Deterministic for a seeded ``generator`` (CPU generators work for any device).
        """
        n = len(cond)
        rows = self._rows(cond, n, d_elevation, d_azimuth, d_radius, cond_elevation)

        def denoiser(sl: slice):
            inputs = rows(sl)
            return lambda latents, tt: guided_output(self._output, latents, tt, inputs, guidance)

        images = ddim_generate(
            n=n, denoiser=denoiser, decode=self._decode, scheduler=self.scheduler,
            latent_shape=self.capabilities.latent_shape, alphas_cumprod=self.alphas_cumprod, device=self.device,
            dtype=self.dtype, steps=steps, eta=eta, generator=generator, batch_size=batch_size, progress=progress,
            initial_noise=initial_noise,
        )
        return GeneratedViews(images, [{} for _ in range(n)])
