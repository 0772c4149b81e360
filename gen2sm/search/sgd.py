"""Gradient refinement of (elevation, azimuth) by plain SGD, as the official code refines.

Official defaults: parameters in **degrees** (elevation, azimuth) plus a radius delta (a nuisance
parameter, discarded at the end), ``torch.optim.SGD`` without momentum, learning rate 1400 for the
angles and 1.0 for the radius delta, all halved after every second iteration (1400, 1400, 700,
700, …), 4 iterations (the released GSO/NAVI evaluation; the paper says 3), and the terms
(intermediate views) alternating between even and odd indices (``interval=2``). The result is the
point after the **last** step (no best-loss selection); each recorded loss is the pre-step loss.

The objective's ``value_and_grad`` gives the gradient; the :class:`~gen2sm.scores.denoising.DenoiserObjective`
back-propagates chunk by chunk so memory is bounded.
"""

from __future__ import annotations

from typing import Any

import torch
from tqdm.auto import tqdm

from gen2sm._checks import check_positive_int
from gen2sm.search.base import (
    Bounds,
    Candidate,
    Evaluation,
    SearchObjective,
    SearchResult,
    SearchStrategy,
)

__all__ = ["SGDRefine"]


class SGDRefine(SearchStrategy):
    """SGD refinement through the objective's gradient.

    The learning rate of the angles is stated for the official two-side loss (a sum of 64 residuals
    per step: 32 intermediate views × 2 directions); an objective whose loss is on another scale
    declares the factor as ``sgd_lr_scale`` (:class:`~gen2sm.search.base.SearchObjective`; 1 when
    absent), which multiplies ``lr`` but not ``lr_radius`` (one-side's single residual: 64).

    Args:
        iterations: number of SGD steps.
        lr: learning rate of elevation and azimuth (degrees per unit gradient of the two-side loss).
        lr_radius: learning rate of the radius delta (0 freezes it).
        decay: factor applied to both learning rates every ``decay_interval`` iterations.
        decay_interval: see ``decay``.
        interval: iteration ``k`` uses terms ``k % interval, k % interval + interval, ...``
            (1 uses all terms every iteration).
        max_step: optional cap in degrees on each angle's step (``None``: no cap, as official).
    """

    purpose = "refine"
    uses_gradient = True

    def __init__(
        self,
        iterations: int = 4,
        lr: float = 1400.0,
        lr_radius: float = 1.0,
        decay: float = 0.5,
        decay_interval: int = 2,
        interval: int = 2,
        max_step: float | None = None,
    ) -> None:
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
            raise ValueError(f"iterations must be a non-negative integer, got {iterations!r}")
        if lr < 0 or lr_radius < 0:
            raise ValueError(f"learning rates must be non-negative, got lr={lr}, lr_radius={lr_radius}")
        interval = check_positive_int(interval, "interval", integral_floats=False)
        decay_interval = check_positive_int(decay_interval, "decay_interval", integral_floats=False)
        if max_step is not None and max_step <= 0:
            raise ValueError(f"max_step must be positive or None, got {max_step}")
        self.iterations, self.lr, self.lr_radius = iterations, float(lr), float(lr_radius)
        self.decay, self.decay_interval, self.interval = float(decay), decay_interval, interval
        self.max_step = None if max_step is None else float(max_step)

    def run(self, objective: SearchObjective | Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        objective = self.stage_of(objective, self.purpose)
        rows0 = objective.rows
        el = torch.tensor([init.require_elevation("sgd")], dtype=torch.float64, requires_grad=True)
        az = torch.tensor([float(init.azimuth)], dtype=torch.float64, requires_grad=True)
        dr = torch.tensor([float(init.d_radius)], dtype=torch.float64, requires_grad=True)
        lr = self.lr * float(getattr(objective, "sgd_lr_scale", 1.0))
        opt = torch.optim.SGD([{"params": [el, az], "lr": lr}, {"params": [dr], "lr": self.lr_radius}])
        n_terms = int(objective.n_terms)
        trace: list[Evaluation] = []
        loss_value = float("nan")
        for k in tqdm(range(self.iterations), desc="refine", disable=not progress, leave=False):
            terms = slice(k % self.interval, None, self.interval) if n_terms >= self.interval else None
            loss, g_el, g_az, g_dr = objective.value_and_grad(el.detach(), az.detach(), dr.detach(), terms=terms)
            loss_value = float(loss.detach().reshape(-1)[0])
            trace.append(Evaluation(f"sgd:{k}", el.item(), az.item() % 360.0, loss_value, dr.item()))
            el.grad, az.grad, dr.grad = (g.detach().reshape(1).to(torch.float64) for g in (g_el, g_az, g_dr))
            if self.max_step is not None:
                for p in (el, az):
                    cap = self.max_step / max(opt.param_groups[0]["lr"], 1e-30)
                    p.grad.clamp_(-cap, cap)
            opt.step()
            with torch.no_grad():
                el.copy_(bounds.clamp(el))
            if (k + 1) % self.decay_interval == 0:
                for group in opt.param_groups:
                    group["lr"] *= self.decay
        if self.iterations == 0:
            with torch.no_grad():
                loss_value = float(torch.as_tensor(objective(el.detach(), az.detach(), dr.detach())).reshape(-1)[0])
            trace.append(Evaluation("sgd:init", el.item(), az.item() % 360.0, loss_value, dr.item()))
        return SearchResult(
            elevation=el.item(),
            azimuth=az.item() % 360.0,
            loss=loss_value,
            trace=trace,
            rows=objective.rows - rows0,
            d_radius=dr.item(),
        )
