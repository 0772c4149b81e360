r"""The naive one-side score (paper §3.2, ID-Pose style): denoise the query from the reference.

For a candidate query viewpoint :math:`(\theta_q, \phi_q)`: noise the query latent with the ``M``
fixed (noise, timestep) samples and predict the noise conditioned on the **reference** with the
candidate's delta :math:`(\theta_q - \theta_r, \phi_q, \Delta r)`; the loss is the mean squared
residual averaged over the samples. Nothing is generated, so the reference state holds only the
reference's encoding.

**Learning rate.** The loss is one mean-squared residual, where an official two-side refinement step
sums 64 (32 intermediate views × 2 directions), so the objective declares ``sgd_lr_scale = 64``: an
SGD refinement's angle learning rate (stated for the two-side loss, official 1400) is scaled by it,
its radius rate is not (scaling the loss instead would grow the radius step 64×). This is the
baseline the two-side score improves on under large viewpoint changes, where a single generation
from the reference degrades.
"""

from __future__ import annotations

from typing import Any

import torch

from gen2sm.backbones.base import Condition, NovelViewBackbone
from gen2sm.images import View
from gen2sm.scores.denoising import DenoiserObjective, DenoisingScore, RowBlock
from gen2sm.scores.state import ReferenceState

__all__ = ["OneSideScore", "OneSideObjective"]


class OneSideScore(DenoisingScore):
    """Naive one-side residual score (see the module docstring).

    Args:
        **kwargs: see :class:`~gen2sm.scores.denoising.DenoisingScore` (``n_samples``, ``chunk_rows``, ...).
    """

    def prepare_reference(
        self, backbone: NovelViewBackbone, view: View, elevation: float, progress: bool = False
    ) -> ReferenceState:
        """Encode the reference as a condition; ``tensors`` holds ``reference.cond.*``."""
        return self.encoded_reference(backbone, view, elevation)

    def objective(self, backbone: NovelViewBackbone, state: ReferenceState, query: View) -> OneSideObjective:
        """The one-side objective of ``query`` against the prepared reference ``state`` (its search stage)."""
        ref_cond, q_x0 = self.query_against_encoded_reference(backbone, state, query)
        return OneSideObjective(self, backbone, ref_cond, state.elevation, q_x0, "search")


class OneSideObjective(DenoiserObjective):
    """One-side loss of candidate query viewpoints (a single term).

    Attributes:
        sgd_lr_scale: 64, the factor of an SGD step's angle learning rate (module docstring).
    """

    sgd_lr_scale = 64.0

    def __init__(
        self,
        score: OneSideScore,
        backbone: NovelViewBackbone,
        reference_cond: Condition,
        reference_elevation: float,
        query_x0: torch.Tensor,
        purpose: str,
    ) -> None:
        noise, timesteps = score.samples(backbone, purpose)
        chunk_rows, grad_chunk_rows = score.chunk_sizes(backbone)
        super().__init__(backbone, noise, timesteps, chunk_rows, score.row_loss, n_terms=1, grad_chunk_rows=grad_chunk_rows,
                         sample_weight=score.sample_weights(backbone, timesteps), pack_blocks=score.pack_blocks)
        self.score, self.reference_cond, self.query_x0 = score, reference_cond, query_x0
        self.reference_elevation = float(reference_elevation)
        self._join_stages(purpose)

    def _new_stage(self, purpose: str) -> OneSideObjective:
        return OneSideObjective(
            self.score, self.backbone, self.reference_cond, self.reference_elevation, self.query_x0, purpose
        )

    def blocks(
        self, elevation: torch.Tensor, azimuth: torch.Tensor, d_radius: torch.Tensor, terms: torch.Tensor
    ) -> list[RowBlock]:
        K, M = elevation.numel(), self.n_samples
        kk, jj = (g.reshape(-1) for g in torch.meshgrid(torch.arange(K), torch.arange(M), indexing="ij"))
        ref_el = torch.tensor(self.reference_elevation, dtype=torch.float64)

        def pose(rows: torch.Tensor) -> tuple[Any, ...]:
            k = kk[rows]
            return (
                torch.deg2rad(elevation[k] - ref_el),
                torch.deg2rad(azimuth[k]),
                d_radius[k],
                torch.deg2rad(ref_el).expand(k.shape),
            )

        zeros = torch.zeros_like(kk)
        return [RowBlock(kk, self.query_x0, zeros, self.reference_cond, zeros, jj, pose, 1.0 / M)]
