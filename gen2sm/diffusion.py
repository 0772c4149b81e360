r"""Noise schedules, noising, prediction-type conversions and the Zero123 DDIM settings.

The one home of the diffusion arithmetic: every backbone, score and the trainer call these
functions instead of writing the formulas again.

* Schedule: LDM "linear", i.e. diffusers ``scaled_linear``:
  :math:`\beta_t = (\mathrm{linspace}(\sqrt{0.00085}, \sqrt{0.012}, 1000)_t)^2`,
  :math:`\bar\alpha_t = \prod_{s \le t}(1 - \beta_s)`; :math:`\bar\alpha_{400} = 0.4245`.
* Forward process: :math:`x_t = \sqrt{\bar\alpha_t}\,x_0 + \sqrt{1 - \bar\alpha_t}\,\epsilon`.
* Score timesteps: fixed and stratified in ``[0.4, 0.43)`` exactly as the official code computes
  them: M=1 → {400}, M=2 → {400, 415}, M=4 → {400, 407, 415, 422}.
* Sampling: DDIM with the settings :data:`ZERO123_DDIM_CONFIG` ("leading" timesteps with
  ``steps_offset=1``: 50 steps → 981, 961, …, 1, :func:`ddim_timesteps`); :func:`ddim_scheduler`
  builds a fresh diffusers scheduler from such a config (also the zero-terminal-SNR v-prediction
  schedule of gen2sm's own pixel-space model, whose config is stored in its folder).
* Prediction types: a model predicts ε, or v = √ᾱ ε − √(1−ᾱ) x₀ (:func:`v_target`); the scores
  always work with ε (:func:`to_epsilon`, ε = √ᾱ v + √(1−ᾱ) x_t). A model that knows the clean
  target exactly predicts ε = (x_t − √ᾱ x₀)/√(1−ᾱ) (:func:`epsilon_from_x0`).

All schedule arithmetic is ``float64``; the conversions compute in ``float32`` (at least).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from gen2sm._checks import check_positive_int

__all__ = [
    "BETA_START",
    "BETA_END",
    "NUM_TRAIN_TIMESTEPS",
    "ZERO123_DDIM_CONFIG",
    "ZERO123_SCHEDULE_KEYS",
    "PREDICTION_TYPES",
    "OFFICIAL_TIMESTEP_RANGE",
    "scaled_linear_alphas_cumprod",
    "stratified_timesteps",
    "ddim_timesteps",
    "ldm_ddim_timesteps",
    "ddim_scheduler",
    "add_noise",
    "v_target",
    "to_epsilon",
    "epsilon_from_x0",
]

BETA_START = 0.00085
BETA_END = 0.012
NUM_TRAIN_TIMESTEPS = 1000

#: the DDIM sampler of the Zero123 family (diffusers ``DDIMScheduler`` keyword arguments): what
#: :meth:`gen2sm.backbones.zero123.Zero123Backbone.scheduler` builds, what ``save_zero123`` writes to
#: a folder's ``scheduler/scheduler_config.json`` and what the loader checks a folder against.
ZERO123_DDIM_CONFIG: dict[str, Any] = {
    "num_train_timesteps": NUM_TRAIN_TIMESTEPS,
    "beta_start": BETA_START,
    "beta_end": BETA_END,
    "beta_schedule": "scaled_linear",
    "clip_sample": False,
    "set_alpha_to_one": False,
    "steps_offset": 1,
    "prediction_type": "epsilon",
    "timestep_spacing": "leading",
}
#: the entries of :data:`ZERO123_DDIM_CONFIG` that define the noise schedule (a folder whose
#: scheduler disagrees on one of them is refused)
ZERO123_SCHEDULE_KEYS = ("beta_start", "beta_end", "beta_schedule", "num_train_timesteps", "prediction_type")
#: prediction types gen2sm converts to ε
PREDICTION_TYPES = ("epsilon", "v_prediction")
#: the official score timesteps' range, fractions of the schedule
OFFICIAL_TIMESTEP_RANGE = (0.4, 0.43)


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
    n = check_positive_int(n, "the number of samples", integral_floats=False)
    lo, hi = (float(v) for v in t_range)
    if not (0.0 <= lo < hi <= 1.0):
        raise ValueError(f"t_range must satisfy 0 <= lo < hi <= 1, got {t_range}")
    ts = np.arange(lo, hi, (hi - lo) / n)[:n]
    t = (torch.from_numpy(ts.astype(np.float32)) * float(num_train_timesteps)).long()
    return t.clamp_(0, num_train_timesteps - 1)


def ddim_timesteps(steps: int = 50, num_train_timesteps: int = NUM_TRAIN_TIMESTEPS, offset: int = 1) -> torch.Tensor:
    """DDIM "leading" timesteps with ``steps_offset``: 50 steps → ``[981, 961, ..., 1]``, ``int64``.

    The definition of Zero123's sampling timesteps, written out so that known-answer tests can
    check that :func:`ddim_scheduler` with :data:`ZERO123_DDIM_CONFIG` (diffusers) reproduces them.
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or not 1 <= steps <= num_train_timesteps:
        raise ValueError(f"steps must be an integer in [1, {num_train_timesteps}], got {steps!r}")
    ratio = num_train_timesteps // steps
    if (steps - 1) * ratio + offset > num_train_timesteps - 1:
        raise ValueError(
            f"{steps} steps with offset {offset} exceed the {num_train_timesteps} training timesteps; use fewer steps"
        )
    return torch.arange(steps - 1, -1, -1, dtype=torch.int64) * ratio + offset


