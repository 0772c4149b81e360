r"""E2VG-style generate-and-match: generate the reference at each candidate, compare with the query.

For a candidate query viewpoint :math:`(\theta_q, \phi_q)` the backbone generates the reference seen
from the candidate (delta :math:`(\theta_q - \theta_r, \phi_q, \Delta r)`), and the loss is the mean
squared difference between the generated view and the query in the backbone's target space
(``encode_target``: pixels for pixel-space models, latents for the Zero123 family). Every candidate
starts from the **same** sampler noise with a deterministic DDIM (``eta = 0``), so loss differences
come from the candidate alone (common random numbers, as in the denoiser scores).

This is the family of methods the paper compares against (E2VG generates many views and matches
features); it spends ``steps × (2 if guidance != 1 else 1)`` denoiser rows per candidate, so it can
be compared with the two-side and one-side scores at equal rows (``benchmarks/accuracy.py``). It is
**not differentiable** in the pose (the gradient would pass through the whole sampler):
``score=generate_match`` brings ``search=grid``, and a search with a gradient stage (SGD, the trust
region) is refused (:attr:`GenerateMatchScore.differentiable`).
"""

from __future__ import annotations

from typing import Any

import torch

from gen2sm._checks import check_positive_int
from gen2sm.backbones.base import Condition, NovelViewBackbone
from gen2sm.images import View
from gen2sm.scores.base import BackboneScore, Objective, Terms
from gen2sm.scores.state import ReferenceState

__all__ = ["GenerateMatchObjective", "GenerateMatchScore"]


class GenerateMatchScore(BackboneScore):
    """Generate-and-match score (see the module docstring).

    Args:
        steps: DDIM steps per generated candidate view.
        guidance: classifier-free guidance of the generation (1: conditional branch only).
        batch_size: candidates generated per sampler batch.
        reference_input: ``"generation"`` or ``"score"`` framing of the reference fed to the model.
        seed: seed of the shared starting noise and of the query's target encoding.
    """

    #: a generation from scratch per candidate: no gradient in the pose
    differentiable = False

    def __init__(
        self,
        steps: int = 16,
        guidance: float = 2.0,
        batch_size: int = 32,
        reference_input: str = "generation",
        seed: int = 0,
    ) -> None:
        super().__init__(reference_input=reference_input, seed=seed)
        self.steps = check_positive_int(steps, "steps", integral_floats=False)
        self.batch_size = check_positive_int(batch_size, "batch_size", integral_floats=False)
        if not guidance >= 1.0:
            raise ValueError(f"guidance must be >= 1, got {guidance}")
        self.guidance = float(guidance)

    def identity(self) -> dict:
        return {"steps": self.steps, "guidance": self.guidance, "reference_input": self.reference_input, "seed": self.seed}

    @property
    def rows_per_candidate(self) -> int:
        """Denoiser rows one candidate costs."""
        return self.steps * (1 if self.guidance == 1.0 else 2)

    def prepare_reference(
        self, backbone: NovelViewBackbone, view: View, elevation: float, progress: bool = False
    ) -> ReferenceState:
        """Encode the reference as a condition; ``tensors`` holds ``reference.cond.*``."""
        return self.encoded_reference(backbone, view, elevation)

    def objective(self, backbone: NovelViewBackbone, state: ReferenceState, query: View) -> GenerateMatchObjective:
        """The generate-and-match objective of ``query`` against ``state``."""
        ref_cond, q_x0 = self.query_against_encoded_reference(backbone, state, query)
        noise = torch.randn((1, *backbone.capabilities.latent_shape), generator=self.rng(100), dtype=torch.float32)
        return GenerateMatchObjective(self, backbone, ref_cond, state.elevation, q_x0, noise, state.reference.meta)


class GenerateMatchObjective(Objective):
    """Loss of candidates = MSE between the view generated at the candidate and the query (one term)."""

    n_terms = 1

    def __init__(
        self,
        score: GenerateMatchScore,
        backbone: NovelViewBackbone,
        reference_cond: Condition,
        reference_elevation: float,
        query_x0: torch.Tensor,
        noise: torch.Tensor,
        reference_meta: dict[str, Any],
    ) -> None:
        self.score, self.backbone, self.reference_cond = score, backbone, reference_cond
        self.reference_elevation = float(reference_elevation)
        self.query_x0, self.noise, self.reference_meta = query_x0, noise, reference_meta
        self.rows = 0

    def __call__(self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None) -> torch.Tensor:
        el, az, dr = self.candidates(elevation, azimuth, d_radius)
        if el.requires_grad or az.requires_grad:
            raise ValueError("the generate-and-match score is not differentiable in the pose; use a search without a gradient stage (search=grid)")
        k = el.numel()
        dev = self.backbone.device
        s = self.score
        with torch.no_grad():
            out = self.backbone.generate_at(
                self.reference_cond, self.reference_elevation, el, az, d_radius=dr,
                steps=s.steps, guidance=s.guidance, eta=0.0, batch_size=s.batch_size,
                initial_noise=self.noise.expand(k, *self.noise.shape[1:]).contiguous(),
                generator=s.rng(100),
            )
            x = self.backbone.encode_target(out.images.to(dev), s.rng(3), out.meta).float()
        self.rows += k * s.rows_per_candidate
        return (x - self.query_x0).pow(2).flatten(1).mean(1).double().cpu()

    def value_and_grad(self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None):
        raise ValueError("the generate-and-match score is not differentiable in the pose; use a search without a gradient stage (search=grid)")
