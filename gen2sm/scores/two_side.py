r"""The two-side score of Gen2SM (paper Eq. 5, both directions as the official code scores them).

Reference side (once per reference, :meth:`TwoSideScore.prepare_reference`): the score's
**generator** (:mod:`gen2sm.generators`) makes the intermediate views and their viewpoints
:math:`(\theta_i, \phi_i)` (absolute elevation, azimuth relative to the reference) — by default the
scoring backbone itself at the ``N`` Fibonacci-hemisphere viewpoints with deltas
:math:`(\theta_i - \theta_r, \phi_i, 0)` (the paper's method), or Zero123++, SV3D or files at
theirs — then each view is encoded both as a condition and as a target latent (one seeded posterior
sample). Only the images and the viewpoints are used: any number of views at any viewpoints.

Candidate side (:class:`TwoSideObjective`): for a candidate query viewpoint
:math:`(\theta_q, \phi_q)` and intermediate view ``i``

* **query → view** (the paper's direction): noise the latent of :math:`I_{r\to i}` and predict the
  noise conditioned on the **query** with delta :math:`(\theta_i-\theta_q, \phi_i-\phi_q, -\Delta r)`:
  :math:`L^{1}_i`;
* **view → query** (added by the official code): noise the query latent and predict conditioned on
  :math:`I_{r\to i}` with delta :math:`(\theta_q-\theta_i, \phi_q-\phi_i, +\Delta r)`: :math:`L^{2}_i`;

each the mean squared residual over the latent, averaged over the ``M`` fixed (noise, timestep)
samples. The loss is :math:`\sum_i (L^1_i + L^2_i)` (``directions="both"``, the official default) or
:math:`\sum_i L^1_i` (``"query_to_view"``, the paper). The official search reports the mean over
``i`` instead of the sum: the same argmin; the sum is what its refinement's learning rate of 1400
is tuned for, so one definition serves both stages.
"""

from __future__ import annotations

from typing import Any

import torch

from gen2sm._checks import check_elevation
from gen2sm.backbones.base import Condition, NovelViewBackbone
from gen2sm.generators.backbone import BackboneGenerator
from gen2sm.generators.base import Generator
from gen2sm.images import View
from gen2sm.pixels import to_float, to_uint8
from gen2sm.scores.denoising import DenoiserObjective, DenoisingScore, RowBlock
from gen2sm.scores.state import IntermediateViews, ReferenceState

__all__ = ["DIRECTIONS", "TwoSideObjective", "TwoSideScore"]

DIRECTIONS = ("both", "query_to_view", "view_to_query")


def _check_direction(value: str, name: str) -> str:
    if value not in DIRECTIONS:
        raise ValueError(f"{name} must be one of {DIRECTIONS}, got {value!r}")
    return value


