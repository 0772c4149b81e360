"""The score interfaces: what a score prepares for a reference, and the objective it builds for a query.

* :class:`Score` — ``prepare_reference(backbone, view, elevation) -> ReferenceState`` (the expensive,
  reusable part; :mod:`gen2sm.scores.state`) and ``objective(backbone, state, query) -> Objective``.
* :class:`Objective` — a batched function of candidate viewpoints, ``loss[K] = f(elevation[K],
  azimuth[K], d_radius[K])`` in degrees, lower is better, differentiable in its inputs. It is a sum
  over *terms* (intermediate views for the two-side score) so that a refinement can use a subset of
  terms per step; ``rows`` counts the denoiser rows it has spent; ``stage(purpose)`` gives the
  objective a search strategy of that purpose uses (a refine stage may draw its own fixed noise).
  It implements the search's :class:`gen2sm.search.base.SearchObjective` protocol.
* :class:`BackboneScore` — the settings and helpers every shipped score shares (the seed, how the
  reference is framed for the model, the backbone check). The denoiser-residual scores build on
  :class:`gen2sm.scores.denoising.DenoisingScore`, which adds the batched engine's settings.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import torch

from gen2sm._checks import as_float_tensor, check_elevation, check_finite
from gen2sm.backbones.base import Condition, NovelViewBackbone
from gen2sm.images import MODEL_INPUTS, View
from gen2sm.scores.state import ReferenceState, class_path
from gen2sm.search.base import Terms, autograd_value_and_grad

__all__ = ["REFERENCE_INPUTS", "BackboneScore", "Objective", "Score", "Terms"]

#: how the reference image is framed for the model: the official 220-px generation thumbnail, or
#: the same framing as the query (:meth:`gen2sm.images.View.model_input`)
REFERENCE_INPUTS = MODEL_INPUTS


class Objective(ABC):
    """A batched, differentiable function of candidate viewpoints (degrees); lower is better.

    Attributes:
        n_terms: number of summands (e.g. intermediate views); ``terms=`` selects a subset.
        rows: denoiser rows spent so far (each row is one noisy target through the model).
    """

    n_terms: int = 1
    rows: int = 0

    @abstractmethod
    def __call__(
        self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None
    ) -> torch.Tensor:
        """Loss of each candidate, ``(K,)`` float64. Differentiable if an input requires grad."""

    def value_and_grad(
        self, elevation: Any, azimuth: Any, d_radius: Any = None, terms: Terms = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Loss and its gradients with respect to elevation, azimuth and d_radius (all ``(K,)``).

        The default differentiates :meth:`__call__`; :class:`~gen2sm.scores.denoising.DenoiserObjective`
        overrides it to back-propagate chunk by chunk so memory stays bounded by ``chunk_rows``.
        """
        return autograd_value_and_grad(self, elevation, azimuth, d_radius, terms)

    def stage(self, purpose: str) -> Objective:
        """The objective to use for a search stage of the given ``purpose`` ("search"/"refine")."""
        return self

    @staticmethod
    def candidates(elevation: Any, azimuth: Any, d_radius: Any = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Validated candidates: ``(elevation, azimuth, d_radius)``, each ``(K,)`` float64 (``d_radius`` 0 if ``None``).

        Autograd history is kept (a refinement differentiates through them).

        Raises:
            ValueError: empty or mismatched lengths, or a non-finite value.
        """
        el = as_float_tensor(elevation, "elevation", torch.float64).reshape(-1)
        az = as_float_tensor(azimuth, "azimuth", torch.float64).reshape(-1)
        if el.shape != az.shape:
            raise ValueError(f"elevation and azimuth must have the same length, got {el.numel()} and {az.numel()}")
        if el.numel() == 0:
            raise ValueError("no candidates given: elevation and azimuth are empty")
        dr = torch.zeros_like(el) if d_radius is None else as_float_tensor(d_radius, "d_radius", torch.float64).reshape(-1)
        if dr.shape != el.shape:
            raise ValueError(f"d_radius must have one value per candidate, got {dr.numel()} for {el.numel()}")
        for name, x in (("elevation", el), ("azimuth", az), ("d_radius", dr)):
            check_finite(x.detach(), name)
        return el, az, dr


class Score(ABC):
    """Interface of a score: prepare a reference once, then build objectives for queries.

    Attributes:
        differentiable: whether its objectives have gradients in the pose (``value_and_grad``); a
            search with a gradient stage (:attr:`gen2sm.search.base.SearchStrategy.uses_gradient`)
            is refused for a score that has none.
        uses_generator: whether its reference state holds intermediate views made by a generator
            (:mod:`gen2sm.generators`; the score's ``generator`` attribute): the two-side score. A
            generator configured for a score without one is refused at compose time.
    """

    differentiable: bool = True
    uses_generator: bool = False

    @abstractmethod
    def prepare_reference(
        self, backbone: NovelViewBackbone, view: View, elevation: float, progress: bool = False
    ) -> ReferenceState:
        """Compute the reusable reference state of ``view`` at ``elevation`` (degrees)."""

    @abstractmethod
    def objective(self, backbone: NovelViewBackbone, state: ReferenceState, query: View) -> Objective:
        """The objective for ``query`` against ``state``: its search stage (``.stage("refine")`` for refinement)."""

    def identity(self) -> dict:
        """The settings that identify this score (JSON-serialisable; recorded in reference states and results)."""
        return {}


class BackboneScore(Score):
    """Shared settings and helpers of scores that condition a backbone on the reference image.

    Args:
        reference_input: ``"generation"`` (the official 220-px thumbnail) or ``"score"``
            (the same framing as the query) for the reference image fed to the model.
        seed: seed of every random draw (noise, posterior samples, generation).
    """

    def __init__(self, reference_input: str = "generation", seed: int = 0) -> None:
        if reference_input not in REFERENCE_INPUTS:
            raise ValueError(f"reference_input must be 'generation' or 'score', got {reference_input!r}")
        self.reference_input = reference_input
        self.seed = int(seed)

    def identity(self) -> dict:
        return {"reference_input": self.reference_input, "seed": self.seed}

    def rng(self, offset: int) -> torch.Generator:
        """A CPU generator seeded with ``seed + offset`` (one stream per kind of draw)."""
        return torch.Generator().manual_seed(self.seed + offset)

    def reference_image(self, view: View) -> torch.Tensor:
        """The reference image fed to the model, ``(1, 3, S, S)``."""
        return view.model_input(self.reference_input)[None]

    @staticmethod
    def check_backbone(backbone: NovelViewBackbone) -> None:
        """Raise unless the backbone can be scored at arbitrary candidate viewpoints."""
        caps = backbone.capabilities
        if not caps.scores_arbitrary_pose:
            raise ValueError(
                f"{type(backbone).__name__} has pose_mode={caps.pose_mode!r} and joint_views={caps.joint_views}; "
                "the denoiser-residual scores need a single-view backbone with continuous relative poses"
            )

    def new_state(self, backbone: NovelViewBackbone, view: View, elevation: float, tensors: dict, info: dict | None = None) -> ReferenceState:
        """A :class:`ReferenceState` made by this score and ``backbone`` (settings recorded in ``info["config"]``)."""
        return ReferenceState(
            reference=view.with_elevation(float(elevation)),
            elevation=float(elevation),
            score=class_path(self),
            backbone=backbone.identity(),
            tensors=tensors,
            info={**(info or {}), "config": self.identity()},
        )

    def encoded_reference(self, backbone: NovelViewBackbone, view: View, elevation: float) -> ReferenceState:
        """A reference state holding only the reference's encoding (``reference.cond.*``).

        What scores that generate nothing ahead of the query need (one-side, generate-and-match).
        """
        self.check_backbone(backbone)
        check_elevation(elevation, "reference elevation")
        with torch.no_grad():
            cond = backbone.encode(self.reference_image(view).to(backbone.device), [view.meta])
        return self.new_state(backbone, view, elevation, cond.state_tensors("reference.cond."))

    def query_against_encoded_reference(
        self, backbone: NovelViewBackbone, state: ReferenceState, query: View
    ) -> tuple[Condition, torch.Tensor]:
        """``(reference condition, query target latent (1, *latent) float32)`` for an objective against a state of
        :meth:`encoded_reference`, after checking the backbone and that the state is this score's with it.

        The query's target is a posterior sample seeded by ``rng(2)`` (common to every candidate).
        """
        self.check_backbone(backbone)
        state.check(backbone, self)
        with torch.no_grad():
            q_x0 = backbone.encode_target(query.image[None].to(backbone.device), self.rng(2), [query.meta]).float()
        return self.reference_condition(backbone, state), q_x0

    def reference_condition(self, backbone: NovelViewBackbone, state: ReferenceState) -> Condition:
        """The reference's encoding stored by :meth:`encoded_reference`, on the backbone's device."""
        return Condition.from_state(state.tensors, "reference.cond.").to(backbone.device)

