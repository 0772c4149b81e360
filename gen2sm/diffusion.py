r"""Noise schedule and timestep conventions of the Zero123 family (``backbones.md`` §1.1, §1.5).

* Schedule: LDM "linear", i.e. diffusers ``scaled_linear``:
  :math:`\beta_t = (\mathrm{linspace}(\sqrt{0.00085}, \sqrt{0.012}, 1000)_t)^2`,
  :math:`\bar\alpha_t = \prod_{s \le t}(1 - \beta_s)`; :math:`\bar\alpha_{400} = 0.4245`.
* Forward process: :math:`x_t = \sqrt{\bar\alpha_t}\,x_0 + \sqrt{1 - \bar\alpha_t}\,\epsilon`.
* Score timesteps: fixed and stratified in ``[0.4, 0.43)`` exactly as the official code computes
  them (``official-code.md`` §2.6): M=1 → {400}, M=2 → {400, 415}, M=4 → {400, 407, 415, 422}.
* Sampling timesteps: DDIM "uniform + 1", 50 steps → 981, 961, …, 1.

All schedule arithmetic is ``float64``; :func:`add_noise` computes in ``float32`` at least.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = [
    "BETA_START",
    "BETA_END",
    "NUM_TRAIN_TIMESTEPS",
    "scaled_linear_alphas_cumprod",
    "stratified_timesteps",
    "ddim_timesteps",
    "add_noise",
]

BETA_START = 0.00085
BETA_END = 0.012
NUM_TRAIN_TIMESTEPS = 1000


def scaled_linear_alphas_cumprod(
    beta_start: float = BETA_START, beta_end: float = BETA_END, num_train_timesteps: int = NUM_TRAIN_TIMESTEPS
) -> torch.Tensor:
    """Cumulative products :math:`\\bar\\alpha_t` of the scaled-linear schedule, ``float64 (T,)``.

    Example:
        >>> round(float(scaled_linear_alphas_cumprod()[400]), 4)
        0.4245
    """
    betas = torch.linspace(beta_start**0.5, beta_end**0.5, num_train_timesteps, dtype=torch.float64) ** 2
    return torch.cumprod(1.0 - betas, dim=0)


def stratified_timesteps(
    n: int, t_range: tuple[float, float] = (0.4, 0.43), num_train_timesteps: int = NUM_TRAIN_TIMESTEPS
) -> torch.Tensor:
    """The ``n`` fixed score timesteps, computed as the official code does.

    ``ts = arange(lo, hi, (hi - lo) / n)`` in float64, cast to float32, times ``num_train_timesteps``
    (a float32 product) and truncated to integers.

    Args:
        n: number of samples M.
        t_range: ``(lo, hi)`` as fractions of the schedule, ``0 <= lo < hi <= 1``.

    Returns:
        ``int64`` tensor of shape ``(n,)``.

    Example:
        >>> stratified_timesteps(4).tolist()
        [400, 407, 415, 422]
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"the number of samples must be a positive integer, got {n!r}")
    lo, hi = (float(v) for v in t_range)
    if not (0.0 <= lo < hi <= 1.0):
        raise ValueError(f"t_range must satisfy 0 <= lo < hi <= 1, got {t_range}")
    ts = np.arange(lo, hi, (hi - lo) / n)[:n]
    t = (torch.from_numpy(ts.astype(np.float32)) * float(num_train_timesteps)).long()
    return t.clamp_(0, num_train_timesteps - 1)


def ddim_timesteps(steps: int = 50, num_train_timesteps: int = NUM_TRAIN_TIMESTEPS, offset: int = 1) -> torch.Tensor:
    """DDIM "leading" timesteps with ``steps_offset``: 50 steps → ``[981, 961, ..., 1]``, ``int64``."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or not 1 <= steps <= num_train_timesteps:
        raise ValueError(f"steps must be an integer in [1, {num_train_timesteps}], got {steps!r}")
    ratio = num_train_timesteps // steps
    if (steps - 1) * ratio + offset > num_train_timesteps - 1:
        raise ValueError(
            f"{steps} steps with offset {offset} exceed the {num_train_timesteps} training timesteps; use fewer steps"
        )
    return torch.arange(steps - 1, -1, -1, dtype=torch.int64) * ratio + offset


def add_noise(x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor, alphas_cumprod: torch.Tensor) -> torch.Tensor:
    """Forward process :math:`\\sqrt{\\bar\\alpha_t} x_0 + \\sqrt{1-\\bar\\alpha_t}\\,\\epsilon`.

    Args:
        x0: clean latents ``(B, *)``.
        noise: same shape as ``x0``.
        t: ``int64`` timesteps ``(B,)``.
        alphas_cumprod: ``(T,)`` schedule.

    Returns:
        ``x_t`` in ``float32`` (or the input dtype if wider).
    """
    dtype = torch.promote_types(x0.dtype, torch.float32)
    ab = alphas_cumprod.to(device=x0.device)[t.to(x0.device)].to(dtype)
    shape = (-1,) + (1,) * (x0.ndim - 1)
    return ab.sqrt().view(shape) * x0.to(dtype) + (1.0 - ab).sqrt().view(shape) * noise.to(dtype)