def ldm_ddim_timesteps(steps: int, num_train_timesteps: int = NUM_TRAIN_TIMESTEPS) -> torch.Tensor:
    """The DDIM timesteps of the original LDM sampler (``ddim_discretize="uniform"``), descending, ``int64``.

    ``range(0, T, T // steps) + 1``: the official Zero123 and One-2-3-45 code asks for ``steps`` but
    samples at every ``T // steps``-th timestep, which is more steps when ``steps`` does not divide
    ``T``: "75" steps are 77 (stride 13: 989, 976, …, 1). Where ``steps`` divides ``T`` this is
    :func:`ddim_timesteps` (50 → 981, 961, …, 1). Pass the result as the ``steps`` of
    :func:`gen2sm.backbones.sampling.ddim_generate` (any backbone's ``generate``) to sample at them.

    Example:
        >>> t = ldm_ddim_timesteps(75)
        >>> len(t), t[:3].tolist(), t[-1].item()
        (77, [989, 976, 963], 1)
    """
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or not 1 <= steps < num_train_timesteps:
        raise ValueError(f"steps must be an integer in [1, {num_train_timesteps - 1}], got {steps!r}")
    stride = num_train_timesteps // int(steps)
    timesteps = torch.arange(0, num_train_timesteps, stride, dtype=torch.int64).flip(0) + 1
    if int(timesteps[0]) > num_train_timesteps - 1:
        raise ValueError(f"{steps} steps (stride {stride}) reach timestep {int(timesteps[0])}, beyond the "
                         f"{num_train_timesteps} training timesteps; use at most {num_train_timesteps // 2} steps")
    return timesteps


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


def ddim_scheduler(config: Mapping[str, Any] | None = None) -> Any:
    """A fresh diffusers ``DDIMScheduler`` from a config (default :data:`ZERO123_DDIM_CONFIG`).

    ``config`` may be a folder's ``scheduler_config.json`` as read (``_class_name`` and
    ``_diffusers_version`` are dropped).

    Raises:
        ValueError: the prediction type is not one of :data:`PREDICTION_TYPES`.
    """
    from diffusers import DDIMScheduler

    cfg = dict(ZERO123_DDIM_CONFIG if config is None else config)
    cfg.pop("_class_name", None)
    cfg.pop("_diffusers_version", None)
    prediction = cfg.get("prediction_type", "epsilon")
    if prediction not in PREDICTION_TYPES:
        raise ValueError(f"scheduler: prediction_type {prediction!r} is not supported ({' or '.join(PREDICTION_TYPES)})")
    return DDIMScheduler(**cfg)


def _gather(alphas_cumprod: torch.Tensor, t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """``ᾱ_t`` ``(B, 1, ..., 1)`` float32 on ``like``'s device, broadcastable against ``like``."""
    ab = alphas_cumprod.to(like.device)[t.to(like.device)].float()
    return ab.view(-1, *([1] * (like.ndim - 1)))


def v_target(x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor, alphas_cumprod: torch.Tensor) -> torch.Tensor:
    r"""The v-prediction target :math:`v = \sqrt{\bar\alpha_t}\,\epsilon - \sqrt{1-\bar\alpha_t}\,x_0`, float32.

    Args:
        x0: clean targets ``(B, *)``.
        noise: ε, same shape.
        t: ``int64`` timesteps ``(B,)``.
        alphas_cumprod: ``(T,)`` schedule.
    """
    ab = _gather(alphas_cumprod, t, x0)
    return ab.sqrt() * noise.float() - (1.0 - ab).sqrt() * x0.float()


def to_epsilon(
    output: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor, alphas_cumprod: torch.Tensor, prediction_type: str
) -> torch.Tensor:
    r"""The noise ε from a model's raw output, float32.

    Identity for ``"epsilon"``; for ``"v_prediction"`` :math:`\epsilon = \sqrt{\bar\alpha_t}\,v +
    \sqrt{1-\bar\alpha_t}\,x_t` (exact: with :func:`v_target`'s ``v`` and :func:`add_noise`'s
    ``x_t`` it returns the noise that was added).

    Example:
        >>> ab = scaled_linear_alphas_cumprod()
        >>> x0, eps, t = torch.ones(1, 2), torch.full((1, 2), 0.5), torch.tensor([400])
        >>> v = v_target(x0, eps, t, ab)
        >>> bool(torch.allclose(to_epsilon(v, add_noise(x0, eps, t, ab), t, ab, "v_prediction"), eps))
        True
    """
    if prediction_type == "epsilon":
        return output.float()
    if prediction_type != "v_prediction":
        raise ValueError(f"prediction_type must be one of {PREDICTION_TYPES}, got {prediction_type!r}")
    ab = _gather(alphas_cumprod, t, output)
    return ab.sqrt() * output.float() + (1.0 - ab).sqrt() * x_t.float()


def epsilon_from_x0(x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor, alphas_cumprod: torch.Tensor) -> torch.Tensor:
    r"""The noise that takes ``x0`` to ``x_t``: :math:`(x_t - \sqrt{\bar\alpha_t}\,x_0)/\sqrt{1-\bar\alpha_t}`, float32.

    What an exact denoiser predicts when it knows the clean target (the oracle backbone). Undefined
    at a timestep with :math:`\bar\alpha_t = 1`.
    """
    ab = _gather(alphas_cumprod, t, x_t)
    return (x_t.float() - ab.sqrt() * x0) / (1.0 - ab).sqrt()
