"""The search-strategy interface and its result type.

A :class:`SearchStrategy` minimises an objective over candidate viewpoints ``(elevation, azimuth)``
in degrees; it knows nothing about diffusion. The objective is any callable
``f(elevation[K], azimuth[K], d_radius[K] | None, terms=None) -> loss[K]`` (a
:class:`gen2sm.scores.base.Objective` in practice); gradient strategies also use its
``value_and_grad`` and ``n_terms``. Every evaluation is recorded in the result's ``trace``, and
``rows`` counts the denoiser rows spent (the objective's ``rows`` counter, if it has one).

Strategies chain: the result of one is the ``init`` of the next (:class:`gen2sm.search.Chain`).
Each strategy declares its ``purpose`` ("search" or "refine"); an objective with a ``stage()``
method is asked for the matching stage (e.g. the refine stage draws its own fixed noise).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from typing import Any

import torch

from gen2sm._checks import check_elevation, check_finite

__all__ = ["Bounds", "Candidate", "Evaluation", "SearchResult", "SearchStrategy"]


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Allowed elevations in degrees (azimuth is periodic and unbounded)."""

    elevation: tuple[float, float] = (-90.0, 90.0)

    def __post_init__(self) -> None:
        lo, hi = self.elevation
        check_elevation([lo, hi], "elevation bounds")
        if lo >= hi:
            raise ValueError(f"elevation bounds must satisfy lo < hi, got {self.elevation}")

    def clamp(self, elevation: torch.Tensor) -> torch.Tensor:
        """Elevation clamped into the bounds."""
        return elevation.clamp(self.elevation[0], self.elevation[1])


@dataclasses.dataclass(frozen=True)
class Candidate:
    """A viewpoint hypothesis: elevation and azimuth in degrees, radius delta (nuisance).

    ``elevation=None`` means "unknown": the first strategy then searches elevations without a
    prior (e.g. the grid scans its ``uninformed_elevations``); strategies that need a starting
    point raise.
    """

    elevation: float | None
    azimuth: float = 0.0
    d_radius: float = 0.0

    def __post_init__(self) -> None:
        check_finite([self.azimuth, self.d_radius], "candidate")
        if self.elevation is not None:
            check_elevation(self.elevation, "candidate elevation")

    def require_elevation(self, strategy: str) -> float:
        """The elevation, raising if it is unknown."""
        if self.elevation is None:
            raise ValueError(f"{strategy} needs an initial elevation; put a grid or CMA-ES search before it")
        return float(self.elevation)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One evaluated candidate: where, its loss, and which stage evaluated it."""

    stage: str
    elevation: float
    azimuth: float
    loss: float
    d_radius: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class SearchResult:
    """Outcome of a search: the chosen candidate, its loss, and everything evaluated on the way.

    Attributes:
        elevation, azimuth: chosen viewpoint, degrees (azimuth in [0, 360)).
        loss: the loss the strategy recorded for it (for ``sgd`` the pre-step loss of its last
            iteration, over that iteration's terms).
        trace: every evaluation, in order.
        rows: denoiser rows spent.
        d_radius: chosen radius delta (a nuisance parameter of refinement).
    """

    elevation: float
    azimuth: float
    loss: float
    trace: list[Evaluation] = dataclasses.field(default_factory=list)
    rows: int = 0
    d_radius: float = 0.0

    @property
    def candidate(self) -> Candidate:
        """The chosen viewpoint as a :class:`Candidate`."""
        return Candidate(self.elevation, self.azimuth, self.d_radius)


def rows_of(objective: Any) -> int:
    """The objective's row counter, or 0 for plain callables."""
    return int(getattr(objective, "rows", 0))


class SearchStrategy(ABC):
    """Interface of a search strategy (see the module docstring)."""

    #: "search" strategies need only loss values, "refine" strategies use gradients.
    purpose: str = "search"

    @abstractmethod
    def run(self, objective: Any, init: Candidate, bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
        """Minimise ``objective`` starting from ``init`` within ``bounds``."""

    @staticmethod
    def stage_of(objective: Any, purpose: str) -> Any:
        """``objective.stage(purpose)`` if the objective has stages, else the objective itself."""
        stage = getattr(objective, "stage", None)
        return stage(purpose) if callable(stage) else objective
