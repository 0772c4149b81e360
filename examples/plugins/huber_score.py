"""A third-party score plugin: Gen2SM's two-side score with a robust (Huber) per-row loss.

Nothing in gen2sm knows about this file. Put its folder on ``PYTHONPATH`` and name the class in a
config override::

    PYTHONPATH=examples/plugins gen2sm estimate ref.png query.png --ref-elevation 30 \\
        score._target_=huber_score.HuberTwoSideScore +score.delta=0.5

or in Python::

    Gen2SM.from_config("paper", overrides=["score._target_=huber_score.HuberTwoSideScore", "+score.delta=0.5"])

The plugin subclasses :class:`gen2sm.scores.TwoSideScore` and overrides one hook,
:meth:`~gen2sm.scores.denoising.DenoisingScore.row_loss`; a score written from scratch only has to
implement :class:`gen2sm.scores.base.Score` (``prepare_reference`` and ``objective``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from gen2sm.scores import TwoSideScore


class HuberTwoSideScore(TwoSideScore):
    """Two-side score whose per-row loss is the mean Huber loss of the noise residual.

    Args:
        delta: residual size where the loss turns from quadratic to linear.
        **kwargs: see :class:`gen2sm.scores.TwoSideScore`.
    """

    def __init__(self, delta: float = 1.0, **kwargs) -> None:
        super().__init__(**kwargs)
        if delta <= 0:
            raise ValueError(f"delta must be positive, got {delta}")
        self.delta = float(delta)

    def row_loss(self, residual: torch.Tensor) -> torch.Tensor:
        r = residual.float()
        return F.huber_loss(r, torch.zeros_like(r), reduction="none", delta=self.delta).flatten(1).mean(1)

    def identity(self) -> dict:
        return {**super().identity(), "delta": self.delta}