class TwoSideScore(DenoisingScore):
    """Gen2SM's two-side generate-and-match score.

    Args:
        generator: what makes the intermediate views (:class:`gen2sm.generators.Generator`);
            ``None``: :class:`gen2sm.generators.BackboneGenerator` with its defaults (the scoring
            backbone's own generations at the paper's 64 Fibonacci viewpoints) seeded by ``seed``.
        directions: ``"both"`` (official, search), ``"query_to_view"`` (paper) or ``"view_to_query"``.
        directions_refine: the same for refine stages (official: ``"both"``).
        encode_batch: images per encoder call when encoding the intermediate views.
        **kwargs: see :class:`~gen2sm.scores.denoising.DenoisingScore` (``n_samples``, ``chunk_rows``, ...).
    """

    #: its reference state holds intermediate views made by :attr:`generator`
    uses_generator = True

    def __init__(
        self,
        generator: Generator | None = None,
        directions: str = "both",
        directions_refine: str = "both",
        encode_batch: int = 16,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        generator = BackboneGenerator(seed=self.seed) if generator is None else generator
        if not isinstance(generator, Generator):
            raise ValueError(f"generator must be a gen2sm.generators.Generator, got {type(generator).__name__}")
        self.generator = generator
        self.directions = _check_direction(directions, "directions")
        self.directions_refine = _check_direction(directions_refine, "directions_refine")
        self.encode_batch = int(encode_batch)

    def identity(self) -> dict:
        return {
            **super().identity(),
            "directions": self.directions,
            "directions_refine": self.directions_refine,
        }

    # -- reference side ----------------------------------------------------------------------------
    def prepare_reference(
        self, backbone: NovelViewBackbone, view: View, elevation: float, progress: bool = False
    ) -> ReferenceState:
        """Make (:attr:`generator`) and encode the intermediate views of the reference.

        Args:
            backbone: the novel-view model that scores.
            view: the reference view.
            elevation: reference elevation in degrees.
            progress: show a progress bar over the generation.

        Returns:
            A :class:`ReferenceState` whose :attr:`~ReferenceState.views` are the intermediate views
            (stored as ``views.image`` uint8 ``(N, 3, S, S)``, ``views.x0`` float32 target latents,
            ``views.cond.*`` condition tensors, and the viewpoints in ``info["views"]``) and whose
            ``info["generator"]`` is the generator's identity.
        """
        self.check_backbone(backbone)
        check_elevation(elevation, "reference elevation")
        elevation = float(elevation)
        out = self.generator.generate(backbone, view, elevation, progress=progress)
        with torch.no_grad():
            # Views are stored as 8-bit images, as the official code re-reads them from PNG files.
            images_u8 = to_uint8(out.images.float()).cpu()
            images = to_float(images_u8)
            cond = self.encode_chunked(backbone, images.to(backbone.device), out.meta, self.encode_batch)
            x0 = self.encode_target_chunked(
                backbone, images.to(backbone.device), out.meta, self.encode_batch, self.rng(1)
            )
        views = IntermediateViews(out.elevation, out.azimuth, images_u8, x0.float().cpu(), cond, out.meta)
        info = {"views": views.state_info(), "generator": self.generator.identity(), "generator_license": self.generator.license_with(backbone)}
        return self.new_state(backbone, view, elevation, views.state_tensors(), info)

    # -- query side --------------------------------------------------------------------------------
    def objective(self, backbone: NovelViewBackbone, state: ReferenceState, query: View) -> TwoSideObjective:
        """The two-side objective of ``query`` against the prepared reference ``state`` (its search stage)."""
        self.check_backbone(backbone)
        state.check(backbone, self)
        made_by, configured = state.info.get("generator"), self.generator.identity()
        if made_by is None:
            raise ValueError("this reference state records no generator of its intermediate views (an older gen2sm made it); "
                             "prepare the reference again")
        if made_by != configured:
            raise ValueError(
                f"the reference state's intermediate views were made by the generator {made_by} but the score is "
                f"configured with {configured}; prepare the reference again (or configure the generator that made it)"
            )
        device = backbone.device
        with torch.no_grad():
            q_img = query.image[None].to(device)
            q_cond = backbone.encode(q_img, [query.meta])
            q_x0 = backbone.encode_target(q_img, self.rng(2), [query.meta]).float()
        return TwoSideObjective(self, backbone, state.views.to(device), q_cond, q_x0, "search")


class TwoSideObjective(DenoiserObjective):
    """Two-side loss of candidate query viewpoints; terms are the intermediate views.

    Built by :meth:`TwoSideScore.objective`; ``stage("refine")`` returns a sibling that shares the
    encodings but uses the refine sample count, a fresh fixed noise draw and ``directions_refine``.
    """

    def __init__(
        self,
        score: TwoSideScore,
        backbone: NovelViewBackbone,
        views: IntermediateViews,
        query_cond: Condition,
        query_x0: torch.Tensor,
        purpose: str,
    ) -> None:
        noise, timesteps = score.samples(backbone, purpose)
        chunk_rows, grad_chunk_rows = score.chunk_sizes(backbone)
        super().__init__(
            backbone, noise, timesteps, chunk_rows, score.row_loss, n_terms=views.x0.shape[0], grad_chunk_rows=grad_chunk_rows,
            sample_weight=score.sample_weights(backbone, timesteps), pack_blocks=score.pack_blocks,
        )
        self.score, self.views, self.query_cond, self.query_x0 = score, views, query_cond, query_x0
        self.directions = score.directions if purpose == "search" else score.directions_refine
        self._join_stages(purpose)

    @property
    def term_viewpoints(self) -> torch.Tensor:
        """``(N, 2)`` float64: each term's intermediate viewpoint, absolute elevation and azimuth relative to
        the reference in degrees (what :class:`gen2sm.search.HalvingGridSearch`'s ``view_order="nearest"`` reads)."""
        return torch.stack([self.views.elevation.double().cpu(), self.views.azimuth.double().cpu()], 1)

    def _new_stage(self, purpose: str) -> TwoSideObjective:
        return TwoSideObjective(self.score, self.backbone, self.views, self.query_cond, self.query_x0, purpose)

    def blocks(
        self, elevation: torch.Tensor, azimuth: torch.Tensor, d_radius: torch.Tensor, terms: torch.Tensor
    ) -> list[RowBlock]:
        K, M = elevation.numel(), self.n_samples
        kk, ii, jj = (
            g.reshape(-1)
            for g in torch.meshgrid(torch.arange(K), terms, torch.arange(M), indexing="ij")
        )
        v_el, v_az = self.views.elevation, self.views.azimuth
        rad = torch.deg2rad

        def query_to_view(rows: torch.Tensor) -> tuple[torch.Tensor, ...]:
            k, i = kk[rows], ii[rows]
            return (
                rad(v_el[i] - elevation[k]),
                rad(v_az[i] - azimuth[k]),
                -d_radius[k],
                rad(elevation[k]),
            )

        def view_to_query(rows: torch.Tensor) -> tuple[torch.Tensor, ...]:
            k, i = kk[rows], ii[rows]
            return (
                rad(elevation[k] - v_el[i]),
                rad(azimuth[k] - v_az[i]),
                d_radius[k],
                rad(v_el[i]),
            )

        zeros = torch.zeros_like(kk)
        out: list[RowBlock] = []
        if self.directions in ("both", "query_to_view"):
            out.append(RowBlock(kk, self.views.x0, ii, self.query_cond, zeros, jj, query_to_view, 1.0 / M))
        if self.directions in ("both", "view_to_query"):
            out.append(RowBlock(kk, self.query_x0, zeros, self.views.cond, ii, jj, view_to_query, 1.0 / M))
        return out
